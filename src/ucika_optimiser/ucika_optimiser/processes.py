"""Starting installed executables the way ``ros2 run`` does, and stopping them cleanly.

The ``ros2`` command line and ``ros2 launch`` are not part of the PyPI wheels;
these few lines do what the local launch of the main job needs.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ament_index_python.packages import get_package_prefix


def executable_path(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>``, the file ``ros2 run package executable`` runs."""
    path = Path(get_package_prefix(package)) / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f"no executable {executable!r} in package {package!r} ({path})")
    return path


_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux; elsewhere nothing).

    A parent killed outright (SIGKILL, OOM) runs no clean-up, so without this
    its simulator workers and optimiser would live on as orphans. SIGTERM, not
    SIGKILL, lets the node close its bag.
    """
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def start(package: str, executable: str, *args: str, log_path=None, inherit_output=False, env=None) -> subprocess.Popen:
    """Start an installed executable with the current environment (updated with ``env``); it gets SIGTERM if this process dies."""
    argv = [str(executable_path(package, executable)), *args]
    environment = {**os.environ, **env} if env else None
    if inherit_output:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, preexec_fn=die_with_parent, env=environment)
    log = open(log_path, "wb") if log_path else subprocess.DEVNULL
    try:
        return subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, preexec_fn=die_with_parent, env=environment
        )
    finally:
        if log_path:
            log.close()


def stop(process: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """SIGINT (like Ctrl-C), then SIGKILL after timeout_s; returns the exit code."""
    return stop_all([process], timeout_s)[0]


def stop_all(group, timeout_s: float = 10.0) -> list:
    """:func:`stop` for several processes at once: SIGINT to all, then one shared deadline
    (so n processes take at most timeout_s, not n times it); returns their exit codes."""
    group = list(group)
    for process in group:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for process in group:
        try:
            process.wait(max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return [process.returncode for process in group]
