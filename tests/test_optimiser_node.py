"""The optimiser node end to end through simulator workers: bags, SIGKILL, resume, a dying worker."""

import json
import signal
import time

import numpy as np
import pytest

from ros_helpers import process_log, wait_for_node

from test_simulator_node import Probe


@pytest.fixture
def probe(ros_node, ros_executor):
    return Probe(ros_node, ros_executor)


def start_worker(ros_processes, probe, namespace):
    proc = ros_processes.run("ucika_sim", "simulator", "--ros-args", "-r", f"__ns:={namespace}")
    wait_for_node(probe.node, "simulator", namespace=namespace, timeout=30, proc=proc)
    return proc


def optimiser_args(run_folder, *extra):
    return ["--ros-args", "-p", f"run_folder:={run_folder}", "-p", "progress_bar:=false", "-p", "worker_wait_s:=20.0", *extra]


def wait_exit(proc, timeout):
    try:
        return proc.wait(timeout)
    except Exception:
        proc.kill()
        raise AssertionError(f"{proc.args[0]} did not finish in {timeout} s; log:\n{process_log(proc)}")


def in_process_result(**settings):
    from ucika_optimiser.strategies.pso import PSOSettings
    from ucika_optimiser.run import RunSettings, in_process_evaluator, run_optimisation

    pso = PSOSettings(**settings)
    run = RunSettings(pso=pso)
    return run_optimisation(run, in_process_evaluator(run))


def episodes_in(bag_folder):
    from ucika_sim.bag import read_bag

    return [m for m in read_bag(bag_folder, decode="dynamic") if m.topic == "/optimiser/episodes"]


@pytest.mark.timeout(180)
def test_paper_budget_through_ros_writes_a_complete_run_folder(probe, ros_processes, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    start_worker(ros_processes, probe, "/w1")
    run = tmp_path / "run"
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run))
    assert wait_exit(optimiser, 120) == 0, process_log(optimiser)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["best_value"] >= summary["table1_value"]
    expected = in_process_result()
    assert summary["best_value"] == expected.best_value  # the same run as in-process: deterministic
    assert summary["history"] == expected.history
    for name in ("convergence.png", "best_trajectory.png", "summary.md", "settings.json"):
        assert (run / name).stat().st_size > 500, name
    # The bag reads back completely with the plain mcap reader and the mcap_ros2 decoder.
    counts, stamp_lags_ns, clock_ns = {}, [], []
    with open(next((run / "bag").glob("*.mcap")), "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert "offered_qos_profiles" in channel.metadata and channel.metadata["topic_type_hash"].startswith("RIHS01_")
            if channel.topic == "/optimiser/episodes":
                assert decoded.status == 0 or decoded.message
            stamp = decoded.clock if channel.topic == "/clock" else getattr(getattr(decoded, "header", None), "stamp", None)
            if channel.topic == "/tf":
                stamp = decoded.transforms[0].header.stamp
            if stamp is not None:
                stamp_lags_ns.append((channel.topic, message.log_time - (stamp.sec * 1_000_000_000 + stamp.nanosec)))
            if channel.topic == "/clock":
                clock_ns.append(message.log_time)
    # One time base (before: the best swim stamped from 0 and logged at wall-clock times, no /clock):
    # what carries a stamp is logged at it, to within the 5 s an iteration's stamp may precede its write.
    assert all(0 <= lag < 5_000_000_000 for _, lag in stamp_lags_ns), max(stamp_lags_ns, key=lambda item: abs(item[1]))
    assert all(lag == 0 for topic, lag in stamp_lags_ns if topic.startswith("/best/") or topic in ("/tf", "/clock"))
    assert len(clock_ns) == 1501 and clock_ns == sorted(clock_ns) and clock_ns[0] > 1_600_000_000 * 10**9
    assert counts["/optimiser/episodes"] == 200
    assert counts["/optimiser/swarm"] == counts["/optimiser/progress"] == 40
    assert counts["/best/pose"] == counts["/best/joint_states"] == counts["/best/fin_wrench"] == 1501
    # The best design drawn too: its TF each sample, its URDF once, markers every 0.5 s.
    assert counts["/tf"] == 1501 and counts["/tf_static"] == counts["/best/robot_description"] == 1
    assert counts["/best/markers"] == 61
    metadata = (run / "bag" / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in metadata and "message_count: " in metadata


@pytest.mark.timeout(240)
def test_sigkill_leaves_a_readable_bag_and_resume_reaches_the_same_result(probe, ros_processes, tmp_path):
    from ucika_msgs.msg import OptimiserProgress
    from ucika_sim.bag import recover_bag

    start_worker(ros_processes, probe, "/w1")
    progress = probe.listen(OptimiserProgress, "/optimiser/progress")
    run = tmp_path / "run"
    budget = ("-p", "n_particles:=5", "-p", "n_iterations:=300", "-p", "flush_period_s:=0.05")
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *budget))
    probe.spin_until(lambda: progress and progress[-1].iteration >= 60, 120, "60 iterations")
    optimiser.send_signal(signal.SIGKILL)
    optimiser.wait(10)
    time.sleep(0.2)
    recovered = recover_bag(run / "bag")
    finished = episodes_in(run / "bag")
    assert recovered.message_count > 0 and len(finished) >= 5 * 50
    assert all(message.message.status == 0 for message in finished)
    resumed = ros_processes.run("ucika_optimiser", "optimiser", "--ros-args", "-p", f"resume:={run}", "-p", "progress_bar:=false")
    assert wait_exit(resumed, 180) == 0, process_log(resumed)
    summary = json.loads((run / "summary.json").read_text())
    expected = in_process_result(n_particles=5, n_iterations=300)
    assert summary["history"] == expected.history
    assert summary["best_design"] == dict(zip(summary["best_design"], expected.best_design.tolist()))
    assert summary["episodes_reused"] == len(finished)
    # Every episode of the budget is in the bag once.
    designs = {tuple(np.round([getattr(m.message.design, f) for f in summary["best_design"]], 15)) for m in episodes_in(run / "bag")}
    assert len(designs) == len(episodes_in(run / "bag")) == 1500
    # And every iteration once: the bag reads back as one clean run.
    counts = topic_counts(run / "bag")
    assert counts["/optimiser/swarm"] == counts["/optimiser/progress"] == 300, counts
    assert [m.message.iteration for m in read_topic(run / "bag", "/optimiser/progress")] == list(range(1, 301))
    assert counts["/best/pose"] == counts["/best/joint_states"] == 1501, counts


