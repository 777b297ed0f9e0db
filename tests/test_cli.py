"""The command-line tools, run as installed: ucika-evaluate, ucika-figures, ucika-bag, ucika-main."""

import json
import math
import shutil
import struct
import subprocess

import pytest


def run(*argv, timeout=300):
    path = shutil.which(argv[0])
    assert path, f"{argv[0]} is not on PATH (source scripts/env.sh)"
    return subprocess.run([path, *argv[1:]], capture_output=True, text=True, timeout=timeout)


def test_evaluate_prints_the_metrics_of_table1_as_json():
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import TABLE1

    result = run("ucika-evaluate")
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    for key in ("mean_speed", "mean_thrust", "eta_paper", "eta_froude", "time_to_steady", "y_offset", "status", "strouhal"):
        assert key in metrics
    assert metrics["status"] == "OK"
    assert metrics["mean_speed"] == pytest.approx(evaluate_batch([TABLE1])["mean_speed"][0], rel=1e-12)


def test_evaluate_takes_a_design_and_the_reference_integrator_agrees():
    args = ["--A", "0.1", "--f", "2.0", "--L", "0.3", "--duration", "20", "--steady-start", "10"]
    fast = json.loads(run("ucika-evaluate", *args).stdout)
    reference = json.loads(run("ucika-evaluate", *args, "--integrator", "reference").stdout)
    assert fast["design"]["amplitude_rad"] == 0.1 and fast["design"]["fin_span_m"] == 0.3
    assert fast["mean_speed"] == pytest.approx(reference["mean_speed"], rel=1e-6)


def test_evaluate_solves_for_the_periodic_swim():
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.model_options import PHYSICAL

    result = run("ucika-evaluate", "--model", "physical", "--episode-mode", "periodic")
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    expected = evaluate_batch([TABLE1], EpisodeSettings(episode_mode="periodic"), options=PHYSICAL).episode(0)
    assert metrics["mean_speed"] == expected.mean_speed and metrics["time_to_steady"] is None
    assert abs(metrics["power_balance_error"]) < 1e-6  # one steady cycle: thrust and drag power balance
    bad = run("ucika-evaluate", "--episode-mode", "steady")
    assert bad.returncode == 2 and "invalid choice: 'steady'" in bad.stderr


def test_evaluate_runs_the_physical_model_with_a_gear_ratio():
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.model_options import PHYSICAL

    result = run("ucika-evaluate", "--model", "physical", "--gear-ratio", "100")
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    expected = evaluate_batch([TABLE1.replace(gear_ratio=100.0)], options=PHYSICAL).episode(0)
    assert metrics["design"]["gear_ratio"] == 100.0
    assert metrics["mean_electrical_power"] == pytest.approx(expected.mean_electrical_power, rel=1e-12)
    assert 0 < metrics["eta_electrical"] < 1 and metrics["cost_of_transport"] > 0


def test_evaluate_runs_the_planar_model_and_a_biased_tail_turns():
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.model_options import PLANAR_MODEL
    from ucika_sim.physics.reference import evaluate_planar_reference

    args = ["--model", "planar", "--duration", "6", "--steady-start", "3", "--integrator", "reference"]
    result = run("ucika-evaluate", *args, "--tail-bias", "0.1")
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)
    expected, _ = evaluate_planar_reference(TABLE1, EpisodeSettings(duration_s=6, steady_start_s=3),
                                            options=PLANAR_MODEL.replace(tail_bias_rad=0.1))
    assert metrics["mean_speed"] == pytest.approx(expected.mean_speed, rel=1e-12)
    assert metrics["turn_rate"] == pytest.approx(expected.turn_rate, rel=1e-12)
    assert metrics["turn_rate"] < 0 and metrics["yaw_amplitude"] > 0
    fast = json.loads(run("ucika-evaluate", *args[:-2], "--tail-bias", "0.1", "--steps-per-cycle", "1024").stdout)
    assert fast["mean_speed"] == pytest.approx(expected.mean_speed, rel=1e-6)
    assert fast["turn_rate"] == pytest.approx(expected.turn_rate, rel=1e-5)
    # The 2-DOF models hold the heading: their planar metrics are null.
    physical = json.loads(run("ucika-evaluate", "--model", "physical", "--duration", "6", "--steady-start", "3").stdout)
    assert physical["turn_rate"] is None and physical["mean_speed"] > 0


