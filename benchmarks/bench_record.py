"""Recording benchmark: does ucika-record keep every message, and does recording slow the swim?

Run: ``python benchmarks/bench_record.py`` (after ``source scripts/env.sh``).
Starts the installed executables as ``ros2 run`` would, on a private ROS
domain, and prints, measured side by side in one run:

1. ``ucika-record`` of a simulator publishing at 200 Hz (real time, tail
   driver running), all its state topics at once for ``--seconds``: per topic,
   messages written / messages published. The simulator publishes every point
   of its 200 Hz stamp grid (a late tick publishes the points it missed;
   after a stall of over a second it restarts the grid off its old phase), so
   a gap of whole periods between recorded stamps is messages published and
   lost, a gap off the grid none published; target 1.0;
2. the main job end to end (``ucika-main``, setup done, numba's cache warm),
   wall time of ``--main-runs`` runs;
3. the lock-stepped replay of that run's best design (30 simulated seconds):
   its real-time factor without recording, with recording, and with
   recording but the tail driver's commands sent at their stamps (no
   lookahead: a round trip simulator -> /clock -> tail driver -> command per
   step, as before the lookahead), alternated, ``--repeats`` each, median;
   the messages in the replay bag, and its log time span against the
   simulated span (equal: ``ros2 bag play`` plays it at the speed it swam).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STATE_TOPICS = ("pose", "twist", "odom", "joint_states", "fin_wrench", "motor_state")


def installed(package: str, executable: str) -> str:
    from ucika_optimiser import processes

    return str(processes.executable_path(package, executable))


def wait_for_line(log: Path, text: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def record_ratio(folder: Path, seconds: float, rate_hz: float = 200.0) -> dict:
    from ucika_optimiser import processes
    from ucika_sim.bag import read_bag

    namespace = "/bench"
    simulator = processes.start(
        "ucika_sim", "simulator", "--ros-args", "-r", f"__ns:={namespace}", "-p", f"publish_rate_hz:={rate_hz}", "-p", "tail_model:=motor",
        log_path=folder / "simulator.log",
    )
    driver = processes.start("ucika_sim", "tail_driver", "--ros-args", "-r", f"__ns:={namespace}", log_path=folder / "tail_driver.log")
    bag = folder / "recorded"
    topics = [f"{namespace}/{name}" for name in STATE_TOPICS]
    log = folder / "recorder.log"
    with open(log, "wb") as out:
        recorder = subprocess.Popen([installed("ucika_sim", "ucika-record"), *topics, "-o", str(bag)], stdout=out, stderr=subprocess.STDOUT)
    try:
        if not all(wait_for_line(log, f"subscribed to {topic}", 120) for topic in topics):
            raise RuntimeError(f"the recorder did not subscribe to every state topic; see {log}")
        time.sleep(seconds)
        recorder.send_signal(signal.SIGINT)
        recorder.wait(30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
        processes.stop(simulator)
        processes.stop(driver)
    ratios = {}
    for topic in topics:
        stamps = [m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec for m in read_bag(bag, topics=[topic])]
        ratios[topic] = (len(stamps), *published_between(stamps, rate_hz))
    return ratios


def published_between(stamps_ns, rate_hz):
    """(messages published from the first to the last stamp, grid restarts) of a simulator's stamps.

    Missing points of the grid (a gap of whole periods) were published and lost;
    a gap off the grid is the simulator restarting its grid after a stall of
    more than a second (it skips those stamps: nothing was published)."""
    period_ns = 1e9 / rate_hz
    published, restarts = 1, 0
    for earlier, later in zip(stamps_ns, stamps_ns[1:]):
        periods = (later - earlier) / period_ns
        if abs(periods - round(periods)) < 1e-3:
            published += round(periods)
        else:
            published += 1
            restarts += 1
    return published, restarts


def main_job(folder: Path, replay: bool = True):
    """``ucika-main`` (the paper's budget on the physical model): its wall time and run folder."""
    runs = folder / "runs"
    started = time.monotonic()
    done = subprocess.run(
        [installed("ucika_optimiser", "ucika-main"), "--runs-root", str(runs), *([] if replay else ["--no-replay"])],
        capture_output=True, text=True,
    )
    wall = time.monotonic() - started
    if done.returncode != 0:
        raise RuntimeError(f"ucika-main failed: {done.stderr[-2000:]}")
    return wall, next(path.parent for path in runs.glob("*/summary.json"))


#: The replays compared: (recorded, the tail driver's lookahead [s]; None: the replay's own).
REPLAY_VARIANTS = {"without recording": (False, None), "with recording": (True, None), "with recording, no lookahead": (True, 0.0)}


def replay_figures(run: Path, repeats: int) -> dict:
    from ucika_optimiser.ros.replay import LOOKAHEAD_S, ReplayProcesses, replay
    from ucika_sim.bag import bag_info

    factors = {name: [] for name in REPLAY_VARIANTS}
    last_bag = None
    for _ in range(repeats):
        for name, (record, lookahead_s) in REPLAY_VARIANTS.items():
            started = ReplayProcesses(run, lookahead_s=LOOKAHEAD_S if lookahead_s is None else lookahead_s)
            result = replay(run, record=record, started=started)
            factors[name].append(result["real_time_factor"])
            if record and lookahead_s is None:
                last_bag = result["bag"]
    info = bag_info(last_bag)
    counts = {t["name"]: t["message_count"] for t in info["topics"]}
    return {
        "median": {name: statistics.median(values) for name, values in factors.items()},
        "all": factors,
        "counts": counts,
        "log_span_s": info["duration_ns"] * 1e-9,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the 200 Hz recording [s] (default 20)")
    parser.add_argument("--repeats", type=int, default=3, help="replays with and without recording (default 3 each)")
    parser.add_argument("--skip-main", action="store_true", help="run the main job without its replay, untimed")
    parser.add_argument("--main-runs", type=int, default=3, help="timed runs of the main job (default 3)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "43")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    folder = Path(tempfile.mkdtemp(prefix="bench_record_"))
    try:
        print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        ratios = record_ratio(folder, args.seconds)
        written = sum(w for w, _, _ in ratios.values())
        published = sum(p for _, p, _ in ratios.values())
        print(f"1. ucika-record, simulator at 200 Hz, {len(ratios)} state topics for {args.seconds:g} s: "
              f"{written} written / {published} published = {written / published:.4f}")
        for topic, (w, p, restarts) in ratios.items():
            print(f"   {topic:22s} {w:6d} / {p:6d} = {w / p:.4f}" + (f" (the simulator stalled and restarted its grid {restarts}x)" if restarts else ""))
        if args.skip_main:
            _, run = main_job(folder, replay=False)
        else:
            walls = []
            for _ in range(max(1, args.main_runs)):
                wall, run = main_job(folder)
                walls.append(wall)
            print(f"2. main job (ucika-main: a worker, 5 x 40 on the physical model, the recorded replay): "
                  f"{', '.join(f'{wall:.1f}' for wall in walls)} s wall (load average {os.getloadavg()[0]:.1f})")
        figures = replay_figures(run, args.repeats)
        print(f"3. lock-stepped replay of 30 simulated s, real-time factor (median of {args.repeats}; all runs):")
        for name, median in figures["median"].items():
            print(f"   {name:30s} {median:5.2f}  {[round(f, 2) for f in figures['all'][name]]}")
        print(f"   replay bag: {sum(figures['counts'].values())} messages "
              f"({figures['counts'].get('/replay/pose', 0)} poses, 6000 at 200 Hz; {figures['counts'].get('/clock', 0)} /clock), "
              f"log time span {figures['log_span_s']:.2f} s for 30 s simulated")
        print(f"load average at end: {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
