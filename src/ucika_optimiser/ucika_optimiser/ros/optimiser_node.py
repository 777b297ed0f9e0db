"""ROS 2 node ``optimiser``: a search over the design parameters through simulator workers.

Every simulator node offering ``run_episode_batch`` (ucika_msgs/RunEpisodeBatch),
in any namespace of the ROS domain, is a worker (or only those named in
``workers``). Each iteration's swarm is spread over them by
:class:`ucika_optimiser.dispatch.WorkerPool`; a worker that dies or hangs
loses nothing. Every episode, every iteration's swarm and progress, worker
failures and the best design's trajectory are logged to an MCAP bag in the
run folder, beside a summary and plots. A killed run resumes from its bag
with ``-p resume:=<run folder>``.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import pathlib
import signal
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from ucika_msgs.msg import OptimiserProgress, ParetoFront, SwarmState
from ucika_msgs.srv import RunEpisode, RunEpisodeBatch
from ucika_sim.bag import BagError, BagTruncatedError, BagWriter, drop_topics, read_bag, recover_bag
from visualization_msgs.msg import MarkerArray
from ucika_sim.ros import conversions as conv
from ucika_sim.ros import visual_topics as vt
from ucika_sim.ros.node_runner import run_node
from ucika_sim.physics.design import DESIGN_FIELDS, TABLE1
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import EpisodeStatus
from ucika_sim.ros.simulator_parameters import MOTOR_PARAMETERS, motor_from_parameters

from ucika_optimiser import report
from . import records as rr
from .optimiser_parameters import FLUID_COEFFICIENTS, declare_optimiser_parameters
from ucika_optimiser.disk import check_writable, describe
from ucika_optimiser.dispatch import WorkerPool
from ucika_optimiser.strategies.pso import PSOSettings
from ucika_optimiser.strategies.epsilon_front import EpsilonFrontSettings
from ucika_optimiser.pareto import DEFAULT_MOPSO, ParetoSettings, is_pareto_settings, knee_index, objective_values, run_pareto
from ucika_optimiser.resume_check import RecordedEpisode, ResumeRefused, check_bag_settings, check_recorded, without_repeats
from ucika_optimiser.strategies.multistart import MultiStartSettings
from ucika_optimiser.run import EpisodeRecord, EvaluationStopped, RunSettings, objective_value, run_optimisation

BATCH_SERVICE_TYPE = "ucika_msgs/srv/RunEpisodeBatch"


def declare_visual_topics(bag):
    """The best design's TF, URDF and marker topics, offered as the simulator offers them (the latched ones transient local)."""
    bag.add_topic(rr.TF_TOPIC, TFMessage, qos=vt.TF_QOS)
    bag.add_topic(rr.TF_STATIC_TOPIC, TFMessage, qos=vt.LATCHED_QOS)
    bag.add_topic(rr.BEST_DESCRIPTION_TOPIC, String, qos=vt.LATCHED_QOS)
    bag.add_topic(rr.BEST_MARKERS_TOPIC, MarkerArray, qos=vt.MARKER_QOS)


class _RecordsFuture:
    """An rclpy service future whose result is a list of EpisodeRecords."""

    def __init__(self, future, worker):
        self.future = future
        self.worker = worker

    def done(self):
        return self.future.done()

    def result(self):
        response = self.future.result()
        if response is None:
            raise RuntimeError(f"{self.worker} returned no response")
        return [rr.record_from_outcome(outcome, self.worker) for outcome in response.outcomes]


#: Longest wait at the end of a run for subscribers to acknowledge the last progress and front [s].
LAST_MESSAGE_ACK_TIMEOUT_S = 2.0


