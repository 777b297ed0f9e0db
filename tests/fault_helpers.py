"""Shared by the fault suites (tests/test_faults_*.py): the tally and its summary line, small disks."""

import contextlib
import os
import subprocess
from pathlib import Path

import pytest


def new_tally(data_lost: bool = True, silently_wrong: bool = False) -> dict:
    """Counts of a fault suite: cases tried, handled with a clear error, crashes, hangs (and, with
    ``silently_wrong``, refusals in one line that do not name the cause ("unclear") and results
    silently wrong: exit 0 where a refusal or another answer was due; and data lost)."""
    judged = {'unclear': 0, 'silently wrong': 0} if silently_wrong else {}
    return {'tried': 0, 'handled': 0, 'crashes': 0, 'hangs': 0, **judged, **({'data lost': 0} if data_lost else {})}


def count_case(tally: dict, clear: bool, crashed: bool = False, hung: bool = False, wrong: bool = False,
               lost: bool = False) -> None:
    """Count one case: handled when ``clear`` and none of the faults; unclear when it is none of them
    (a suite's tally from :func:`new_tally` with ``silently_wrong``)."""
    tally['tried'] += 1
    tally['crashes'] += crashed
    tally['hangs'] += hung
    tally['silently wrong'] += wrong
    tally['data lost'] += lost
    tally['unclear'] += not (clear or crashed or hung or wrong or lost)
    tally['handled'] += clear and not (crashed or hung or wrong or lost)


def summary_line(suite: str, tally: dict) -> str:
    # a suite that counts wrong answers also counts right ones as handled
    how = '(a clear error or the right result)' if 'silently wrong' in tally else 'with a clear error'
    line = (f"{suite} fault suite: {tally['tried']} cases tried, {tally['handled']} handled "
            f"{how}, {tally['crashes']} crashes, {tally['hangs']} hangs")
    for extra in ('unclear', 'silently wrong'):
        line += f", {tally[extra]} {extra}" if extra in tally else ''
    return line + (f", {tally['data lost']} data lost" if 'data lost' in tally else '')


def print_summary(request, suite: str, tally: dict) -> None:
    """Write the suite's summary line to the terminal, past pytest's capture."""
    line = summary_line(suite, tally)
    plugins = request.config.pluginmanager
    reporter = plugins.get_plugin('terminalreporter')
    capture = plugins.get_plugin('capturemanager')
    if reporter is None or capture is None:
        print(line)
        return
    # teardown output is captured; the summary is meant to be seen on every run
    with capture.global_and_fixture_disabled():
        reporter.write_line('')
        reporter.write_line(line)


def summary_fixture(suite: str, tally: dict):
    """A module-scoped autouse fixture that prints the suite's summary line once its cases ran."""

    @pytest.fixture(scope='module', autouse=True)
    def fault_summary(request):
        yield tally
        print_summary(request, suite, tally)

    return fault_summary


@contextlib.contextmanager
def mounted_tmpfs(mount_point: Path, size: str = '64k'):
    """A tmpfs of ``size`` at mount_point (made here); skips the test where one cannot be mounted."""
    if os.geteuid() != 0:
        pytest.skip('mounting a small tmpfs for the full and read-only disk cases needs root')
    mount_point.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(mount_point)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here ({done.stderr.strip()}): the full and read-only '
                    'disk cases need one')
    try:
        yield mount_point
    finally:
        if subprocess.run(['umount', str(mount_point)], capture_output=True, check=False).returncode:
            subprocess.run(['umount', '-l', str(mount_point)], capture_output=True, check=False)


def remount(mount_point: Path, options: str) -> None:
    """``mount -o remount,<options>`` (ro, or size=...); skips the test where that is refused."""
    done = subprocess.run(['mount', '-o', f'remount,{options}', str(mount_point)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f'cannot remount the tmpfs {options} ({done.stderr.strip()})')


def fill(mount_point: Path, leave: int) -> None:
    """Fill the file system until at most ``leave`` bytes are free."""
    filler = mount_point / 'filler'
    with open(filler, 'wb', buffering=0) as f:
        try:
            while True:
                st = os.statvfs(mount_point)
                free = st.f_bavail * st.f_frsize
                if free <= leave:
                    break
                f.write(b'\0' * min(4096, free - leave))
                f.flush()
        except OSError:
            pass


def snapshot(path: Path) -> dict:
    """Bytes and mtime of every file under ``path`` (or of the file itself)."""
    if path.is_file() or path.is_symlink():
        paths = [path]
    elif path.is_dir():
        paths = sorted(p for p in path.rglob('*'))
    else:
        return {}
    out = {}
    for p in paths:
        if p.is_symlink():
            out[p] = ('link', os.readlink(p))
        elif p.is_file():
            out[p] = (p.read_bytes(), p.stat().st_mtime_ns)
        else:
            out[p] = ('dir',)
    return out