@pytest.mark.parametrize(
    "args, words",
    [
        (["--gear-ratio", "500"], ["gear_ratio", "upper bound"]),
        (["--L", "0.1"], ["fin_span_m", "chord"]),
        (["--f", "nan"], ["frequency_hz", "finite"]),
        (["--A", "2"], ["amplitude_rad", "upper bound"]),
        (["--steady-start", "40"], ["steady_start_s"]),
        (["--steps-per-cycle", "1000000000000"], ["--steps-per-cycle", "4096"]),
        (["--steps-per-cycle", "1" + "0" * 30], ["--steps-per-cycle", "4096"]),
        (["--steps-per-cycle", "2"], ["--steps-per-cycle", "[4, 4096]"]),
        (["--tail-bias", "0.1"], ["--tail-bias", "--model planar"]),
        (["--model", "planar", "--tail-bias", "1"], ["tail_bias_rad", "0.523599"]),
        (["--model", "planar", "--tail-bias", "nan"], ["tail_bias_rad", "finite"]),
        (["--episode-mode", "periodic", "--integrator", "reference"], ["--episode-mode periodic", "batch"]),
    ],
)
def test_evaluate_rejects_bad_input_clearly(args, words):
    result = run("ucika-evaluate", *args)
    assert result.returncode == 2
    assert result.stdout == ""
    for word in words:
        assert word in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_figures_draws_the_papers_figures(tmp_path):
    result = run("ucika-figures", "--out", str(tmp_path), "--duration", "10")
    assert result.returncode == 0, result.stderr
    for name in ("fig7.png", "fig8.png", "fig9.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", data[16:24])
        assert width > 500 and height > 300


@pytest.mark.timeout(180)
def test_main_job_runs_end_to_end(tmp_path):
    """The main job of the paper's setup on a smaller budget: workers, optimiser, replay, run folder."""
    result = run(
        "ucika-main", "--paper", "--runs-root", str(tmp_path), "--particles", "4", "--iterations", "5", "--workers", "2", timeout=170
    )
    assert result.returncode == 0, result.stdout + result.stderr
    folders = [p for p in tmp_path.iterdir() if p.is_dir() and p.name != "logs"]
    assert len(folders) == 1
    run_folder = folders[0]
    summary = json.loads((run_folder / "summary.json").read_text())
    assert summary["episodes_evaluated"] == 20 and math.isfinite(summary["best_value"])
    assert sorted(summary["workers"]) == ["/worker1/run_episode_batch", "/worker2/run_episode_batch"]
    assert (run_folder / "replay" / "metadata.yaml").is_file()
    info = run("ucika-bag", "info", str(run_folder / "replay"))
    assert info.returncode == 0 and "/replay/pose" in info.stdout
    assert "replayed the best design live" in result.stdout


