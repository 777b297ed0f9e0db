"""The bag's metadata: ``metadata.yaml`` and the ``rosbag2`` MCAP metadata record.

``convert<BagMetadata>`` / ``convert<TopicMetadata>`` of
rosbag2_storage/include/rosbag2_storage/yaml.hpp (version 9), written under the
top key ``rosbag2_bagfile_information`` (metadata_io.cpp). Reading checks
every field's presence and type, and that every file a bag names lies inside
its own folder (symlinks resolved).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Dict, Iterable, List, Optional

import yaml

from .errors import BagCorruptError, BagWriteError
from .layout import MESSAGE_ENCODING, METADATA_FILENAME, METADATA_VERSION, NO_START_NS, STORAGE_IDENTIFIER
from .metadata_yaml import dump_yaml

@dataclasses.dataclass
class TopicInfo:
    name: str
    type: str
    serialization_format: str = MESSAGE_ENCODING
    offered_qos_profiles: List[dict] = dataclasses.field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0


@dataclasses.dataclass
class FileInfo:
    path: str
    start_ns: int = NO_START_NS
    end_ns: int = 0
    message_count: int = 0
    topics: List[TopicInfo] = dataclasses.field(default_factory=list)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns if self.message_count else 0


def merge_topics(files: Iterable[FileInfo]) -> List[TopicInfo]:
    merged: Dict[str, TopicInfo] = {}
    for info in files:
        for topic in info.topics:
            if topic.name in merged:
                merged[topic.name].message_count += topic.message_count
            else:
                merged[topic.name] = dataclasses.replace(topic)
    return list(merged.values())


def bag_metadata_node(files: List[FileInfo], custom_data: Dict[str, str],
                       ros_distro: str) -> dict:
    """``convert<rosbag2_storage::BagMetadata>::encode`` (metadata version 9)."""
    with_messages = [f for f in files if f.message_count]
    start = min((f.start_ns for f in with_messages), default=NO_START_NS)
    end = max((f.end_ns for f in with_messages), default=start)
    topics = merge_topics(files)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': end - start if with_messages else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': t.serialization_format,
                'offered_qos_profiles': list(t.offered_qos_profiles),
                'type_description_hash': t.type_description_hash,
            }, 'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [
            {'path': f.path,
             'starting_time': {'nanoseconds_since_epoch': f.start_ns},
             'duration': {'nanoseconds': f.duration_ns},
             'message_count': f.message_count}
            for f in files],
        'custom_data': {str(k): str(v) for k, v in (custom_data or {}).items()},
        'ros_distro': ros_distro,
    }


def write_metadata_yaml(folder: str, node: dict, fsync: bool = True):
    text = dump_yaml({'rosbag2_bagfile_information': node})
    path = os.path.join(folder, METADATA_FILENAME)
    tmp = path + '.tmp'
    try:
        # a leftover (or planted) metadata.yaml.tmp may be a link leading out of
        # the folder: it is removed, and the new one created exclusively
        if os.path.lexists(tmp):
            os.remove(tmp)
        with open(tmp, 'x', encoding='utf-8') as f:
            f.write(text)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        # a half-written .tmp must not be mistaken for anything; the old
        # metadata.yaml (if any) is still whole because it is replaced atomically
        remove_quietly(tmp)
        raise BagWriteError(path, exc, 'cannot write metadata') from exc
    if fsync:
        fsync_dir(folder)


def remove_quietly(path: str):
    try:
        os.remove(path)
    except OSError:
        pass


def fsync_dir(folder: str):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def read_metadata_yaml(folder: str) -> Optional[dict]:
    """The ``rosbag2_bagfile_information`` map of ``metadata.yaml`` (None if there is none).

    Only parsed here; :func:`checked_metadata` validates the fields."""
    import yaml
    path = os.path.join(folder, METADATA_FILENAME)
    if not os.path.isfile(path):
        return None
    hint = (f'the file was cut short or edited; recover_bag({folder!r}) regenerates it '
            'from the .mcap files')
    try:
        with open(path, encoding='utf-8') as f:
            doc = yaml.safe_load(f)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or type(exc).__name__
        raise BagCorruptError(path, f'not valid YAML ({problem}{where})', hint=hint,
                              recoverable=True) from exc
    except UnicodeDecodeError as exc:
        raise BagCorruptError(path, f'not UTF-8 text (byte {exc.start})', hint=hint,
                              recoverable=True) from exc
    node = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(node, dict):
        raise BagCorruptError(path, 'no rosbag2_bagfile_information map: not a rosbag2 '
                                    'metadata file', hint=hint, recoverable=True)
    return node


class _Field:
    """Typed access to one metadata.yaml map; a bad field is a BagCorruptError naming it."""

    def __init__(self, node, where: str, path: str, folder: str):
        self.node, self.where, self.path, self.folder = node, where, path, folder

    def _fail(self, key, problem):
        raise BagCorruptError(
            self.path, f'field {self.where}{key} {problem}',
            hint=f'the file was cut short or edited; recover_bag({self.folder!r}) '
                 'regenerates it from the .mcap files',
            recoverable=True)

    def get(self, key, kind, required=True):
        if key not in self.node:
            if required:
                self._fail(key, 'is missing')
            return None
        value = self.node[key]
        names = {int: 'an integer', str: 'a string', list: 'a list', dict: 'a map'}
        if kind is dict and value is None:
            return {}   # yaml-cpp writes an empty map as ~
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            self._fail(key, f'is {value!r}, not {names[kind]}')
        return value

    def sub(self, key, required=True) -> Optional[_Field]:
        value = self.get(key, dict, required)
        if value is None:
            return None
        return _Field(value, f'{self.where}{key}.', self.path, self.folder)

    def items(self, key) -> List[_Field]:
        out = []
        for i, value in enumerate(self.get(key, list)):
            if not isinstance(value, dict):
                self._fail(f'{key}[{i}]', f'is {value!r}, not a map')
            out.append(_Field(value, f'{self.where}{key}[{i}].', self.path, self.folder))
        return out


def checked_metadata(node: dict, folder: str) -> dict:
    """The fields bag_info needs, each checked for presence and type.

    Jazzy (version 9) writes all of them; custom_data came with version 6 and
    ros_distro with version 8, so older bags may lack those two."""
    path = os.path.join(folder, METADATA_FILENAME)
    root = _Field(node, '', path, folder)
    version = root.get('version', int)
    out = {
        'version': version,
        'storage_identifier': root.get('storage_identifier', str),
        'duration_ns': root.sub('duration').get('nanoseconds', int),
        'start_ns': root.sub('starting_time').get('nanoseconds_since_epoch', int),
        'message_count': root.get('message_count', int),
        'topics': [],
        'relative_file_paths': [],
        'files': [],
    }
    for entry in root.items('topics_with_message_count'):
        tm = entry.sub('topic_metadata')
        qos = tm.node.get('offered_qos_profiles')
        out['topics'].append({
            'name': tm.get('name', str), 'type': tm.get('type', str),
            'serialization_format': tm.get('serialization_format', str, False) or '',
            'message_count': entry.get('message_count', int),
            'offered_qos_profiles': qos if isinstance(qos, list) else [],
            'type_description_hash': tm.get('type_description_hash', str, False) or '',
        })
    for i, name in enumerate(root.get('relative_file_paths', list)):
        if not isinstance(name, str):
            root._fail(f'relative_file_paths[{i}]', f'is {name!r}, not a file name')
        out['relative_file_paths'].append(name)
    for entry in root.items('files') if version >= 5 or 'files' in node else []:
        out['files'].append({
            'path': entry.get('path', str),
            'message_count': entry.get('message_count', int),
            'start_ns': entry.sub('starting_time').get('nanoseconds_since_epoch', int),
            'duration_ns': entry.sub('duration').get('nanoseconds', int),
        })
    # checked in the order rosbag2 writes the fields, so a cut-off file is reported
    # at the first field it lost
    out['custom_data'] = root.get('custom_data', dict, required=version >= 6) or {}
    out['ros_distro'] = root.get('ros_distro', str, required=version >= 8)
    return out


def _outside_problem(folder: str, path: str) -> Optional[str]:
    """Why ``path`` is not a file of the bag in ``folder`` (None if it is one).

    Symlinks are resolved: a bag reads, renames and rewrites only what lies in
    its own folder, whatever its metadata.yaml or its links say."""
    root = os.path.realpath(folder)
    real = os.path.realpath(path)
    if real == root:
        return 'is the bag folder itself, not a file in it'
    if os.path.commonpath([root, real]) == root:
        return None
    if os.path.islink(path):
        return f'is a symlink to {real}, outside the bag folder'
    return 'is outside the bag folder'


def listed_files(folder: str, node: dict) -> List[str]:
    """The paths metadata.yaml's relative_file_paths name, each checked to lie in ``folder``."""
    meta_path = os.path.join(folder, METADATA_FILENAME)
    names = node.get('relative_file_paths')
    if not isinstance(names, list):
        problem = 'is missing' if names is None else f'is {names!r}, not a list'
        raise BagCorruptError(meta_path, f'field relative_file_paths {problem}',
                              hint=f'recover_bag({folder!r}) regenerates it from the .mcap '
                                   'files', recoverable=True)
    files, seen = [], set()
    for name in names:
        problem = None
        if not isinstance(name, str) or not name or '\0' in name:
            problem = 'is not a file name'
        elif os.path.isabs(name):
            problem = 'is an absolute path; entries are relative to the bag folder'
        else:
            path = os.path.join(folder, name)
            problem = _outside_problem(folder, path)
            if problem is None and os.path.realpath(path) in seen:
                problem = 'names a file listed before'
        if problem:
            raise BagCorruptError(
                meta_path, f'relative_file_paths entry {name!r} {problem}',
                hint='a bag only touches files inside its own folder; fix the entry, or '
                     f'delete metadata.yaml and run recover_bag({folder!r}) to rebuild it '
                     'from the .mcap files in the folder',
                recoverable=False)
        seen.add(os.path.realpath(path))
        files.append(path)
    return files


def check_in_folder(folder: str, paths: Iterable[str]) -> List[str]:
    paths = list(paths)
    for path in paths:
        problem = _outside_problem(folder, path)
        if problem:
            raise BagCorruptError(path, problem,
                                  hint='a bag only touches files inside its own folder; '
                                       'replace the link by the file it points to',
                                  recoverable=False)
    return paths

