"""Forged run bags and disk faults given to the optimiser and ``ucika-main``: each must end cleanly.

The optimiser runs as ``ros2 run`` starts it, on one simulator worker of this
run's ROS domain. A case passes when the process exits non-zero with exactly
one error line naming what was wrong (the episode and the metric of a forged
bag, the path and the cause of a disk fault), prints no traceback, and loses
nothing: a refused resume leaves its run folder as it was, a run that hits a
full disk keeps its flushed episodes for ``ucika-bag recover`` and a resume.
A bag whose impossible episodes are evaluated again must give the true run.

The module ends with one summary line: cases tried, handled with a clear
error, crashes, hangs, data lost.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fault_helpers import count_case, fill, mounted_tmpfs, new_tally, remount, snapshot, summary_fixture
from ros_helpers import installed_executable, start_installed, stop_process

TIMEOUT_S = 120
#: Longest start-up of a node on a busy 2-core machine, well below the worker waits used here.
START_S = 25.0
WORKER = '/faults_worker'
#: Small and quick: 10 s episodes, 5 particles.
EPISODE = ('-p', 'duration_s:=10.0', '-p', 'steady_start_s:=5.0', '-p', 'n_particles:=5')

_tally = new_tally(silently_wrong=True)

fault_summary = summary_fixture('optimiser', _tally)


@pytest.fixture(scope='module')
def worker(tmp_path_factory):
    log = tmp_path_factory.mktemp('worker') / 'simulator.log'
    proc = start_installed('ucika_sim', 'simulator', ['--ros-args', '-r', f'__ns:={WORKER}'], log_path=log)
    yield proc
    stop_process(proc, signal.SIGINT, timeout=15)


def _without_dac_override():
    """In the child: drop the capabilities that let root ignore file modes (from the bounding set, so exec keeps them dropped)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for capability in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
        if libc.prctl(24, capability, 0, 0, 0) != 0:  # 24: PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), 'prctl(PR_CAPBSET_DROP) failed')


def optimiser(*args, workers=(WORKER,), worker_wait_s=60.0, timeout=TIMEOUT_S, preexec_fn=None):
    """Run the optimiser to its end: (exit code, its output, seconds taken); None for the code if it hung.

    The worker wait is long (60 s) because a busy machine can take that long to answer; a run that must
    stop before waiting says so with ``within``, and one without workers names its own wait."""
    argv = [installed_executable('ucika_optimiser', 'optimiser'), '--ros-args', '-p', 'progress_bar:=false',
            '-p', f"workers:=[{', '.join(repr(w) for w in workers)}]", '-p', f'worker_wait_s:={worker_wait_s}', *args]
    started = time.monotonic()
    try:
        done = subprocess.run([os.fspath(a) for a in argv], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, timeout=timeout, check=False,
                              preexec_fn=preexec_fn)
    except subprocess.TimeoutExpired as expired:
        return None, (expired.stdout or b'').decode(errors='replace') if isinstance(expired.stdout, bytes) else (expired.stdout or ''), timeout
    return done.returncode, done.stdout, time.monotonic() - started


def judge(code, output, words, lost=False, took=None, within=None):
    """Count the outcome of a case that must fail cleanly; the error line is returned."""
    hung = code is None or (within is not None and took > within)
    crashed = 'Traceback' in output or (code is not None and code not in (1, 2))
    errors = [line for line in output.splitlines() if '[ERROR]' in line or line.startswith('ucika-main: ')]
    clear = code not in (None, 0) and len(errors) == 1 and all(word in errors[0] for word in words)
    count_case(_tally, clear, crashed, hung, wrong=code == 0, lost=lost)  # wrong: it went on as if nothing were wrong
    assert code is not None, f'no exit within {TIMEOUT_S} s:\n{output}'
    assert not hung, f'took {took:.1f} s, more than {within} s: it waited before checking\n{output}'
    assert not crashed, output
    assert code != 0 and len(errors) == 1, output
    assert all(word in errors[0] for word in words), errors[0]
    assert not lost, 'a file of the run folder changed'
    print(f'handled' + (f' in {took:.1f} s' if took is not None else '') + f': {errors[0]}')
    return errors[0]


