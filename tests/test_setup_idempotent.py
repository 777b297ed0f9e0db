"""scripts/setup.sh on an up-to-date workspace detects no change and touches nothing."""
import os
import subprocess

import pytest

from ros_helpers import REPO_ROOT


def snapshot(root):
    """{relative path: (size, mtime_ns)} of the regular files and symlinks under root.

    Byte-code caches are left out: importing the installed packages writes them.
    """
    state = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d != '__pycache__']
        for name in filenames:
            path = os.path.join(dirpath, name)
            st = os.lstat(path)
            state[os.path.relpath(path, root)] = (st.st_size, st.st_mtime_ns)
    return state


@pytest.mark.timeout(120)
def test_second_setup_run_changes_nothing():
    install, log = REPO_ROOT / 'install', REPO_ROOT / 'log'
    venv_stamp = REPO_ROOT / '.venv' / '.ucika-pip-stamp'
    assert install.is_dir() and venv_stamp.is_file(), 'run scripts/setup.sh first'
    before = snapshot(install), snapshot(log), os.stat(venv_stamp).st_mtime_ns

    result = subprocess.run(['bash', str(REPO_ROOT / 'scripts' / 'setup.sh')],
                            capture_output=True, text=True, timeout=110)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert 'python packages up to date (stamp matches), nothing to do' in out, out
    assert any(line.startswith('setup.sh: build up to date') and line.endswith('nothing to do')
               for line in out.splitlines()), out
    assert 'installing pinned packages' not in out and 'building' not in out, out

    after = snapshot(install), snapshot(log), os.stat(venv_stamp).st_mtime_ns
    assert after[0] == before[0], 'install/ changed on a no-op setup run'
    assert after[1] == before[1], 'log/ changed: colcon ran on a no-op setup run'
    assert after[2] == before[2], 'pip stamp rewritten on a no-op setup run'


CACHE_PROBE = """
import numba
from numba.core.registry import CPUDispatcher
from ucika_sim.physics import batch, live, physical_batch
from ucika_sim.physics.warm_up import warm_kernels
warm_kernels()
compiled = [
    f"{module.__name__}.{name}"
    for module in (batch, live, physical_batch)
    for name, value in vars(module).items()
    if isinstance(value, CPUDispatcher) and value._cache.__class__.__name__ != "NullCache" and value.stats.cache_misses
]
print("compiled:", compiled)
"""


@pytest.mark.timeout(120)
def test_setup_leaves_numbas_cache_warm():
    """After setup, a fresh process loads every cached kernel the simulator starts with: none is compiled."""
    assert (REPO_ROOT / 'install' / '.ucika-kernels-stamp').is_file(), 'run scripts/setup.sh first'
    result = subprocess.run(['python', '-c', CACHE_PROBE], capture_output=True, text=True, timeout=110)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'compiled: []' in result.stdout, result.stdout