class OptimiserNode(Node):
    """Runs one optimisation (or resumes one) and exits."""

    def __init__(self):
        super().__init__("optimiser")
        declare_optimiser_parameters(self)
        self.progress_pub = self.create_publisher(OptimiserProgress, "~/progress", 10)
        self.swarm_pub = self.create_publisher(SwarmState, "~/swarm", 10)
        # The current front is state, like a map: latched, so a viewer (or a recorder) that joins
        # late, even in the last iteration, still gets it.
        self.front_pub = self.create_publisher(ParetoFront, "~/front", vt.LATCHED_QOS)
        self._worker_clients = {}
        self._service_cache = ([], -math.inf)
        self._lock = threading.Lock()
        self._interrupted = threading.Event()

    def running(self) -> bool:
        """False once Ctrl-C (or SIGTERM) asked the run to stop, or ROS shut down."""
        return rclpy.ok() and not self._interrupted.is_set()

    def catch_interrupts(self):
        """Ctrl-C and SIGTERM ask the run to stop instead of shutting ROS down under it.

        rclpy's own handler would shut the context down at once: the executor thread
        then dies with ExternalShutdownException, calls in flight never finish and the
        bag is left without its footer. With this flag the run stops at its next
        check, writes the bag's end and says how to resume; ROS goes down after.
        A second Ctrl-C stops at once.
        """

        def on_signal(signum, frame):
            if self._interrupted.is_set():
                raise KeyboardInterrupt
            self._interrupted.set()

        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, on_signal)

    # -- parameters --------------------------------------------------------
    def value(self, name):
        return self.get_parameter(name).value

    def string_array(self, name) -> list:
        """A string-array parameter's value; [] while unset."""
        try:
            return list(self.get_parameter(name).value or [])
        except rclpy.exceptions.ParameterUninitializedException:
            return []

    def pareto_settings(self, run: RunSettings):
        """The multi-objective settings when ``objectives`` is set, else None; ValueError names what is wrong."""
        objectives = self.string_array("objectives")
        if not objectives:
            return None
        mopso = DEFAULT_MOPSO.replace(
            n_particles=self.value("n_particles"),
            n_iterations=self.value("n_iterations"),
            seed=self.value("seed"),
            archive_size=self.value("archive_size"),
        )
        front = EpsilonFrontSettings(multistart=run.multistart, interior_points=self.value("front_interior_points"))
        return ParetoSettings(
            run=run, objectives=tuple(objectives), directions=tuple(self.string_array("directions")), mopso=mopso,
            strategy=self.value("front_strategy"), front=front,
        )

    def run_settings(self) -> RunSettings:
        """The run's settings from the parameters; ValueError names what is wrong."""
        clamp = self.value("velocity_clamp")
        pso = PSOSettings(
            n_particles=self.value("n_particles"),
            n_iterations=self.value("n_iterations"),
            topology=self.value("topology"),
            ring_radius=self.value("ring_radius"),
            inertia_start=self.value("inertia_start"),
            inertia_end=self.value("inertia_end"),
            cognitive=self.value("cognitive"),
            social=self.value("social"),
            velocity_clamp=clamp if clamp > 0 else None,
            boundary=self.value("boundary"),
            seed=self.value("seed"),
            maximize=True,
        )
        preset = RunSettings.preset(self.value("model"))
        model = preset.model
        if self.value("tail_bias_rad") != 0.0:
            model = model.replace(tail_bias_rad=self.value("tail_bias_rad"))  # ValueError unless the body yaws
        fluid = {name: self.value(name) for name in FLUID_COEFFICIENTS if self.value(name) != getattr(model, name)}
        if fluid:
            model = model.replace(**fluid)
        return RunSettings(
            objective=self.value("objective") or preset.objective,
            direction=self.value("direction"),
            pso=pso,
            lower=tuple(self.value("lower_bounds")),
            upper=tuple(self.value("upper_bounds")),
            episode=EpisodeSettings(duration_s=self.value("duration_s"), steady_start_s=self.value("steady_start_s"),
                                    episode_mode=self.value("episode_mode")),
            require_steady=self.value("require_steady"),
            min_mean_speed_mps=self.value("min_mean_speed_mps"),
            model=model,
            motor=motor_from_parameters({name: self.value(name) for name in MOTOR_PARAMETERS}),
            max_power_balance_error=self.value("max_power_balance_error"),
            max_rms_current_ratio=self.value("max_rms_current_ratio"),
            max_tracking_error_ratio=self.value("max_tracking_error_ratio"),
            max_tail_tip_excursion_body_lengths=self.value("max_tail_tip_excursion_body_lengths"),
            max_turning_radius_m=self.value("max_turning_radius_m"),
            strategy=self.value("strategy") or preset.strategy,
            multistart=MultiStartSettings(
                screen_size=self.value("multistart_screen_size"),
                max_starts=self.value("multistart_max_starts"),
                min_starts=self.value("multistart_min_starts"),
                max_evaluations=self.value("multistart_max_evaluations"),
            ),
        )

    # -- workers ---------------------------------------------------------
    def discover(self) -> list:
        """Names of the RunEpisodeBatch services of the workers (graph looked up at most twice a second)."""
        names, when = self._service_cache
        now = time.monotonic()
        if now - when < 0.5:
            return names
        try:
            configured = self.get_parameter("workers").value
        except rclpy.exceptions.ParameterUninitializedException:
            configured = None
        if configured:
            names = [f"{namespace.rstrip('/')}/run_episode_batch" if not namespace.endswith("run_episode_batch") else namespace for namespace in configured]
            names = ["/" + name.lstrip("/") for name in names]
            available = {name for name, types in self.get_service_names_and_types() if BATCH_SERVICE_TYPE in types}
            names = [name for name in names if name in available]
        else:
            names = sorted(name for name, types in self.get_service_names_and_types() if BATCH_SERVICE_TYPE in types)
        self._service_cache = (names, now)
        return names

    def _client(self, service, service_type=RunEpisodeBatch):
        key = (service, service_type)
        with self._lock:
            if key not in self._worker_clients:
                self._worker_clients[key] = self.create_client(service_type, service)
            return self._worker_clients[key]

    def submit(self, service, designs):
        settings = self.settings
        request = RunEpisodeBatch.Request(
            designs=[conv.design_to_msg(row) for row in designs],
            duration_s=settings.episode.duration_s,
            steady_start_s=settings.episode.steady_start_s,
            episode_mode=settings.episode.episode_mode,
            objective=settings.objective,
            model=conv.model_options_msg(settings.model),
            motor=conv.motor_msg(settings.motor),
        )
        return _RecordsFuture(self._client(service).call_async(request), service)

    def probe(self, service):
        """An empty batch: the simulator answers it at once, so an answer means the worker is alive."""
        return _RecordsFuture(self._client(service).call_async(RunEpisodeBatch.Request()), service)

    def cancel(self, service, wrapped):
        self._client(service).remove_pending_request(wrapped.future)

    def wait_for_workers(self, timeout_s) -> list:
        """Workers found once min_workers are there, or when timeout_s has passed (maybe fewer)."""
        wanted = self.value("min_workers")
        deadline = time.monotonic() + timeout_s
        self.get_logger().info(
            f"waiting up to {timeout_s:g} s for {wanted} simulator worker(s) ({BATCH_SERVICE_TYPE} services)"
        )
        while self.running():
            self._service_cache = ([], -math.inf)
            workers = self.discover()
            if len(workers) >= wanted or time.monotonic() > deadline:
                return workers
            time.sleep(0.1)
        return []

    # -- the run -----------------------------------------------------------
    def load_settings(self):
        """(run folder or None, settings, resuming) from the parameters, without touching the disk.

        settings is a RunSettings, or a ParetoSettings for a multi-objective run. ValueError names what is wrong.
        """
        resume = self.value("resume")
        if resume:
            folder = pathlib.Path(resume)
            settings_path = folder / "settings.json"
            if not settings_path.is_file():
                raise ValueError(f"resume = {resume!r}: no settings.json there, not a run folder")
            data = json.loads(settings_path.read_text())
            settings = ParetoSettings.from_dict(data) if is_pareto_settings(data) else RunSettings.from_dict(data)
            return folder, settings, True
        settings = self.run_settings()
        settings = self.pareto_settings(settings) or settings
        folder = pathlib.Path(self.value("run_folder")) if self.value("run_folder") else None
        if folder is not None and (folder / "settings.json").exists():
            raise ValueError(f"run_folder = {str(folder)!r} holds a run already; resume it with -p resume:={folder}")
        return folder, settings, False

    def make_folder(self, folder, settings):
        if folder is None:
            stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
            if isinstance(settings, ParetoSettings):
                name = f"pareto-{'-'.join(settings.objectives)}-seed{settings.mopso.seed}"
            else:
                name = f"{settings.objective}-seed{settings.pso.seed}"
            folder = pathlib.Path(self.value("runs_root")) / f"{stamp}-{name}"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "settings.json").write_text(settings.to_json() + "\n")
        return folder

    def recorded_run(self, bag_folder) -> tuple:
        """(settings records, episodes) a previous run of this folder left in its bag, not yet trusted.

        The settings records are their JSON texts; the episodes RecordedEpisodes in bag order.
        """
        topics = [rr.SETTINGS_TOPIC, rr.EPISODES_TOPIC]
        try:
            messages = list(read_bag(bag_folder, topics=topics, decode="ros"))
        except BagTruncatedError:
            result = recover_bag(bag_folder)
            self.get_logger().warn(f"recovered the bag of the killed run: {result.message_count} messages salvaged")
            messages = list(read_bag(bag_folder, topics=topics, decode="ros"))
        settings = [message.message.data for message in messages if message.topic == rr.SETTINGS_TOPIC]
        outcomes = [message.message for message in messages if message.topic == rr.EPISODES_TOPIC]
        episodes = [
            RecordedEpisode(index, rr.record_from_outcome(outcome), float(outcome.objective_value))
            for index, outcome in enumerate(outcomes, start=1)
        ]
        # Episodes lost to a failed worker are evaluated again: an uninterrupted run would have had them.
        return settings, [episode for episode in episodes if episode.record.status != EpisodeStatus.WORKER_FAILED]

    def resumable_episodes(self, folder, settings) -> list:
        """The episodes of the run's bag a resume may check and replay, each design once.

        Raises ResumeRefused when the bag's settings are not settings.json's or it records one design
        with two outcomes, BagError when it cannot be read.
        """
        bag_folder = folder / "bag"
        if not bag_folder.exists():
            return []
        recorded_settings, episodes = self.recorded_run(bag_folder)
        settings_json = json.loads((folder / "settings.json").read_text())
        check_bag_settings(recorded_settings, settings, settings_json, has_episodes=bool(episodes))
        episodes, repeats = without_repeats(episodes, settings)
        if repeats:
            listed = "; ".join(f"episode {repeat.index} repeats episode {first.index}" for repeat, first in repeats[:3])
            self.get_logger().warn(
                f"{len(repeats)} recorded episode(s) repeat an earlier one exactly (one design, one outcome) and are used once: {listed}"
                + ("; ..." if len(repeats) > 3 else "")
            )
        return episodes

    def run(self) -> int:
        """The whole run; returns the exit code (0 done or interrupted, 1 no worker or a disk fault,
        2 bad parameters or a resume refused).

        Any failed write (read-only folder or mount, full disk) ends the run with one line naming
        the path and the cause; the bag then keeps what it flushed, for a resume.
        """
        self.catch_interrupts()
        self._bag = self._folder = None
        try:
            code = self._run()
            self._let_subscribers_catch_up()
            return code
        except OSError as error:
            if self._bag is not None:
                with contextlib.suppress(OSError):  # the write that failed is the one to report
                    self._bag.close()
            folder = self._folder
            resumable = folder is not None and (folder / "settings.json").exists()
            self.get_logger().error(
                f"disk fault: {describe(error, folder)}"
                + (f"; every episode flushed before is kept: fix the cause, then continue with -p resume:={folder}" if resumable else "")
            )
            return 1

    def _let_subscribers_catch_up(self) -> None:
        # A process that exits right after its last publish can take the message with it: the last
        # progress and front reach every matched subscriber first (or the wait ends, bounded).
        for publisher in (self.progress_pub, self.swarm_pub, self.front_pub):
            publisher.wait_for_all_acked(Duration(seconds=LAST_MESSAGE_ACK_TIMEOUT_S))

    def _run(self) -> int:
        try:
            folder, loaded, resuming = self.load_settings()
        except ValueError as error:
            self.get_logger().error(f"cannot start: {error}")
            return 2
        # Before any wait for workers: a run that cannot write its folder must not start.
        target = folder if folder is not None else pathlib.Path(self.value("runs_root"))
        try:
            check_writable(target)
            if resuming and (folder / "bag").is_dir():
                check_writable(folder / "bag")
        except OSError as error:
            self.get_logger().error(f"cannot start: the run folder {target} cannot be written: {describe(error, target)}")
            return 1
        pareto = loaded if isinstance(loaded, ParetoSettings) else None
        # The episodes' settings (model, motor, episode, rules), shared by both kinds of run.
        self.settings = settings = pareto.run if pareto else loaded
        try:
            # Read before any wait for workers: a bag that cannot be resumed is refused at once.
            episodes = self.resumable_episodes(folder, loaded) if resuming else []
        except ResumeRefused as error:
            self.get_logger().error(f"cannot resume {folder}: {error}")
            return 2
        except BagError as error:
            if isinstance(error, OSError):  # a failed write of the recovery: a disk fault, reported as one
                raise
            self.get_logger().error(f"cannot resume {folder}: its bag cannot be read: {error}")
            return 2
        workers = self.wait_for_workers(self.value("worker_wait_s"))
        if not self.running():
            return 0
        if not workers:
            self.get_logger().error(
                f"no simulator worker found within {self.value('worker_wait_s'):g} s: start `ros2 run ucika_sim simulator` "
                f"(any namespace) on this ROS domain"
            )
            return 1
        if not resuming:
            folder = self.make_folder(folder, loaded)
        self._folder = folder
        bag_folder = folder / "bag"
        events = []

        def log_event(event):
            events.append(event)
            self.get_logger().warn(event.message)
            if self._bag is not None:  # events of the resume check come before the bag is open
                self._bag.write(rr.EVENTS_TOPIC, rr.event_msg(event), time.time_ns())

        pool = WorkerPool(
            submit=self.submit,
            discover=self.discover,
            cancel=self.cancel,
            probe=self.probe,
            probe_timeout_s=self.value("probe_timeout_s"),
            call_timeout_s=self.value("call_timeout_s"),
            quarantine_s=self.value("quarantine_s"),
            worker_wait_s=self.value("worker_wait_s"),
            max_attempts=self.value("max_attempts"),
            chunk_size=self.value("chunk_size"),
            on_event=log_event,
            should_stop=lambda: not self.running(),
        )
        recorded, checked = {}, ""
        if episodes:
            try:
                check = check_recorded(episodes, loaded, pool.evaluate)
            except ResumeRefused as error:
                self.get_logger().error(f"cannot resume {folder}: {error}")
                return 2
            except EvaluationStopped as error:
                if not self.running():
                    return 0
                self.get_logger().error(f"cannot resume {folder}: {error}; its recorded best must be evaluated again first")
                return 1
            recorded = check.recorded
            if check.reproduced:
                checked = f" (best episode {', '.join(str(episode.index) for episode in check.reproduced)} evaluated again: reproduced)"
            if check.dropped:
                listed = "; ".join(f"episode {episode.index}: {reason}" for episode, reason in check.dropped[:3])
                self.get_logger().warn(
                    f"{len(check.dropped)} recorded episode(s) cannot be true and are evaluated again: {listed}"
                    + ("; ..." if len(check.dropped) > 3 else "")
                )
        budget = pareto.mopso if pareto else settings.pso
        self.get_logger().info(
            f"{'resuming' if resuming else 'starting'} "
            + (f"multi-objective run ({', '.join(pareto.objectives)})" if pareto else f"{settings.objective} run")
            + f" in {folder}: "
            + (f"multi-start SQP (at most {settings.multistart.max_evaluations} episodes)" if not pareto and settings.strategy == "multistart"
               else f"{budget.n_particles} particles x {budget.n_iterations} iterations")
            + f", seed {budget.seed}, "
            f"workers {', '.join(workers)}" + (f", {len(recorded)} episodes reused from the bag{checked}" if recorded else "")
        )
        if resuming and bag_folder.exists():
            # The resumed run goes through every iteration again and records them and the best
            # trajectory anew: the killed run's copies (a trajectory perhaps cut short) go first.
            drop_topics(bag_folder, rr.REWRITTEN_ON_RESUME)
        bag = self._bag = BagWriter(bag_folder, flush_period_s=self.value("flush_period_s"), resume=resuming and bag_folder.exists())
        # Topics the node also publishes are recorded with the QoS it offers them with.
        live = [(rr.PROGRESS_TOPIC, self.progress_pub), (rr.FRONT_TOPIC, self.front_pub) if pareto else (rr.SWARM_TOPIC, self.swarm_pub)]
        for topic, publisher in live:
            bag.add_topic(topic, publisher.msg_type, qos=publisher.qos_profile)
        if not resuming:
            bag.write(rr.SETTINGS_TOPIC, String(data=loaded.to_json()), time.time_ns())
        if pareto:
            return self.run_front(pareto, folder, bag, pool, events, recorded)
        progress = self._progress_bar(settings)
        episode_values = []

        def on_iteration(report_):
            stamp = self.get_clock().now().to_msg()
            self._publish_iteration(bag, rr.SWARM_TOPIC, rr.swarm_msg(report_, stamp), self.swarm_pub, rr.progress_msg(report_, settings, stamp))
            episode_values.append(report_.values)
            if progress is not None:
                progress.update(len(report_.records))
                progress.set_postfix(best=f"{report_.best_value:.4g}", refresh=False)

        on_episode = self._episode_logger(bag, settings, lambda record: objective_value(record, settings))
        result, wall, table1 = self._search(
            lambda should_stop: run_optimisation(settings, pool.evaluate, on_episode, on_iteration, recorded=recorded, should_stop=should_stop),
            progress, settings.iterations_total, folder, bag, pool,
        )
        if table1 is None:
            return 0 if not self.running() else 1
        best_trajectory = table1_trajectory = None
        if self.value("record_best_trajectory") and result.best_design is not None:
            best_trajectory = self._record_trajectory(bag, result.best_design, pool)
            table1_trajectory = self.trajectory(TABLE1.as_array(), pool)
        bag.close()
        table1_value = objective_value(table1, settings)
        summary = report.write_summary(folder, result, table1, table1_value, self._run_facts(wall, result, events, folder))
        report.plot_convergence(folder / "convergence.png", result.history, episode_values, table1_value, settings.objective)
        if best_trajectory is not None:
            report.plot_trajectories(folder / "best_trajectory.png", best_trajectory, table1_trajectory)
        self.get_logger().info(
            f"done in {wall:.1f} s: best {settings.objective} {summary['best_value']} (Table 1: {table1_value:.6g}); "
            f"{result.episodes_evaluated} episodes evaluated, {result.failures} failed; run folder {folder}"
        )
        return 0

    def run_front(self, pareto: ParetoSettings, folder, bag, pool, events, recorded) -> int:
        """The multi-objective run: the front on ~/front and in the bag each iteration; front.csv, front.png, summary."""
        settings = pareto.run
        progress = self._progress_bar(pareto)
        episode_values = []
        objectives_label = ", ".join(pareto.objectives)

        def on_iteration(report_):
            stamp = self.get_clock().now().to_msg()
            front = rr.front_msg(report_.iteration, report_.front_designs, report_.front_values, pareto.objectives, pareto.directions, stamp)
            knee = report_.front_designs[knee_index(report_.front_values, pareto.directions)] if len(report_.front_values) else None
            progress_msg = OptimiserProgress(
                header=front.header,
                iteration=report_.iteration,
                iterations_total=pareto.iterations_total,
                episodes_done=report_.episodes_done,
                episodes_total=pareto.episodes_total,
                objective=objectives_label,
                best_objective=math.nan,  # no single best on a front; best_design is its knee
                best_design=conv.design_to_msg(knee if knee is not None else [math.nan] * len(DESIGN_FIELDS)),
            )
            self._publish_iteration(bag, rr.FRONT_TOPIC, front, self.front_pub, progress_msg)
            episode_values.append(report_.values)
            if progress is not None:
                progress.update(len(report_.records))
                progress.set_postfix(front=len(report_.front_values), refresh=False)

        # EpisodeOutcome has one objective value: the first objective's (NaN when the episode does not count).
        on_episode = self._episode_logger(bag, settings, lambda record: objective_values(record, pareto)[0])
        result, wall, table1 = self._search(
            lambda should_stop: run_pareto(pareto, pool.evaluate, on_episode, on_iteration, recorded=recorded, should_stop=should_stop),
            progress, pareto.iterations_total, folder, bag, pool,
        )
        if table1 is None:
            return 0 if not self.running() else 1
        knee = knee_index(result.front_values, pareto.directions) if len(result.front_values) else None
        if self.value("record_best_trajectory") and knee is not None:
            self._record_trajectory(bag, result.front_designs[knee], pool)
        bag.close()
        table1_values = objective_values(table1, pareto)
        report.write_pareto_summary(folder, result, table1, table1_values, self._run_facts(wall, result, events, folder))
        report.write_front_csv(folder / "front.csv", result)
        all_values = np.concatenate(episode_values) if episode_values else np.empty((0, len(pareto.objectives)))
        report.plot_front(folder / "front.png", result, all_values, table1_values)
        ranges = ", ".join(
            f"{name} {result.front_values[:, k].min():.4g} to {result.front_values[:, k].max():.4g}" for k, name in enumerate(pareto.objectives)
        ) if knee is not None else "empty"
        self.get_logger().info(
            f"done in {wall:.1f} s: a front of {len(result.front_values)} designs ({ranges}); "
            f"{result.episodes_evaluated} episodes evaluated, {result.failures} failed; run folder {folder}"
        )
        return 0

    # -- the steps both kinds of run share --------------------------------
    def _episode_logger(self, bag, settings: RunSettings, value_of):
        """on_episode of a run loop: each finished episode into the bag, with the value ``value_of(record)`` the search saw."""

        def on_episode(record, iteration, particle):
            bag.write(rr.EPISODES_TOPIC, rr.outcome_from_record(record, settings, value_of(record)), time.time_ns())

        return on_episode

    def _publish_iteration(self, bag, topic, message, publisher, progress_msg):
        """One iteration's state (swarm or front) and progress: into the bag, then published."""
        now = time.time_ns()
        bag.write(topic, message, now)
        bag.write(rr.PROGRESS_TOPIC, progress_msg, now)
        publisher.publish(message)
        self.progress_pub.publish(progress_msg)

    def _search(self, search, progress, n_iterations, folder, bag, pool):
        """Runs ``search(should_stop)`` to its end: (result, wall time [s], Table 1's record).

        A run stopped early (Ctrl-C, no worker left) closes the bag and says how to resume it;
        Table 1's record is then None.
        """
        started = time.monotonic()
        try:
            result = search(lambda: not self.running())
        finally:
            if progress is not None:
                progress.close()
        wall = time.monotonic() - started
        if not self.running() or result.stopped_early:
            bag.close()
            reason = result.stopped_early or "interrupted"
            self.get_logger().warn(
                f"{reason}: stopped after {len(result.history)}{f' of {n_iterations}' if n_iterations else ''} iterations; the bag keeps "
                f"every finished episode; continue with -p resume:={folder}"
            )
            return result, wall, None
        try:
            table1 = pool.evaluate(TABLE1.as_array()[None, :])[0]
        except EvaluationStopped:  # no worker left, or Ctrl-C: the run itself is complete
            table1 = EpisodeRecord.failed(TABLE1.as_array(), EpisodeStatus.WORKER_FAILED, "no worker left")
        return result, wall, table1

    def _record_trajectory(self, bag, design, pool):
        """The design's trajectory from a worker, written to the bag with its TF, URDF and markers (None if none answers)."""
        trajectory = self.trajectory(design, pool)
        if trajectory is not None:
            base = time.time_ns()
            declare_visual_topics(bag)
            for t, messages in rr.trajectory_messages(trajectory, design=design, options=self.settings.model, start_ns=base):
                for topic, message in messages:
                    bag.write(topic, message, base + int(round(t * 1e9)))
        return trajectory

    @staticmethod
    def _run_facts(wall, result, events, folder) -> dict:
        """What the summary records of how the run went beside its result."""
        return {
            "wall_time_s": wall,
            "workers": sorted({record.worker for record in result.records if record.worker}),
            "worker_events": [event.__dict__ for event in events],
            "bag": str(folder / "bag"),
        }

    def trajectory(self, design, pool):
        """The trajectory of one design from a worker's run_episode service (None if none answers)."""
        for service in pool.live_workers():
            episode_service = service[: -len("_batch")] if service.endswith("_batch") else service
            client = self._client(episode_service, RunEpisode)
            if not client.wait_for_service(timeout_sec=2.0):
                continue
            request = RunEpisode.Request(
                design=conv.design_to_msg(design),
                duration_s=self.settings.episode.duration_s,
                steady_start_s=self.settings.episode.steady_start_s,
                episode_mode=self.settings.episode.episode_mode,
                objective=self.settings.objective,
                model=conv.model_options_msg(self.settings.model),
                motor=conv.motor_msg(self.settings.motor),
                return_trajectory=True,
                trajectory_sample_period_s=self.value("trajectory_sample_period_s"),
            )
            future = client.call_async(request)
            deadline = time.monotonic() + self.value("call_timeout_s")
            while not future.done() and time.monotonic() < deadline and self.running():
                time.sleep(0.005)
            if future.done() and future.result() is not None and future.result().outcome.status == 0:
                return future.result().trajectory
            client.remove_pending_request(future)
        self.get_logger().warn("no worker returned the best design's trajectory; it is not in the bag")
        return None

    def _progress_bar(self, settings):
        if not self.value("progress_bar"):
            return None
        from tqdm import tqdm

        if isinstance(settings, ParetoSettings):
            return tqdm(total=settings.episodes_total, unit="episode", desc=f"{settings.strategy.upper()} {', '.join(settings.objectives)}", dynamic_ncols=True)
        return tqdm(total=settings.episodes_total, unit="episode", desc=f"{settings.strategy.upper()} {settings.objective}", dynamic_ncols=True)


def main(args=None):
    sys.exit(run_node(OptimiserNode, args, main=OptimiserNode.run))


if __name__ == "__main__":
    main()