def judge_recovery(ok: bool, lost: bool = False):
    """Count a case whose right outcome is a correct recovery (a true run despite the damage)."""
    _tally['tried'] += 1
    _tally['handled'] += ok and not lost
    _tally['silently wrong'] += not ok  # it finished, with another result than the true one
    _tally['data lost'] += lost


# ---------------------------------------------------------------- forged bags

@pytest.fixture(scope='module')
def finished_run(worker, tmp_path_factory):
    """A finished paper run (5 particles x 8 iterations) and the episodes of its bag."""
    from ucika_sim.bag import read_bag

    run = tmp_path_factory.mktemp('base') / 'run'
    code, output, _ = optimiser('-p', f'run_folder:={run}', *EPISODE, '-p', 'n_iterations:=8',
                                '-p', 'record_best_trajectory:=false', worker_wait_s=60.0)
    assert code == 0, output
    episodes = [m.message for m in read_bag(run / 'bag', topics=['/optimiser/episodes'], decode='ros')]
    return run, episodes


def rewrite_bag(folder: Path, index: int, **fields):
    """The bag rewritten through BagWriter (valid CRCs, a true footer) with the fields of episode ``index`` (1-based) set."""
    from ucika_sim.bag import BagWriter, read_bag

    messages = list(read_bag(folder, decode='ros'))
    shutil.rmtree(folder)
    seen = 0
    with BagWriter(folder) as writer:
        for message in messages:
            if message.topic == '/optimiser/episodes':
                seen += 1
                if seen == index:
                    for name, value in fields.items():
                        setattr(message.message, name, value)
            writer.write(message.topic, message.message, message.time_ns)


def a_counted_episode(episodes):
    """1-based index of an episode that counts for the run and is not its best."""
    import math

    values = [(e.objective_value, k) for k, e in enumerate(episodes, start=1) if math.isfinite(e.objective_value)]
    best = max(values)[1]
    return next(k for value, k in values if k != best), max(values)[0]


@pytest.mark.timeout(300)
@pytest.mark.parametrize('forgery', ['impossible', 'plausible', 'stated_only'])
def test_a_resume_refuses_a_best_that_does_not_reproduce(finished_run, tmp_path, forgery):
    # Before: a bag rewritten with valid CRCs and one episode's eta_froude at 5.0 resumed and reported best = 5.0.
    base, episodes = finished_run
    run = tmp_path / 'run'
    shutil.copytree(base, run)
    index, best = a_counted_episode(episodes)
    value = {'impossible': 5.0, 'plausible': min(best + 0.01, 1.0), 'stated_only': 5.0}[forgery]
    fields = {'objective_value': value} if forgery == 'stated_only' else {'eta_froude': value, 'objective_value': value}
    rewrite_bag(run / 'bag', index, **fields)
    before = snapshot(run)
    code, output, took = optimiser('-p', f'resume:={run}')
    metric = 'objective_value' if forgery == 'stated_only' else 'eta_froude'
    line = judge(code, output, [f'episode {index} does not reproduce', f'{metric} recorded', str(run)], lost=snapshot(run) != before, took=took)
    assert code == 2 and 'best = 5' not in output, line


@pytest.mark.timeout(300)
def test_impossible_episodes_are_evaluated_again_and_the_resumed_run_is_the_true_one(finished_run, tmp_path):
    import math

    base, episodes = finished_run
    run = tmp_path / 'run'
    shutil.copytree(base, run)
    index, _ = a_counted_episode(episodes)
    failed = next((k for k, e in enumerate(episodes, start=1) if e.status != 0), None)
    rewrite_bag(run / 'bag', index, y_fluctuation_m=-1.0)
    if failed is not None:
        rewrite_bag(run / 'bag', failed, mean_speed_mps=0.3)
    truth = json.loads((base / 'summary.json').read_text())
    code, output, _ = optimiser('-p', f'resume:={run}')
    summary = json.loads((run / 'summary.json').read_text()) if code == 0 else {}
    ok = (code == 0 and f'episode {index}: y_fluctuation = -1' in output and summary.get('history') == truth['history']
          and summary.get('best_value') == truth['best_value'] and summary.get('episodes_evaluated') == 1 + (failed is not None))
    judge_recovery(ok)
    assert code == 0, output
    assert f'episode {index}: y_fluctuation = -1 is outside' in output, output
    assert summary['history'] == truth['history'] and summary['best_value'] == truth['best_value']
    assert summary['episodes_evaluated'] == 1 + (failed is not None) and math.isfinite(summary['best_value'])