def test_main_job_on_the_physical_model_gives_a_design_that_swims(tmp_path):
    """The main job as the README runs it: the converged eta_electrical optimum, a design a robot designer
    can build, with the limits that hold it and how many searches agree on it."""
    from bench_convergence import BEST_KNOWN

    result = run("ucika-main", "--runs-root", str(tmp_path), "--no-replay", timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    run_folder = next(p for p in tmp_path.iterdir() if p.is_dir() and p.name != "logs")
    summary = json.loads((run_folder / "summary.json").read_text())
    assert summary["model"] == "physical" and summary["objective"] == "eta_electrical" and summary["direction"] == "maximise"
    assert summary["settings"]["strategy"] == "multistart"
    assert summary["settings"]["episode"]["episode_mode"] == "periodic"
    assert summary["periodic_solve"]["not_converged"] == 0 and summary["periodic_solve"]["episodes"] >= 100
    assert "episode_mode periodic" in (run_folder / "summary.md").read_text()
    assert summary["best_value"] >= 0.99 * BEST_KNOWN["eta_electrical"]
    best = summary["best_metrics"]
    launch = summary["settings"]["episode"]["initial_speed_mps"]
    assert best["mean_speed"] >= 1.5 * launch
    assert 0 < best["eta_froude_no_regen"] < 1 and 0 < best["eta_electrical"] < 1
    assert best["rms_current_ratio"] <= 1.0 and best["tracking_error_ratio"] <= 0.1
    assert any("at its upper bound" in line for line in summary["best_binding_limits"]), summary["best_binding_limits"]
    assert summary["reproducibility"]["relaxed_searches_agreeing"] >= 2
    assert summary["table1_metrics"]["mean_electrical_power"] > 0  # Table 1 in the same model
    markdown = (run_folder / "summary.md").read_text()
    assert "binding limit" in markdown and "gear ratio" in markdown and "body lengths/s" in markdown
    assert "Limits that hold the optimum" in markdown
    assert "limits that hold it there:" in result.stdout and "local searches agree" in result.stdout and "body lengths/s" in result.stdout
    assert "fell back to time-marching, 0 did not converge" in result.stdout


@pytest.mark.timeout(300)
def test_main_job_pareto_leaves_a_front_and_replays_its_knee(tmp_path):
    from bench_convergence import BEST_KNOWN

    result = run("ucika-main", "--pareto", "--runs-root", str(tmp_path), "--seed", "2", timeout=280)
    assert result.returncode == 0, result.stdout + result.stderr
    run_folder = next(p for p in tmp_path.iterdir() if p.is_dir() and p.name != "logs")
    assert "pareto-speed-eta_electrical" in run_folder.name
    summary = json.loads((run_folder / "summary.json").read_text())
    assert summary["objectives"] == ["speed", "eta_electrical"] and summary["front_size"] >= 8
    fastest, most_efficient = (max(point["metrics"][m] for point in summary["front"]) for m in ("mean_speed", "eta_electrical"))
    assert fastest >= 0.99 * BEST_KNOWN["speed"] and most_efficient >= 0.99 * BEST_KNOWN["eta_electrical"]
    for name in ("front.csv", "front.png", "summary.md"):
        assert (run_folder / name).stat().st_size > 200, name
    assert (run_folder / "replay" / "metadata.yaml").is_file()
    assert "a Pareto front of" in result.stdout and "its knee swims at" in result.stdout


def start_main_job(tmp_path, *extra):
    """ucika-main with a budget far too big to finish, its stderr in a file; returns (process, stderr path)."""
    import ros_helpers

    stderr = tmp_path / "stderr.log"
    path = shutil.which("ucika-main")
    assert path, "ucika-main is not on PATH (source scripts/env.sh)"
    argv = [path, "--paper", "--runs-root", str(tmp_path), "--particles", "4", "--iterations", "100000", "--no-replay", *extra]
    with open(stderr, "wb") as err:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, preexec_fn=ros_helpers._die_with_parent)
    return proc, stderr