def topic_counts(bag_folder):
    from ucika_sim.bag import bag_info

    return {topic["name"]: topic["message_count"] for topic in bag_info(bag_folder)["topics"]}


def read_topic(bag_folder, topic):
    from ucika_sim.bag import read_bag

    return list(read_bag(bag_folder, topics=[topic], decode="dynamic"))


@pytest.mark.timeout(180)
def test_resuming_a_finished_run_keeps_one_best_trajectory(probe, ros_processes, tmp_path):
    start_worker(ros_processes, probe, "/wfinished")  # its own namespace: no other test's worker answers for it
    run = tmp_path / "run"
    budget = ("-p", "n_particles:=4", "-p", "n_iterations:=5")
    first = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *budget))
    assert wait_exit(first, 120) == 0, process_log(first)
    before = topic_counts(run / "bag")
    assert before["/best/pose"] == 1501 and before["/optimiser/swarm"] == 5
    resumed = ros_processes.run(
        "ucika_optimiser", "optimiser", "--ros-args", "-p", f"resume:={run}", "-p", "progress_bar:=false", "-p", "worker_wait_s:=20.0"
    )
    assert wait_exit(resumed, 120) == 0, process_log(resumed)
    after = topic_counts(run / "bag")
    assert len(list((run / "bag").glob("*.mcap"))) == 2
    for topic in ("/optimiser/swarm", "/optimiser/progress", "/optimiser/episodes", "/best/pose", "/best/twist", "/best/joint_states", "/best/fin_wrench"):
        assert after[topic] == before[topic], (topic, before, after)
    poses = [m.message.header.stamp for m in read_topic(run / "bag", "/best/pose")]
    assert len({(s.sec, s.nanosec) for s in poses}) == 1501  # one trajectory, not two interleaved


@pytest.mark.timeout(240)
def test_a_worker_killed_mid_run_loses_no_episode(probe, ros_processes, tmp_path):
    from ucika_msgs.msg import OptimiserProgress

    start_worker(ros_processes, probe, "/w1")
    doomed = start_worker(ros_processes, probe, "/w2")
    progress = probe.listen(OptimiserProgress, "/optimiser/progress")
    run = tmp_path / "run"
    # A call this slow has failed; 10 s leaves a busy machine's first calls (kernels loading) their time.
    # Both workers from the start: on a loaded machine /w2 once joined so late that it served nothing before the kill.
    budget = ("-p", "n_particles:=10", "-p", "n_iterations:=150", "-p", "chunk_size:=2", "-p", "call_timeout_s:=10.0",
              "-p", "min_workers:=2")
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *budget))
    probe.spin_until(lambda: progress and progress[-1].iteration >= 20, 120, "20 iterations")
    doomed.send_signal(signal.SIGKILL)
    assert wait_exit(optimiser, 180) == 0, process_log(optimiser)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["failed_episodes"] == 0
    assert summary["episodes_evaluated"] == 1500
    assert any(event["worker"] == "/w2/run_episode_batch" for event in summary["worker_events"])
    assert "/w1/run_episode_batch" in summary["workers"] and "/w2/run_episode_batch" in summary["workers"]
    assert summary["history"] == in_process_result(n_particles=10, n_iterations=150).history
    from ucika_sim.bag import read_bag

    events = [m.message for m in read_bag(run / "bag", topics=["/optimiser/events"], decode="dynamic")]
    assert events and "/w2" in events[0].message