def duplicate_episode(folder: Path, index: int, **fields):
    """The bag rewritten through BagWriter with a copy of episode ``index`` (1-based) right after it, ``fields`` set in the copy."""
    import copy

    from ucika_sim.bag import BagWriter, read_bag

    messages = list(read_bag(folder, decode='ros'))
    shutil.rmtree(folder)
    seen = 0
    with BagWriter(folder) as writer:
        for message in messages:
            writer.write(message.topic, message.message, message.time_ns)
            if message.topic == '/optimiser/episodes':
                seen += 1
                if seen == index:
                    forged = copy.deepcopy(message.message)
                    for name, value in fields.items():
                        setattr(forged, name, value)
                    writer.write(message.topic, forged, message.time_ns)


@pytest.mark.timeout(300)
@pytest.mark.parametrize('section, name, value', [('pso', 'seed', 7), ('upper', 'fin_span_m', 0.3), ('episode', 'duration_s', 12.0)])
def test_a_resume_refuses_settings_json_edited_away_from_what_the_bag_records(finished_run, tmp_path, section, name, value):
    # Before: an edited seed resumed silently: one bag held two runs (exit 0).
    base, _ = finished_run
    run = tmp_path / 'run'
    shutil.copytree(base, run)
    settings = json.loads((run / 'settings.json').read_text())
    settings[section][name] = value
    (run / 'settings.json').write_text(json.dumps(settings, indent=2, sort_keys=True) + '\n')
    before = snapshot(run)
    # With a worker there, as a resume has one: the refusal must come before any wait for it, and before any episode.
    code, output, took = optimiser('-p', f'resume:={run}')
    line = judge(code, output, [f'cannot resume {run}', f'{section}.{name} = {value}', 'settings.json', 'in the bag'],
                 lost=snapshot(run) != before, took=took, within=START_S)
    assert code == 2, line


@pytest.mark.timeout(300)
def test_a_resume_refuses_a_bag_that_records_one_design_with_two_outcomes(finished_run, tmp_path):
    # Before: the later (forged) record of the design counted, silently.
    base, episodes = finished_run
    run = tmp_path / 'run'
    shutil.copytree(base, run)
    index, _ = a_counted_episode(episodes)
    original = episodes[index - 1]
    duplicate_episode(run / 'bag', index, eta_froude=original.eta_froude * 0.9, objective_value=original.objective_value * 0.9)
    before = snapshot(run)
    # With a worker there, as a resume has one: the refusal must come before any wait for it, and before any episode.
    code, output, took = optimiser('-p', f'resume:={run}')
    line = judge(code, output, [f'cannot resume {run}', f'episodes {index} and {index + 1}', 'eta_froude recorded'],
                 lost=snapshot(run) != before, took=took, within=START_S)
    assert code == 2, line


@pytest.mark.timeout(300)
def test_an_exact_repeat_of_an_episode_is_named_and_used_once_and_the_resumed_run_is_the_true_one(finished_run, tmp_path):
    # Before: the copy was taken without a word.
    base, episodes = finished_run
    run = tmp_path / 'run'
    shutil.copytree(base, run)
    index, _ = a_counted_episode(episodes)
    duplicate_episode(run / 'bag', index)
    truth = json.loads((base / 'summary.json').read_text())
    code, output, _ = optimiser('-p', f'resume:={run}')
    summary = json.loads((run / 'summary.json').read_text()) if code == 0 else {}
    named = f'episode {index + 1} repeats episode {index}' in output
    ok = (code == 0 and named and 'Traceback' not in output and summary.get('history') == truth['history']
          and summary.get('best_value') == truth['best_value'] and summary.get('episodes_evaluated') == 0)
    judge_recovery(ok)
    assert code == 0 and 'Traceback' not in output, output
    assert named, output
    assert summary['history'] == truth['history'] and summary['best_value'] == truth['best_value']
    assert summary['episodes_evaluated'] == 0, summary['episodes_evaluated']


