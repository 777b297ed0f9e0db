"""The colcon install space looks like ROS 2 expects, and its nodes start and stop."""
import ast
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from ros_helpers import (GRAPH_LEAVE_TIMEOUT_S, INSTALL_DIR, REPO_ROOT, installed_executable,
                         wait_for_node, wait_until)

# (package, executable, node name it creates or None for non-node tools)
EXECUTABLES = [
    ('ucika_sim', 'simulator', 'simulator'),
    ('ucika_sim', 'tail_driver', 'tail_driver'),
    ('ucika_sim', 'foxglove_bridge', 'foxglove_bridge'),
    ('ucika_optimiser', 'optimiser', 'optimiser'),
    ('ucika_sim', 'ucika-evaluate', None),
    ('ucika_sim', 'ucika-figures', None),
    ('ucika_optimiser', 'ucika-bag', None),
    ('ucika_optimiser', 'ucika-replay', None),
    ('ucika_optimiser', 'ucika-main', None),
]
NODES = [e for e in EXECUTABLES if e[2] is not None]
# Arguments a node needs to start beside others: the bridge's default port 8765 may be taken.
NODE_ARGS = {'foxglove_bridge': ('--ros-args', '-p', 'port:=0')}
PACKAGES = ['ucika_msgs', 'ucika_sim', 'ucika_optimiser']


@pytest.mark.parametrize('package, executable, _node', EXECUTABLES)
def test_executable_installed(package, executable, _node):
    path = INSTALL_DIR / package / 'lib' / package / executable
    assert path.is_file(), f'{path} missing (entry point not installed to lib/<pkg>?)'
    assert os.access(path, os.X_OK), f'{path} is not executable'
    # What `ros2 run` resolves through the ament index is that same file.
    assert installed_executable(package, executable) == path
    # Console scripts must run the venv's interpreter, not some other python.
    shebang = path.read_text().splitlines()[0]
    assert shebang.startswith('#!'), shebang
    assert Path(shebang[2:].split()[0]).parent == Path(sys.prefix) / 'bin', shebang


@pytest.mark.parametrize('package', PACKAGES)
def test_package_registered_in_ament_index(package):
    from ament_index_python.packages import (get_package_prefix,
                                             get_package_share_directory)

    marker = INSTALL_DIR / package / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
    assert marker.is_file(), f'ament index marker {marker} missing'
    assert get_package_prefix(package) == str(INSTALL_DIR / package)
    share = get_package_share_directory(package)
    assert share == str(INSTALL_DIR / package / 'share' / package)
    manifest = ET.parse(os.path.join(share, 'package.xml')).getroot()
    assert manifest.get('format') == '3'
    assert manifest.findtext('name') == package
    source_manifest = ET.parse(REPO_ROOT / 'src' / package / 'package.xml').getroot()
    assert manifest.findtext('version') == source_manifest.findtext('version')


def test_core_package_does_not_import_ros():
    """`import ucika_sim` works for plain-Python users: it must not pull in rclpy."""
    code = 'import sys, ucika_sim; assert "rclpy" not in sys.modules, "rclpy imported"'
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr


#: The layers that must stay free of ROS: a plain-Python user imports them without rclpy or messages.
ROS_FREE_LAYERS = ['ucika_sim.physics', 'ucika_optimiser.strategies']


@pytest.mark.parametrize('layer', ROS_FREE_LAYERS)
def test_the_physics_and_the_strategies_import_no_ros(layer):
    code = (
        'import importlib, pkgutil, sys\n'
        f'layer = importlib.import_module({layer!r})\n'
        'names = [info.name for info in pkgutil.walk_packages(layer.__path__, layer.__name__ + ".")]\n'
        'for name in names: importlib.import_module(name)\n'
        'ros = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy" or m.split(".")[0].endswith("_msgs"))\n'
        'assert len(names) >= 5, names\n'
        'assert not ros, ros\n'
    )
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def _import_graph():
    """{module: modules of the two packages it imports (anywhere in its body)} from the sources."""
    modules = {}
    for package in ('ucika_sim', 'ucika_optimiser'):
        root = REPO_ROOT / 'src' / package / package
        for path in root.rglob('*.py'):
            parts = path.relative_to(root.parent).with_suffix('').parts
            modules['.'.join(parts[:-1] if parts[-1] == '__init__' else parts)] = path
    graph = {}
    for name, path in modules.items():
        base = name if path.name == '__init__.py' else name.rpartition('.')[0]
        imported = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parent = '.'.join(base.split('.')[: len(base.split('.')) - node.level + 1])
                    module = f'{parent}.{node.module}' if node.module else parent
                else:
                    module = node.module
                imported.add(module)
                imported.update(f'{module}.{alias.name}' for alias in node.names)
        graph[name] = {other for other in imported if other in modules and other != name}
    return graph, modules


