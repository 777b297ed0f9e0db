"""``ucika-main``: the project's main job, all on this machine.

1. starts simulator workers (``ros2 run ucika_sim simulator`` in namespaces
   /worker1, /worker2, ...);
2. runs the ``optimiser`` on them (default: the physical model, the paper's
   criterion, its eq. 20 efficiency counted at the battery (eta_electrical),
   maximised by the multi-start SQP search, which stops once it has
   converged; ``--paper``: the paper's model, fitness and PSO of 5 particles
   x 40 iterations; ``--model planar``: the physical model with the body's
   yaw, the tail-tip rule off (``--tail-bias`` and ``--max-turning-radius``
   ask for a robot that turns); ``--pareto``: the Pareto front of speed against
   eta_electrical, its ends searched alone and its inside by the
   epsilon-constraint method), which leaves a run folder with its bag,
   summary and plots;
3. replays the best design (of a front: its knee) live (simulator + tail
   driver, recorded into the run folder; the two are started, held, while
   the optimiser runs);
4. stops the workers.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import sys
import time

from . import processes
from .disk import check_writable, describe
from ucika_optimiser.ros.replay import ReplayProcesses, replay
from ucika_sim.physics.episode import EPISODE_MODES


def checked_params_file(path) -> pathlib.Path:
    """A readable ROS parameters file of numbers for the optimiser's fluid coefficients; ValueError names what is wrong."""
    import yaml

    from ucika_sim.physics.model_options import MODEL_OPTION_BOUNDS
    from ucika_optimiser.ros.optimiser_parameters import FLUID_COEFFICIENTS

    path = pathlib.Path(path)
    try:
        if path.stat().st_size > 1 << 20:
            raise ValueError("larger than 1 MiB: not a parameters file")
        document = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(getattr(error, "strerror", None) or str(error)) from None
    except yaml.YAMLError as error:
        raise ValueError(f"not YAML ({' '.join(str(error).split())[:120]})") from None
    if not isinstance(document, dict) or not document:
        raise ValueError("not a ROS parameters file (a mapping of node names to ros__parameters)")
    for node, entry in document.items():
        values = entry.get("ros__parameters") if isinstance(entry, dict) else None
        if not isinstance(values, dict):
            raise ValueError(f"{node}: no ros__parameters mapping")
        for name, value in values.items():
            if name in FLUID_COEFFICIENTS:
                low, high = MODEL_OPTION_BOUNDS[name]
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                    raise ValueError(f"{name} = {value!r} is invalid: a number from {low:g} to {high:g}")
    return path.resolve()


def main(argv=None) -> int:
    """The main job; a failed write (read-only folder or mount, full disk) ends it with one line, exit 1."""
    try:
        return _main(argv)
    except OSError as error:
        print(f"ucika-main: disk fault: {describe(error, 'the run folder')}", file=sys.stderr)
        return 1