def point_metadata_at(bag: Path, entry: str) -> None:
    """metadata.yaml of ``bag`` rewritten to list only ``entry`` as the bag's file."""
    import yaml

    path = bag / 'metadata.yaml'
    node = yaml.safe_load(path.read_text())
    info = node['rosbag2_bagfile_information']
    info['relative_file_paths'] = [entry]
    for listed in info.get('files', []):
        listed['path'] = entry
    path.write_text(yaml.safe_dump(node, sort_keys=False))


@pytest.mark.timeout(300)
@pytest.mark.parametrize('entry', ['../../etc/passwd', '/etc/passwd', 'absolute copy', '../outside.mcap'])
def test_a_resume_refuses_a_bag_whose_metadata_points_outside_it_and_reads_nothing_there(finished_run, tmp_path, entry):
    # Before: a BagCorruptError traceback out of the resume (exit 1, several lines).
    base, _ = finished_run
    run = tmp_path / 'run'
    shutil.copytree(base, run)
    # The outside file is a true copy of the run's own bag file: read, it would make a valid resume.
    outside = run / 'outside.mcap'
    shutil.copy(next((run / 'bag').glob('*.mcap')), outside)
    entry = str(outside) if entry == 'absolute copy' else entry
    point_metadata_at(run / 'bag', entry)
    before = snapshot(run)
    # With a worker there, as a resume has one: the refusal must come before any wait for it, and before any episode.
    code, output, took = optimiser('-p', f'resume:={run}')
    line = judge(code, output, [f'cannot resume {run}', 'metadata.yaml', repr(entry)], lost=snapshot(run) != before,
                 took=took, within=START_S)
    assert code == 2 and ('outside the bag folder' in line or 'absolute path' in line), line


# ---------------------------------------------------------------- disk faults

@pytest.fixture
def disk(tmp_path):
    with mounted_tmpfs(tmp_path / 'disk', '4m') as mount_point:
        yield mount_point


@pytest.mark.timeout(120)
def test_a_new_run_on_a_read_only_mount_stops_before_waiting_for_workers(disk):
    remount(disk, 'ro')
    wait_s = 60.0
    code, output, took = optimiser('-p', f'run_folder:={disk / "run"}', workers=('/nobody_here',), worker_wait_s=wait_s)
    line = judge(code, output, [str(disk / 'run'), 'Read-only file system'], took=took, within=START_S)
    assert code == 1 and 'waiting up to' not in output, line
    assert not (disk / 'run').exists()


@pytest.mark.timeout(120)
def test_a_new_run_in_a_read_only_folder_stops_before_waiting_for_workers(tmp_path):
    folder = tmp_path / 'locked'
    folder.mkdir()
    folder.chmod(0o555)
    if os.geteuid() == 0:
        # root writes through any mode: the optimiser runs as root without the capability to.
        probe = subprocess.run([sys.executable, '-c', f'open({str(folder / "x")!r}, "w")'], capture_output=True,
                               preexec_fn=_without_dac_override, check=False)
        if probe.returncode == 0:
            pytest.skip('root keeps writing into a mode 555 folder even without CAP_DAC_OVERRIDE here')
    code, output, took = optimiser('-p', f'run_folder:={folder / "run"}', workers=('/nobody_here',), worker_wait_s=60.0,
                                   preexec_fn=_without_dac_override if os.geteuid() == 0 else None)
    line = judge(code, output, [str(folder / 'run'), 'Permission denied'], took=took, within=START_S)
    assert code == 1 and not (folder / 'run').exists(), line


@pytest.mark.timeout(300)
def test_a_resume_on_a_read_only_mount_stops_before_waiting_and_keeps_the_run(finished_run, disk):
    base, _ = finished_run
    run = disk / 'run'
    shutil.copytree(base, run)
    remount(disk, 'ro')
    before = snapshot(run)
    code, output, took = optimiser('-p', f'resume:={run}', workers=('/nobody_here',), worker_wait_s=60.0)
    line = judge(code, output, [str(run), 'Read-only file system'], lost=snapshot(run) != before, took=took, within=START_S)
    assert code == 1, line