@pytest.mark.timeout(120)
def test_the_only_worker_killed_stops_the_run_and_keeps_its_episodes(probe, ros_processes, tmp_path):
    # The optimiser's own client keeps a SIGKILLed service listed in the graph: only
    # a probe that goes unanswered may tell the pool that the worker is gone.
    import shutil
    import subprocess

    from ucika_msgs.msg import OptimiserProgress

    worker = start_worker(ros_processes, probe, "/w1")
    progress = probe.listen(OptimiserProgress, "/optimiser/progress")
    run = tmp_path / "run"
    wait_s, call_s = 6.0, 2.0  # worker_wait_s also bounds the first discovery: not too small
    budget = (
        "-p", "n_particles:=4", "-p", "n_iterations:=100000", "-p", f"call_timeout_s:={call_s}",
        "-p", f"worker_wait_s:={wait_s}", "-p", "quarantine_s:=0.5", "-p", "probe_timeout_s:=0.5",
    )
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", "--ros-args", "-p", f"run_folder:={run}", "-p", "progress_bar:=false", *budget)
    probe.spin_until(lambda: progress and progress[-1].iteration >= 3, 60, "3 iterations")
    worker.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    assert wait_exit(optimiser, 60) == 1, process_log(optimiser)
    took = time.monotonic() - killed
    log = process_log(optimiser)
    assert took < wait_s + 3 * call_s, f"stopped {took:.1f} s after its worker died; log:\n{log}"
    assert f"no simulator worker answered for {wait_s:g} s" in log
    assert f"continue with -p resume:={run}" in log
    assert "answered a probe" not in log
    assert len(episodes_in(run / "bag")) >= 4 * 3
    info = subprocess.run([shutil.which("ucika-bag"), "info", str(run / "bag")], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr
    print(f"the run stopped {took:.1f} s after its only worker was killed")


@pytest.mark.timeout(120)
def test_sigint_stops_the_run_at_once_with_a_closed_bag_and_no_traceback(probe, ros_processes, tmp_path):
    import shutil
    import subprocess

    from ucika_msgs.msg import OptimiserProgress

    start_worker(ros_processes, probe, "/w1")
    progress = probe.listen(OptimiserProgress, "/optimiser/progress")
    run = tmp_path / "run"
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, "-p", "n_particles:=4", "-p", "n_iterations:=100000"))
    probe.spin_until(lambda: progress and progress[-1].iteration >= 3, 60, "3 iterations")
    optimiser.send_signal(signal.SIGINT)
    interrupted = time.monotonic()
    assert wait_exit(optimiser, 30) == 0, process_log(optimiser)
    assert time.monotonic() - interrupted < 5.0
    log = process_log(optimiser)
    assert "Traceback" not in log and "ExternalShutdownException" not in log, log
    assert "interrupted: stopped after" in log and f"continue with -p resume:={run}" in log
    info = subprocess.run([shutil.which("ucika-bag"), "info", str(run / "bag")], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr
    assert len(episodes_in(run / "bag")) >= 4 * 3


@pytest.mark.timeout(60)
def test_bad_parameters_and_no_workers_exit_with_a_reason(ros_processes, tmp_path):
    bad = ros_processes.run("ucika_optimiser", "optimiser", "--ros-args", "-p", "objective:=fastest", "-p", f"run_folder:={tmp_path / 'a'}")
    assert wait_exit(bad, 30) == 2
    assert "objective" in process_log(bad)
    bounds = ros_processes.run(
        "ucika_optimiser", "optimiser", "--ros-args", "-p", "lower_bounds:=[0.1, 0.2, 0.02, 0.02, 0.03, 0.05]", "-p", f"run_folder:={tmp_path / 'b'}"
    )
    assert wait_exit(bounds, 30) == 2
    assert "need 8 values" in process_log(bounds)  # seven (the gear ratio fixed) or eight are taken
    lone_cma = ros_processes.run(
        "ucika_optimiser", "optimiser", "--ros-args", "-p", "strategy:=cma", "-p", "n_particles:=1", "-p", f"run_folder:={tmp_path / 'd'}"
    )
    assert wait_exit(lone_cma, 30) == 2
    assert "n_particles = 1: CMA-ES needs a population of at least 2" in process_log(lone_cma)
    lonely = ros_processes.run("ucika_optimiser", "optimiser", "--ros-args", "-p", "worker_wait_s:=1.0", "-p", f"run_folder:={tmp_path / 'c'}")
    assert wait_exit(lonely, 30) == 1
    assert "no simulator worker" in process_log(lonely)
    assert not (tmp_path / "c").exists()  # nothing written for a run that never started


def in_process_front(n_particles, n_iterations, seed=0):
    from ucika_optimiser.pareto import DEFAULT_MOPSO, ParetoSettings, run_pareto
    from ucika_optimiser.run import in_process_evaluator

    settings = ParetoSettings(
        objectives=("speed", "cost_of_transport"), strategy="mopso",
        mopso=DEFAULT_MOPSO.replace(n_particles=n_particles, n_iterations=n_iterations, seed=seed),
    )
    return run_pareto(settings, in_process_evaluator(settings.run))


def front_of_csv(path):
    import csv

    return np.array([[float(row["speed"]), float(row["cost_of_transport"])] for row in csv.DictReader(open(path))])


PARETO_ARGS = ("-p", "model:=physical", "-p", "objectives:=[speed, cost_of_transport]", "-p", "front_strategy:=mopso")


@pytest.mark.timeout(180)
def test_a_pareto_run_through_ros_publishes_and_records_its_front(probe, ros_processes, tmp_path):
    from ucika_msgs.msg import ParetoFront
    from ucika_sim.bag import read_bag
    from ucika_optimiser.ros.records import front_from_msg
    from ucika_sim.ros.visual_topics import LATCHED_QOS

    start_worker(ros_processes, probe, "/w1")
    # The front is latched: a subscription matched at any time before the optimiser exits gets the
    # last one (with a volatile front and a faster physical batch, CI's probe once matched too late).
    published = probe.listen(ParetoFront, "/optimiser/front", qos=LATCHED_QOS)
    run = tmp_path / "run"
    # Long enough (about 6 s) that the probe's subscription is matched before the optimiser exits
    # (45 iterations, 3 s, lost the race twice on a loaded machine).
    budget = ("-p", "n_particles:=10", "-p", "n_iterations:=90", "-p", "seed:=2")
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *PARETO_ARGS, *budget))
    assert wait_exit(optimiser, 150) == 0, process_log(optimiser)
    for name in ("front.png", "front.csv", "summary.md", "summary.json", "settings.json"):
        assert (run / name).stat().st_size > 200, name
    expected = in_process_front(10, 90, seed=2)
    front = front_of_csv(run / "front.csv")
    assert len(front) >= 3 and np.array_equal(front, expected.front_values)  # the same run as in-process
    recorded = [m.message for m in read_bag(run / "bag", topics=["/optimiser/front"], decode="ros")]
    assert [m.iteration for m in recorded] == list(range(1, 91))
    assert recorded[-1].objective_names == ["speed", "cost_of_transport"] and recorded[-1].directions == ["maximise", "minimise"]
    designs, values = front_from_msg(recorded[-1])
    assert np.array_equal(designs, expected.front_designs) and np.array_equal(values, expected.front_values)
    # Discovery may match the subscription after the first iterations on a loaded machine:
    # what arrives must be the run's fronts in order, ending with the last one.
    probe.spin_until(lambda: published and published[-1].iteration == 90, 20, "the last front published")
    iterations = [m.iteration for m in published]
    assert iterations == sorted(set(iterations)) and set(iterations) <= set(range(1, 91))
    assert published[-1].rows == len(front)
    assert len(episodes_in(run / "bag")) == 900
    summary = json.loads((run / "summary.json").read_text())
    assert summary["kind"] == "pareto" and summary["best_design"] == summary["front"][summary["knee_index"]]["design"]