def _main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ucika-main", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=1, help="simulator workers to start (default 1)")
    parser.add_argument("--paper", action="store_true", help="the paper's setup: its model, eta_froude maximised (= --model paper)")
    parser.add_argument(
        "--model", choices=("paper", "physical", "planar"), default=None,
        help="physical (default: losses, motor-driven tail), planar (physical, the body yaws; no tail-tip rule) "
        "or paper (as --paper)",
    )
    parser.add_argument(
        "--tail-bias", type=float, default=0.0, metavar="RAD",
        help="planar model: the tail's bias theta0 [rad] (theta2 = theta0 - A sin(2 pi f t), > 0 turns clockwise)",
    )
    parser.add_argument(
        "--max-turning-radius", type=float, default=0.0, metavar="M",
        help="planar model with --tail-bias: only designs that turn within this radius [m] count",
    )
    parser.add_argument(
        "--objective",
        default=None,
        help="eta_electrical (default), speed, cost_of_transport, energy_per_metre, eta_froude_no_regen; with --paper: eta_froude (default), eta_paper, speed",
    )
    parser.add_argument("--direction", choices=("maximise", "minimise"), default=None, help="default: the objective's own")
    parser.add_argument(
        "--pareto",
        action="store_true",
        help="a multi-objective run: the Pareto front of --objectives",
    )
    parser.add_argument(
        "--objectives",
        nargs="+",
        default=None,
        metavar="OBJECTIVE",
        help="with --pareto: two or three objectives (default: speed eta_electrical), each in its own direction",
    )
    parser.add_argument(
        "--strategy", choices=("multistart", "pso", "cma"), default=None,
        help="single-objective search (default: multistart; --paper: pso, the paper's)",
    )
    parser.add_argument(
        "--front-strategy", choices=("epsilon", "mopso"), default=None,
        help="with --pareto: the front's search (default: epsilon for two objectives, mopso for three)",
    )
    parser.add_argument("--particles", type=int, default=None, help="pso/cma, or a front of three: swarm size (default 5, the paper's; a front: 20)")
    parser.add_argument("--iterations", type=int, default=None, help="pso/cma, or a front of three: iterations (default 40, the paper's; a front: 25)")
    parser.add_argument(
        "--fix", action="append", default=[], metavar="NAME=VALUE",
        help="hold a design field at a value (repeatable): a paper symbol (A f a b l2 L CC N_g) or a field name, SI units; "
        "--fix body=table1 holds a and b at Table 1's",
    )
    parser.add_argument(
        "--params-file", default=None, metavar="YAML",
        help="a ROS parameters file for the optimiser (ucika-bag fit's fitted_parameters.yaml: optimise the fitted robot)",
    )
    parser.add_argument(
        "--episode-mode", choices=EPISODE_MODES, default=None,
        help="periodic (default): each design's steady swim solved for; window (--paper's default): "
        "the paper's 30 s episode from the launch",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--runs-root", default="runs", help="where run folders go (default ./runs)")
    parser.add_argument("--no-replay", action="store_true", help="skip the live replay of the best design")
    args = parser.parse_args(argv)
    most_workers = max_workers()
    if not 1 <= args.workers <= most_workers:
        parser.error(f"--workers {args.workers} is invalid: from 1 to {most_workers} ({WORKERS_PER_CORE} per core of this machine)")
    if args.objectives and not args.pareto:
        parser.error("--objectives needs --pareto (a single-objective run takes --objective)")
    if args.particles is None:
        args.particles = 20 if args.pareto else 5
    if args.iterations is None:
        args.iterations = 25 if args.pareto else 40
    objectives = (args.objectives or ["speed", "eta_electrical"]) if args.pareto else []

    if args.paper and args.model not in (None, "paper"):
        parser.error(f"--paper and --model {args.model} disagree")
    args.paper = args.paper or args.model == "paper"
    model = "paper" if args.paper else (args.model or "physical")
    if (args.tail_bias != 0.0 or args.max_turning_radius != 0.0) and model != "planar":
        parser.error("--tail-bias and --max-turning-radius need --model planar (the only model whose body turns)")
    objective = args.objective or ("eta_froude" if args.paper else "eta_electrical")
    strategy = args.strategy or ("pso" if args.paper else "multistart")
    episode_mode = args.episode_mode or ("window" if args.paper else "periodic")
    try:
        lower, upper = fixed_bounds(args.fix, paper=args.paper)
    except ValueError as error:
        parser.error(str(error))
    params_file = []
    if args.params_file is not None:
        try:
            params_file = ["--params-file", str(checked_params_file(args.params_file))]
        except ValueError as error:
            parser.error(f"--params-file {args.params_file}: {error}")
    runs_root = pathlib.Path(args.runs_root).resolve()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"pareto-{'-'.join(objectives)}" if objectives else objective
    run_folder = runs_root / f"{stamp}-{model}-{name}-seed{args.seed}"
    logs = runs_root / "logs"
    # Before any worker starts: a job that cannot write its run folder must not begin.
    try:
        check_writable(runs_root)
        logs.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"ucika-main: cannot write the runs root {runs_root}: {describe(error, runs_root)}", file=sys.stderr)
        return 1
    namespaces = [f"/worker{index}" for index in range(1, args.workers + 1)]
    workers = []
    optimiser = None
    replay_processes = None
    replaying = False
    # SIGTERM (a test run or a supervisor stopping us) stops the job like Ctrl-C does.
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        for namespace in namespaces:
            workers.append(
                processes.start(
                    "ucika_sim", "simulator", "--ros-args", "-r", f"__ns:={namespace}",
                    # Workers only serve episodes: their idle live fish must not draw itself on the replay's /tf.
                    "-p", "publish_tf:=false", "-p", "marker_rate_hz:=0.0",
                    log_path=logs / f"{stamp}{namespace.replace('/', '-')}.log",
                )
            )
        print(f"ucika-main: started {len(workers)} simulator worker(s): {', '.join(namespaces)}", flush=True)
        optimiser = processes.start(
            "ucika_optimiser", "optimiser", "--ros-args",
            "-p", f"model:={model}",
            "-p", f"objective:={objective}",
            *(["-p", f"direction:={args.direction}"] if args.direction else []),
            *(["-p", f"objectives:=[{', '.join(objectives)}]"] if objectives else []),
            *(["-p", f"front_strategy:={args.front_strategy}"] if args.front_strategy else []),
            "-p", f"strategy:={strategy}",
            "-p", f"episode_mode:={episode_mode}",
            *(["-p", f"tail_bias_rad:={args.tail_bias!r}"] if args.tail_bias else []),
            *(["-p", f"max_turning_radius_m:={args.max_turning_radius!r}"] if args.max_turning_radius else []),
            *(["-p", f"lower_bounds:={lower}", "-p", f"upper_bounds:={upper}"] if args.fix else []),
            "-p", f"n_particles:={args.particles}",
            "-p", f"n_iterations:={args.iterations}",
            "-p", f"seed:={args.seed}",
            "-p", f"run_folder:={run_folder}",
            "-p", f"workers:=[{', '.join(repr(n) for n in namespaces)}]",
            "-p", "worker_wait_s:=30.0",
            "-p", f"min_workers:={len(namespaces)}",
            *params_file,
            inherit_output=True,
        )
        if not args.no_replay:
            # Started now, held paused, so their start-up overlaps the optimisation instead of following it.
            replay_processes = ReplayProcesses(logs, namespace="/replay", log_prefix=f"{stamp}-")
        code = optimiser.wait()
        if code != 0:
            print(f"ucika-main: the optimiser exited with {code}", file=sys.stderr)
            return code
        summary = json.loads((run_folder / "summary.json").read_text())
        if summary["best_design"] is None:
            print(
                f"ucika-main: no design of the {summary['episodes_evaluated']} episodes met the run's rules "
                f"(see summary.md in {run_folder}); raise --particles or --iterations",
                file=sys.stderr,
            )
            return 1
        if not args.no_replay:
            # The workers' live loops would share the two cores with the replay: they are told
            # to stop now and waited for afterwards.
            for worker in workers:
                worker.send_signal(signal.SIGINT)
            replaying = True
            try:
                result, replay_processes = replay(run_folder, started=replay_processes), None
            except RuntimeError as error:  # a replayed node refused or never answered: the run itself is complete
                print(f"ucika-main: the replay failed ({error}); the run is complete in {run_folder}; "
                      f"swim it again with `ucika-replay {run_folder}`", file=sys.stderr)
                return 1
            print(
                f"ucika-main: replayed the best design live into {result['bag']}: "
                f"{result['live_mean_speed_mps']:.4f} m/s (episode: {result['episode_mean_speed_mps']:.4f} m/s)"
            )
    except KeyboardInterrupt:
        # A Ctrl-C on the terminal reached the optimiser too, a `kill -INT` only us: either way it
        # gets SIGINT and is waited for, so it closes its bag before its workers go.
        if optimiser is not None:
            processes.stop(optimiser, timeout_s=20.0)
        if replaying:
            print(
                f"ucika-main: interrupted during the replay; the run is complete in {run_folder} "
                f"(its replay bag is closed with what was swum; swim it again with `ucika-replay {run_folder}`)",
                file=sys.stderr,
            )
        elif (run_folder / "settings.json").exists():
            print(
                f"ucika-main: interrupted; the run is in {run_folder}; with simulator workers running, resume it with "
                f"`ros2 run ucika_optimiser optimiser --ros-args -p resume:={run_folder}`",
                file=sys.stderr,
            )
        else:
            print(f"ucika-main: interrupted before the run started (nothing in {run_folder})", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if replay_processes is not None:
            replay_processes.stop()
        processes.stop_all(workers)
    summary = json.loads((run_folder / "summary.json").read_text())
    print(f"ucika-main: run folder {run_folder}")
    if summary.get("kind") == "pareto":
        return _print_front(summary)
    print(
        f"ucika-main: best {summary['objective']} {_number(summary['best_value'])} (Table 1 in the same model: "
        f"{_number(summary['table1_value'])}); see summary.md"
    )
    best = summary.get("best_metrics") or {}
    if best:
        design = summary["best_design"]
        print(
            f"ucika-main: best design swims at {best['mean_speed']:.3f} m/s ({best['speed_body_lengths']:.2f} body lengths/s), "
            f"Strouhal {best['strouhal']:.3f} at point 2 and {best['strouhal_trailing_edge']:.3f} at the trailing edge"
            + (
                f", {best['mean_electrical_power']:.2f} W electrical, efficiency {100 * best['eta_electrical']:.2f}%, "
                f"COT {best['cost_of_transport']:.3f} ({best['energy_per_metre']:.2f} J/m), tracking error {100 * best['tracking_error_ratio']:.1f}%, "
                f"gear {design['gear_ratio']:g}:1"
                if best.get("mean_electrical_power") is not None
                else f", Froude efficiency without regeneration {best['eta_froude_no_regen']:.3f}"
            )
        )
        limits = summary.get("best_binding_limits") or []
        print("ucika-main: limits that hold it there: " + ("; ".join(limits) if limits else "none (the optimum is interior)"))
        found = summary.get("reproducibility")
        if found:
            wanted = found.get("relaxed_gear_ratio")
            print(
                f"ucika-main: {found['relaxed_searches_agreeing']} of {found['local_searches']} local searches agree within 1%"
                + (f"; with any gear ratio the design would want {wanted:.3g}:1" if wanted is not None else "")
            )
    solve = summary.get("periodic_solve")
    if solve:
        print(f"ucika-main: every episode its design's steady cycle: {solve['episodes']} solved, "
              f"{solve['fallbacks']} fell back to time-marching, {solve['not_converged']} did not converge")
    return 0


#: Simulator workers per core that ucika-main starts at most: each is a process with its own
#: numerical kernels, and more of them than the cores can run only share them.
WORKERS_PER_CORE = 4


def max_workers() -> int:
    return WORKERS_PER_CORE * (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def fixed_bounds(fixes, paper: bool = False):
    """The search bounds (lower, upper) as ROS parameter lists, with each ``NAME=VALUE`` of ``fixes`` held:
    equal bounds. NAME is a field name or the paper's symbol; ``body=table1`` holds a and b at Table 1's.
    ValueError names a bad entry."""
    from ucika_sim.physics.design import DESIGN_BOUNDS, DESIGN_FIELDS, PAPER_SYMBOLS, TABLE1

    from .run import PAPER_LOWER, PAPER_UPPER

    lower = list(PAPER_LOWER) if paper else [DESIGN_BOUNDS[name][0] for name in DESIGN_FIELDS]
    upper = list(PAPER_UPPER) if paper else [DESIGN_BOUNDS[name][1] for name in DESIGN_FIELDS]
    by_symbol = {symbol: name for name, symbol in PAPER_SYMBOLS.items()}
    table1 = TABLE1.as_array()
    for entry in fixes:
        name, _, text = entry.partition("=")
        if name == "body" and text == "table1":
            for field in ("body_vertical_semi_axis_m", "body_horizontal_semi_axis_m"):
                k = DESIGN_FIELDS.index(field)
                lower[k] = upper[k] = float(table1[k])
            continue
        field = by_symbol.get(name, name)
        if field not in DESIGN_FIELDS:
            raise ValueError(f"--fix {entry!r}: {name!r} is no design field (use {', '.join(PAPER_SYMBOLS.values())} or body=table1)")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"--fix {entry!r}: {text!r} is not a number") from None
        low, high = DESIGN_BOUNDS[field]
        if not low <= value <= high:
            raise ValueError(f"--fix {entry!r}: {value:g} is outside {field}'s bounds [{low:g}, {high:g}]")
        k = DESIGN_FIELDS.index(field)
        lower[k] = upper[k] = value
    return "[" + ", ".join(repr(float(v)) for v in lower) + "]", "[" + ", ".join(repr(float(v)) for v in upper) + "]"


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _print_front(summary: dict) -> int:
    ranges = ", ".join(f"{name} {low:.4g} to {high:.4g}" for name, (low, high) in summary["front_ranges"].items() if low is not None)
    print(f"ucika-main: a Pareto front of {summary['front_size']} designs ({ranges}); see front.png, front.csv and summary.md")
    knee = summary.get("best_metrics")
    if knee:
        design = summary["best_design"]
        print(
            f"ucika-main: its knee swims at {knee['mean_speed']:.3f} m/s ({knee['speed_body_lengths']:.2f} body lengths/s), "
            f"COT {knee['cost_of_transport']:.3f}, {knee['mean_electrical_power']:.2f} W electrical, "
            f"efficiency {100 * knee['eta_electrical']:.2f}%, gear {design['gear_ratio']:g}:1; "
            f"binding limit: {summary.get('best_binding_limit') or 'none'}"
        )
    return 0


def _number(value) -> str:
    return "n/a" if value is None else f"{value:.6g}"


if __name__ == "__main__":
    sys.exit(main())