@pytest.mark.timeout(600)
def test_a_full_disk_mid_run_ends_in_one_line_and_the_run_resumes_to_the_true_result(worker, tmp_path):
    from ucika_sim.bag import read_bag
    from ucika_optimiser.strategies.pso import PSOSettings
    from ucika_optimiser.run import RunSettings, in_process_evaluator, run_optimisation
    from ucika_sim.physics.episode import EpisodeSettings

    iterations = 150
    with mounted_tmpfs(tmp_path / 'disk', '160k') as disk:
        run = disk / 'run'
        budget = (*EPISODE, '-p', f'n_iterations:={iterations}', '-p', 'flush_period_s:=0.05', '-p', 'record_best_trajectory:=false')
        code, output, took = optimiser('-p', f'run_folder:={run}', *budget, worker_wait_s=60.0)
        line = judge(code, output, ['No space left on device', str(run), f'-p resume:={run}'], took=took)
        assert code == 1, line
        remount(disk, 'size=64m')  # the space freed
        recover = subprocess.run([shutil.which('ucika-bag'), 'recover', str(run / 'bag')], capture_output=True, text=True, timeout=60)
        kept = len(list(read_bag(run / 'bag', topics=['/optimiser/episodes'], decode='ros'))) if recover.returncode == 0 else 0
        code, output, _ = optimiser('-p', f'resume:={run}', worker_wait_s=60.0)
        summary = json.loads((run / 'summary.json').read_text()) if code == 0 else {}
        settings = RunSettings(pso=PSOSettings(n_particles=5, n_iterations=iterations), episode=EpisodeSettings(10.0, 5.0))
        truth = run_optimisation(settings, in_process_evaluator(settings))
        resumed = code == 0 and summary.get('history') == truth.history and summary.get('episodes_reused') == kept
        _tally['data lost'] += not resumed or kept == 0
        assert recover.returncode == 0, recover.stdout + recover.stderr
        assert 0 < kept < 5 * iterations, f'{kept} episodes flushed before the disk was full'
        assert code == 0, output
        assert summary['history'] == truth.history and summary['best_value'] == truth.best_value
        assert summary['episodes_reused'] == kept and summary['episodes_evaluated'] == 5 * iterations - kept
        print(f'the full disk stopped the run after {kept} of {5 * iterations} episodes; the resume reused them all')


def ucika_main(*args, timeout=TIMEOUT_S):
    started = time.monotonic()
    try:
        done = subprocess.run([shutil.which('ucika-main'), *args], capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return None, '', timeout
    return done.returncode, done.stdout + done.stderr, time.monotonic() - started


@pytest.mark.timeout(120)
@pytest.mark.parametrize('fault', ['read_only', 'full'])
def test_ucika_main_on_a_bad_disk_stops_before_starting_workers(disk, fault):
    if fault == 'read_only':
        remount(disk, 'ro')
    else:
        fill(disk, leave=0)
    code, output, took = ucika_main('--runs-root', str(disk / 'runs'), '--no-replay')
    cause = 'Read-only file system' if fault == 'read_only' else 'No space left on device'
    line = judge(code, output, [str(disk / 'runs'), cause], took=took, within=START_S)
    assert code == 1 and 'started' not in output, line


@pytest.mark.timeout(60)
@pytest.mark.parametrize('argument, names', [
    (('--workers', '10000'), ['--workers 10000', 'per core']),
    (('--workers', '0'), ['--workers 0']),
    (('--fix', 'Z=1'), ["'Z'", 'no design field']),
    (('--fix', 'L=7'), ['outside', 'fin_span_m']),
    (('--fix', 'L=abc'), ["'abc'", 'not a number']),
])
def test_ucika_main_refuses_bad_arguments_in_one_line_before_starting_anything(tmp_path, argument, names):
    # Before: --workers 10000 started 63 simulators before it was stopped.
    code, output, took = ucika_main('--runs-root', str(tmp_path / 'runs'), '--no-replay', *argument)
    assert code == 2 and all(name in output for name in names), output
    assert 'started' not in output and 'Traceback' not in output and not (tmp_path / 'runs').exists()


@pytest.mark.timeout(120)
def test_an_unknown_episode_mode_stops_the_run_before_it_waits_for_workers(tmp_path):
    code, output, took = optimiser('-p', f'run_folder:={tmp_path / "run"}', '-p', 'episode_mode:=steady',
                                   workers=('/nobody_here',), worker_wait_s=60.0)
    line = judge(code, output, ["episode_mode = 'steady' is invalid", 'window, periodic'], took=took, within=START_S)
    assert 'waiting up to' not in output and not (tmp_path / 'run').exists(), line