def wait_for_episodes(tmp_path, proc, timeout=90):
    """The run folder once its bag holds episodes (the optimiser is mid-run)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"ucika-main exited with {proc.returncode}"
        folders = [p.parent for p in tmp_path.glob("*/settings.json")]
        if folders and any(f.stat().st_size > 4096 for f in folders[0].glob("bag/*.mcap")):
            return folders[0]
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("no episodes in the bag in time")


def wait_gone(pids, timeout):
    import time

    from ros_helpers import alive

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(alive(pid) for pid in pids):
        time.sleep(0.1)
    return [pid for pid in pids if alive(pid)]


@pytest.mark.timeout(150)
def test_ctrl_c_stops_the_whole_main_job_and_says_how_to_resume(tmp_path):
    import signal

    from ros_helpers import children_of

    proc, stderr = start_main_job(tmp_path, "--workers", "2")
    try:
        folder = wait_for_episodes(tmp_path, proc)
        children = children_of(proc.pid)
        assert len(children) == 3  # two workers and the optimiser
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 130
    finally:
        proc.kill()
    assert wait_gone(children, 5) == []
    lines = [line for line in stderr.read_text().splitlines() if line.startswith("ucika-main:")]
    assert lines == [
        f"ucika-main: interrupted; the run is in {folder}; with simulator workers running, resume it with "
        f"`ros2 run ucika_optimiser optimiser --ros-args -p resume:={folder}`"
    ]
    assert "Traceback" not in stderr.read_text()
    info = run("ucika-bag", "info", str(folder / "bag"), timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr


@pytest.mark.timeout(240)
def test_ctrl_c_during_the_replay_ends_the_main_job_with_130_and_one_line(tmp_path):
    """Before: SIGINT during the replay landed in a callback of the replay's executor (a FATAL traceback)
    and the job swam on; the run was complete, yet the line said to resume it."""
    import signal
    import time

    import ros_helpers
    from ros_helpers import children_of

    stderr = tmp_path / "stderr.log"
    argv = [shutil.which("ucika-main"), "--runs-root", str(tmp_path)]
    with open(stderr, "wb") as err:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, preexec_fn=ros_helpers._die_with_parent)
    try:
        deadline = time.monotonic() + 180
        while not list(tmp_path.glob("*/replay/*.mcap")):  # the replay's bag is open: the swim is on
            assert proc.poll() is None, f"ucika-main exited with {proc.returncode} before its replay"
            assert time.monotonic() < deadline, "no replay bag in time"
            time.sleep(0.05)
        children = children_of(proc.pid)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 130
    finally:
        proc.kill()
    assert wait_gone(children, 10) == []
    folder = next(tmp_path.glob("*/summary.json")).parent
    text = stderr.read_text()
    lines = [line for line in text.splitlines() if line.startswith("ucika-main:")]
    assert lines == [
        f"ucika-main: interrupted during the replay; the run is complete in {folder} (its replay bag is closed with "
        f"what was swum; swim it again with `ucika-replay {folder}`)"
    ], text
    assert "Traceback" not in text and "FATAL" not in text and "Error occurred" not in text, text
    info = run("ucika-bag", "info", str(folder / "replay"), timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr


@pytest.mark.timeout(150)
def test_sigkill_to_the_main_job_takes_its_children_with_it(tmp_path):
    import signal

    from ros_helpers import children_of

    proc, _ = start_main_job(tmp_path)
    try:
        wait_for_episodes(tmp_path, proc)
        children = children_of(proc.pid)
        assert len(children) == 2  # one worker and the optimiser
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    assert wait_gone(children, 10) == []


def test_stopping_several_processes_shares_one_deadline_and_kills_those_that_ignore_sigint():
    import sys
    import time

    from ucika_optimiser import processes

    ignoring = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print(flush=True); time.sleep(60)"
    obeying = "import time; print(flush=True); time.sleep(60)"
    from ros_helpers import _die_with_parent

    group = [
        subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, preexec_fn=_die_with_parent)
        for code in (ignoring, ignoring, ignoring, obeying)
    ]
    try:
        for process in group:
            process.stdout.readline()  # its handler is set
        start = time.monotonic()
        codes = processes.stop_all(group, timeout_s=2.0)
        elapsed = time.monotonic() - start
    finally:
        for process in group:
            process.kill()
            process.stdout.close()
    assert codes[:3] == [-9, -9, -9] and codes[3] != -9  # the one that obeys SIGINT was not killed
    assert elapsed < 3 * 2.0  # one deadline, not one per process
