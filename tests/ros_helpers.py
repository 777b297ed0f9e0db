"""Helpers for tests that talk to the ROS 2 graph.

Importable without ROS: rclpy and ament_index_python are imported lazily, so
tests of the plain-Python core never need them. Fixtures wrapping these are in
conftest.py.
"""
from __future__ import annotations

import errno
import fcntl
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence

REPO_ROOT = Path(__file__).resolve().parents[1]
INSTALL_DIR = REPO_ROOT / 'install'

# Domain ids 1..101 (0 is everybody's default; ids above 101 can collide with
# the ephemeral port range on Linux).
DOMAIN_ID_MIN, DOMAIN_ID_MAX = 1, 101
_LOCK_DIR = Path(tempfile.gettempdir()) / 'ucika-ros-domain-locks'
_domain_lock_fd: int | None = None


def claim_ros_domain_id() -> int:
    """Pick a ROS_DOMAIN_ID no other test run on this machine holds.

    Starts at a pid-derived id and takes the first one whose lock file can be
    flock()ed; the lock is held until this process exits, so concurrent test
    runs always get different domains.
    """
    global _domain_lock_fd
    if _domain_lock_fd is not None:
        return int(os.environ['ROS_DOMAIN_ID'])
    _LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
    span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    start = os.getpid() % span
    for i in range(span):
        domain = DOMAIN_ID_MIN + (start + i) % span
        fd = os.open(_LOCK_DIR / f'{domain}.lock', os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                continue
            raise
        _domain_lock_fd = fd
        return domain
    raise RuntimeError(f'all ROS domain ids {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} are taken')


def isolate_ros_environment() -> int:
    """Give this process (and the processes it starts) a private ROS graph.

    Must run before rclpy.init(). Returns the domain id.
    """
    domain = claim_ros_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)          # deprecated in Jazzy
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='ucika-ros-log-'))
    os.environ.setdefault('PYTHONUNBUFFERED', '1')
    return domain


def installed_executable(package: str, executable: str) -> Path:
    """Path of an executable the way ``ros2 run`` finds it.

    ``ros2 run`` looks the package prefix up in the ament index and runs
    ``<prefix>/lib/<package>/<executable>``.
    """
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f'no executable {executable!r} in package {package!r}: {path}')
    return path


def _die_with_parent() -> None:
    """In the child: SIGTERM when the test process dies, so a killed test run leaves no nodes behind.

    SIGINT back to its default too: a shell ignores it for the commands it runs in the background,
    the ignore is inherited, and the tests' Ctrl-C must reach the child as a terminal's would.
    """
    import ctypes
    import sys

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    if sys.platform.startswith('linux'):
        ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)  # 1: PR_SET_PDEATHSIG


def alive(pid: int) -> bool:
    """pid exists and is not a zombie (an orphan's zombie may never be reaped in a container)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def children_of(pid: int) -> list[int]:
    """Pids whose parent is pid (from /proc)."""
    found = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / 'stat').read_text()
            except OSError:
                continue
            if int(stat.rsplit(')', 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def start_process(argv: Sequence[str | os.PathLike], log_path: Path | None = None,
                  env: dict | None = None) -> subprocess.Popen:
    """Start argv with the current environment (plus env), output to log_path."""
    full_env = dict(os.environ)
    if env:
        full_env.update(env)
    out = open(log_path, 'wb') if log_path is not None else subprocess.DEVNULL
    try:
        proc = subprocess.Popen([os.fspath(a) for a in argv], env=full_env,
                                stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT,
                                preexec_fn=_die_with_parent)
    finally:
        if log_path is not None:
            out.close()
    proc.log_path = log_path  # type: ignore[attr-defined]
    return proc


def start_installed(package: str, executable: str, args: Iterable[str] = (),
                    log_path: Path | None = None, env: dict | None = None) -> subprocess.Popen:
    """Exec ``install/<package>/lib/<package>/<executable>`` like ``ros2 run``."""
    return start_process([installed_executable(package, executable), *args],
                         log_path=log_path, env=env)


def process_log(proc: subprocess.Popen) -> str:
    path = getattr(proc, 'log_path', None)
    if path is None or not Path(path).exists():
        return '(no log)'
    return Path(path).read_text(errors='replace')


#: How long a stopped node may stay in another participant's view of the graph [s]. Its DDS
#: participant announces its removal once, best-effort; where that one message is lost, the peers
#: drop the participant only when its lease runs out (Fast DDS's default lease: 20 s, renewed every
#: 3 s). A CI run once saw the simulator still listed 10 s after a clean exit 0; that loss is the
#: likeliest cause (it did not recur in 80 runs on an idle machine).
GRAPH_LEAVE_TIMEOUT_S = 30.0


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGINT,
                 timeout: float = 15.0) -> int:
    """Send sig, wait up to timeout for exit and return the exit code.

    On timeout the process is killed and AssertionError raised.
    """
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
        raise AssertionError(
            f'{proc.args[0]} did not exit within {timeout} s of signal {sig}; '
            f'log:\n{process_log(proc)}')


def assert_clean_stop(proc: subprocess.Popen, sig: int = signal.SIGINT,
                      timeout: float = 15.0) -> None:
    """Stop proc with sig and assert it exits with code 0 (the nodes' clean exit)."""
    code = stop_process(proc, sig, timeout)
    assert code == 0, (f'{proc.args[0]} exited with {code} after signal {sig}; '
                       f'log:\n{process_log(proc)}')


def wait_until(predicate: Callable[[], bool], timeout: float, period: float = 0.05,
               spin: Callable[[float], None] | None = None) -> bool:
    """Poll predicate until true or timeout; spin(period) (if given) between polls."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        if spin is not None:
            spin(period)
        else:
            time.sleep(period)


def wait_for_node(node, name: str, namespace: str = '/', timeout: float = 15.0,
                  proc: subprocess.Popen | None = None) -> None:
    """Wait until node ``namespace/name`` shows up in the ROS graph seen by node.

    If proc is given and exits meanwhile, fail at once with its log.
    """
    def present() -> bool:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f'{proc.args[0]} exited with {proc.returncode} before '
                                 f'node {name} appeared; log:\n{process_log(proc)}')
        return (name, namespace) in node.get_node_names_and_namespaces()

    if not wait_until(present, timeout, period=0.1):
        seen = sorted(node.get_node_names_and_namespaces())
        log = process_log(proc) if proc is not None else ''
        raise AssertionError(f'node {namespace.rstrip("/")}/{name} not in the ROS graph '
                             f'after {timeout} s; graph: {seen}\n{log}')


def spin_until(executor, predicate: Callable[[], bool], timeout: float) -> bool:
    """Spin executor (once per step) until predicate() or timeout; return predicate()."""
    return wait_until(predicate, timeout, period=0.05,
                      spin=lambda t: executor.spin_once(timeout_sec=t))