@pytest.mark.timeout(240)
def test_a_killed_pareto_run_resumes_to_the_uninterrupted_front(probe, ros_processes, tmp_path):
    from ucika_msgs.msg import OptimiserProgress

    start_worker(ros_processes, probe, "/w1")
    progress = probe.listen(OptimiserProgress, "/optimiser/progress")
    run = tmp_path / "run"
    budget = ("-p", "n_particles:=8", "-p", "n_iterations:=60", "-p", "flush_period_s:=0.05", "-p", "record_best_trajectory:=false")
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *PARETO_ARGS, *budget))
    probe.spin_until(lambda: progress and progress[-1].iteration >= 15, 120, "15 iterations")
    optimiser.send_signal(signal.SIGKILL)
    optimiser.wait(10)
    resumed = ros_processes.run("ucika_optimiser", "optimiser", "--ros-args", "-p", f"resume:={run}", "-p", "progress_bar:=false")
    assert wait_exit(resumed, 180) == 0, process_log(resumed)
    summary = json.loads((run / "summary.json").read_text())
    # The bag is flushed every 0.05 s, so most of the 15 reported iterations were on disk at the
    # kill; how many exactly depends on the machine's load, the front must not.
    assert 8 * 5 <= summary["episodes_reused"] < 8 * 60
    assert summary["episodes_reused"] + summary["episodes_evaluated"] == 8 * 60
    assert np.array_equal(front_of_csv(run / "front.csv"), in_process_front(8, 60).front_values)


