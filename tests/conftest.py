"""Shared pytest setup for the whole workspace.

Isolation: on import (before any test can call rclpy.init) this process claims
a ROS_DOMAIN_ID in 1..101 that no other test run on this machine holds (lock
files, see ros_helpers.claim_ros_domain_id) and limits discovery to localhost,
so concurrent runs never see each other's nodes. Processes started by the
helpers inherit that environment.

Fixtures for ROS tests: ros_context, ros_node, make_node, ros_executor,
ros_processes (start installed executables like ``ros2 run``, stopped at
teardown). Plain functions: see ros_helpers.py.
"""
import itertools
import os
import pathlib
import signal
import sys

import pytest

import ros_helpers

# The benchmarks' reference values (benchmarks/bench_convergence.py BEST_KNOWN) are the tests' too.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / 'benchmarks'))

ROS_DOMAIN_ID = ros_helpers.isolate_ros_environment()

_node_counter = itertools.count()


def pytest_report_header(config):
    return (f'ROS_DOMAIN_ID={ROS_DOMAIN_ID} '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
            f'RMW_IMPLEMENTATION={os.environ.get("RMW_IMPLEMENTATION", "(default)")}')


def _require_ros():
    if os.environ.get('_ROS_WHEELS_BOOTSTRAP_COMPLETE') != '1':
        pytest.fail('ROS environment not set up: run scripts/test.sh, or '
                    '`source scripts/env.sh` before pytest', pytrace=False)
    try:
        import rclpy  # noqa: F401
    except ImportError as exc:  # pragma: no cover - environment problem
        pytest.fail(f'cannot import rclpy ({exc}); run scripts/setup.sh', pytrace=False)


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context (not the global one); shut down afterwards."""
    _require_ros()
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def make_node(ros_context):
    """Factory: make_node('name') -> rclpy Node in ros_context, destroyed at teardown."""
    from rclpy.node import Node

    nodes = []

    def factory(name=None, **kwargs):
        if name is None:
            name = f'test_node_{os.getpid()}_{next(_node_counter)}'
        node = Node(name, context=ros_context, **kwargs)
        nodes.append(node)
        return node

    yield factory
    for node in reversed(nodes):
        node.destroy_node()


@pytest.fixture
def ros_node(make_node):
    """One rclpy Node in ros_context, for looking at the graph or talking to it."""
    return make_node()


@pytest.fixture
def ros_executor(ros_context):
    """A SingleThreadedExecutor on ros_context; add nodes with executor.add_node()."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_context)
    yield executor
    executor.shutdown(timeout_sec=1.0)


class RosProcesses:
    """Starts installed executables as ``ros2 run`` would, and cleans them up."""

    def __init__(self, log_dir):
        self._log_dir = log_dir
        self._procs = []

    def run(self, package, executable, *args, env=None):
        """Exec install/<package>/lib/<package>/<executable> with the current env."""
        log = self._log_dir / f'{package}.{executable}.{len(self._procs)}.log'
        proc = ros_helpers.start_installed(package, executable, args, log_path=log, env=env)
        self._procs.append(proc)
        return proc

    def run_argv(self, *argv, env=None):
        """Start any command (e.g. a helper script) with the current env."""
        log = self._log_dir / f'proc.{len(self._procs)}.log'
        proc = ros_helpers.start_process(argv, log_path=log, env=env)
        self._procs.append(proc)
        return proc

    stop = staticmethod(ros_helpers.stop_process)
    assert_clean_stop = staticmethod(ros_helpers.assert_clean_stop)

    def cleanup(self):
        for proc in self._procs:
            if proc.poll() is None:
                try:
                    ros_helpers.stop_process(proc, signal.SIGINT, timeout=5)
                except AssertionError:
                    pass  # killed by stop_process


@pytest.fixture
def ros_processes(tmp_path):
    """Start installed executables (run) or helper commands (run_argv); all stopped at teardown."""
    _require_ros()
    procs = RosProcesses(tmp_path)
    yield procs
    procs.cleanup()
