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