@pytest.mark.timeout(120)
def test_a_cma_run_through_ros_is_the_in_process_run(probe, ros_processes, tmp_path):
    start_worker(ros_processes, probe, "/w1")
    run = tmp_path / "run"
    budget = ("-p", "strategy:=cma", "-p", "n_particles:=8", "-p", "n_iterations:=10", "-p", "record_best_trajectory:=false")
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *budget))
    assert wait_exit(optimiser, 100) == 0, process_log(optimiser)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["settings"]["strategy"] == "cma"
    from ucika_optimiser.strategies.pso import PSOSettings
    from ucika_optimiser.run import RunSettings, in_process_evaluator, run_optimisation

    settings = RunSettings(strategy="cma", pso=PSOSettings(n_particles=8, n_iterations=10))
    expected = run_optimisation(settings, in_process_evaluator(settings))
    assert summary["history"] == expected.history and summary["best_value"] == expected.best_value
    assert len(episodes_in(run / "bag")) == 80


@pytest.mark.timeout(300)
def test_a_sigkilled_multistart_run_resumes_to_the_in_process_answer(probe, ros_processes, tmp_path):
    """The main job's run through ROS (the physical default, periodic episodes): killed with SIGKILL after
    some episodes, resumed from its bag, it reaches the in-process run's answer and history bit for bit."""
    from ucika_msgs.msg import OptimiserProgress
    from ucika_optimiser.strategies.pso import PSOSettings
    from ucika_optimiser.run import RunSettings, in_process_evaluator, run_optimisation
    from ucika_sim.bag import recover_bag
    from ucika_sim.physics.episode import EpisodeSettings

    start_worker(ros_processes, probe, "/w1")
    progress = probe.listen(OptimiserProgress, "/optimiser/progress")
    run = tmp_path / "run"
    budget = ("-p", "model:=physical", "-p", "seed:=1", "-p", "flush_period_s:=0.05", "-p", "record_best_trajectory:=false",
              "-p", "episode_mode:=periodic")
    optimiser = ros_processes.run("ucika_optimiser", "optimiser", *optimiser_args(run, *budget))
    probe.spin_until(lambda: progress and progress[-1].episodes_done >= 300, 120, "300 episodes")
    optimiser.send_signal(signal.SIGKILL)
    optimiser.wait(10)
    assert recover_bag(run / "bag").message_count > 0  # the killed writer left no footer
    finished = episodes_in(run / "bag")
    assert len(finished) >= 256
    resumed = ros_processes.run("ucika_optimiser", "optimiser", "--ros-args", "-p", f"resume:={run}", "-p", "progress_bar:=false")
    assert wait_exit(resumed, 240) == 0, process_log(resumed)
    summary = json.loads((run / "summary.json").read_text())
    settings = RunSettings.physical(pso=PSOSettings(seed=1), episode=EpisodeSettings(episode_mode="periodic"))
    expected = run_optimisation(settings, in_process_evaluator(settings))
    assert summary["settings"]["strategy"] == "multistart" and summary["objective"] == "eta_electrical"
    assert summary["settings"]["episode"]["episode_mode"] == "periodic" and summary["periodic_solve"]["not_converged"] == 0
    assert summary["history"] == expected.history
    assert summary["best_design"] == dict(zip(summary["best_design"], expected.best_design.tolist()))
    assert summary["episodes_reused"] == len(finished)
    assert summary["episodes_reused"] + summary["episodes_evaluated"] == len(expected.records)
