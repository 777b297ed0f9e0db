"""YAML text in yaml-cpp's block layout, the way rosbag2 writes its metadata."""

import yaml


class _YamlCppDumper(yaml.SafeDumper):
    """PyYAML's safe dumper with yaml-cpp's layout: sequences indented under their key, no anchors."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)

    def ignore_aliases(self, data):
        return True


def dump_yaml(node) -> str:
    """``YAML::Dump`` of a map or sequence: block style, no final newline."""
    text = yaml.dump(node, Dumper=_YamlCppDumper, default_flow_style=False, sort_keys=False,
                     allow_unicode=True, width=1 << 30)
    return text[:-4] if text.endswith('\n...\n') else text.rstrip('\n')