def test_no_import_circles():
    graph, _ = _import_graph()
    state, path, circles = {}, [], []

    def visit(name):
        state[name] = 'open'
        path.append(name)
        for other in sorted(graph[name]):
            if state.get(other) == 'open':
                circles.append(' -> '.join(path[path.index(other):] + [other]))
            elif other not in state:
                visit(other)
        path.pop()
        state[name] = 'done'

    for name in sorted(graph):
        if name not in state:
            visit(name)
    assert len(graph) > 40 and not circles, circles


#: Modules allowed past MAX_MODULE_LINES, each for the reason the README's layout section gives.
LONG_MODULES = {'ucika_sim.physics.physical_batch', 'ucika_optimiser.strategies.pso', 'ucika_optimiser.strategies.mopso'}
MAX_MODULE_LINES = 700
README = REPO_ROOT / 'README.md'


def test_no_module_is_longer_than_700_lines():
    _, modules = _import_graph()
    long = {name: len(path.read_text().splitlines()) for name, path in modules.items()}
    named = README.read_text()
    long = {name: lines for name, lines in long.items() if lines > MAX_MODULE_LINES and name not in LONG_MODULES}
    assert not long, long
    for name in LONG_MODULES:  # each exception is named, with its reason, in the README
        assert name in modules and f"`{name.replace('.', '/')}.py`" in named, name


@pytest.mark.timeout(90)  # start-up 20 s, stop 15 s and leaving the graph 30 s at worst
@pytest.mark.parametrize('package, executable, node_name', NODES)
def test_node_starts_like_ros2_run_and_stops_on_sigint(package, executable, node_name,
                                                      ros_node, ros_processes):
    proc = ros_processes.run(package, executable, *NODE_ARGS.get(executable, ()))
    wait_for_node(ros_node, node_name, timeout=20, proc=proc)
    ros_processes.assert_clean_stop(proc, signal.SIGINT, timeout=15)
    # Gone from the graph once stopped.
    assert wait_until(lambda: (node_name, '/') not in ros_node.get_node_names_and_namespaces(),
                      timeout=GRAPH_LEAVE_TIMEOUT_S), f'{node_name} still in the graph after exit'


@pytest.mark.timeout(150)
@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_node_stops_cleanly_when_signalled_during_startup(sig, ros_node, ros_processes):
    """The node shows up in the graph while its constructor still runs; a signal
    then (or while the executor is set up) must still give a clean exit 0.
    Repeated because the window is a few milliseconds wide (plain rclpy.spin()
    failed about 4 in 10 of these)."""
    for _ in range(5):
        proc = ros_processes.run('ucika_sim', 'simulator')
        wait_for_node(ros_node, 'simulator', timeout=20, proc=proc)
        ros_processes.assert_clean_stop(proc, sig, timeout=15)
        assert wait_until(lambda: ('simulator', '/') not in ros_node.get_node_names_and_namespaces(),
                          timeout=GRAPH_LEAVE_TIMEOUT_S), 'simulator still in the graph after exit'


@pytest.mark.timeout(60)
def test_node_accepts_ros_arguments(ros_node, ros_processes):
    """Remapping the node name through --ros-args reaches rclpy.init(args=...)."""
    proc = ros_processes.run('ucika_sim', 'tail_driver', '--ros-args', '-r', '__node:=tail_driver_2',
                             '-r', '__ns:=/fish')
    wait_for_node(ros_node, 'tail_driver_2', namespace='/fish', timeout=20, proc=proc)
    ros_processes.assert_clean_stop(proc)


@pytest.mark.timeout(60)
def test_docker_entrypoint_runs_a_node_by_name(ros_node, ros_processes):
    """docker/entrypoint.sh (the image's ENTRYPOINT) sources env.sh and execs the node."""
    proc = ros_processes.run_argv(REPO_ROOT / 'docker' / 'entrypoint.sh', 'optimiser')
    wait_for_node(ros_node, 'optimiser', timeout=20, proc=proc)
    ros_processes.assert_clean_stop(proc, signal.SIGINT, timeout=15)


def test_env_sh_puts_the_ucika_tools_on_path_but_not_bare_node_names():
    """Before: install/<package>/lib/<package> went on PATH, so `simulator` and `foxglove_bridge`
    (the official bridge's name) shadowed other packages' executables."""
    script = (
        f'source {REPO_ROOT}/scripts/env.sh >/dev/null 2>&1; '
        'for name in ucika-main ucika-bag ucika-evaluate ucika-record simulator tail_driver foxglove_bridge optimiser recorder; do '
        'printf "%s=%s\\n" "$name" "$(command -v "$name" || true)"; done'
    )
    result = subprocess.run(['bash', '-c', script], capture_output=True, text=True, timeout=60,
                            env={'PATH': '/usr/local/bin:/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp')})
    found = dict(line.split('=', 1) for line in result.stdout.splitlines())
    assert all(found[name] for name in ('ucika-main', 'ucika-bag', 'ucika-evaluate', 'ucika-record')), found
    assert not any(found[name] for name in ('simulator', 'tail_driver', 'foxglove_bridge', 'optimiser', 'recorder')), found
