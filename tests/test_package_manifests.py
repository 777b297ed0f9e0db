"""package.xml names only rosdep keys that resolve on Jazzy's platform, so
``rosdep install --from-paths src --ignore-src`` succeeds on a full ROS install."""

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: The python3-* keys of rosdistro's rosdep/python.yaml (read at commit 000730dc) with a rule for Ubuntu
#: noble (24.04, Jazzy): ``ubuntu: [pkg]`` or ``'*'``. Keys looked up and not
#: there for noble: python3-numba (bionic and focal only), python3-mcap,
#: python3-mcap-ros2-support, python3-pyarrow, python3-cma (no key at all);
#: those come from pip (requirements.txt, docs/development.md "Building on a full ROS 2 Jazzy install").
PYTHON_KEYS_ON_NOBLE = {
    "python3-numpy", "python3-scipy", "python3-matplotlib", "python3-tqdm", "python3-pandas",
    "python3-yaml", "python3-pytest", "python3-psutil",
}
NOT_ON_NOBLE = {"python3-numba", "python3-mcap", "python3-mcap-ros2-support", "python3-pyarrow", "python3-cma"}


def manifests():
    return sorted(REPO.glob("src/*/package.xml"))


@pytest.mark.parametrize("path", manifests(), ids=lambda p: p.parent.name)
def test_python_dependencies_are_rosdep_keys_that_resolve_on_noble(path):
    root = ET.parse(path).getroot()
    keys = {element.text.strip() for tag in ("depend", "exec_depend", "build_depend", "test_depend")
            for element in root.iter(tag)}
    python_keys = {key for key in keys if key.startswith("python")}
    assert not python_keys & NOT_ON_NOBLE
    assert python_keys <= PYTHON_KEYS_ON_NOBLE, python_keys - PYTHON_KEYS_ON_NOBLE


def imported_top_level_names(package_dir: Path) -> set:
    import ast

    names = set()
    for path in package_dir.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", ["ucika_sim", "ucika_optimiser"])
def test_every_ros_package_the_code_imports_is_a_dependency(package):
    # Before: ucika_sim imported ament_index_python and builtin_interfaces without naming them.
    from ament_index_python.packages import get_packages_with_prefixes

    ros_packages = set(get_packages_with_prefixes())
    root = ET.parse(REPO / "src" / package / "package.xml").getroot()
    declared = {element.text.strip() for tag in ("depend", "exec_depend") for element in root.iter(tag)}
    imported = imported_top_level_names(REPO / "src" / package / package) & ros_packages
    assert imported - {package} <= declared, sorted(imported - {package} - declared)
