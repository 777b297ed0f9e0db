"""The simulator's episode services, ``run_episode`` and ``run_episode_batch``: whole episodes
integrated by the batch evaluator on a small pool of worker threads, so that the executor's one
thread keeps running the live loop while a batch integrates.

A mixin of :class:`ucika_sim.ros.simulator_node.SimulatorNode`, which gives it the node's
parameters, logger, executor and current design and constants.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
import threading

import numba
from rclpy.task import Future
from ucika_msgs.msg import EpisodeOutcome

from ucika_sim.physics.batch import evaluate_batch, simulate_trajectory
from ucika_sim.physics.design import DESIGN_BOUNDS, Design
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import MOTOR_OBJECTIVES
from ucika_sim.physics.periodic import MAX_SOLVE_PERIODS
from ucika_sim.physics.periodic_batch import episode_work_s

from . import conversions as conv

#: Episode requests integrated at once. The batch kernel already runs its
#: designs on every core, so more workers would only queue on the CPU; two
#: let a short request overtake a long one instead of waiting behind it.
EPISODE_WORKERS = 2
#: Niceness of the episode workers. A batch keeps every core busy (the kernel
#: runs its designs in parallel); at the live loop's own priority the 50 Hz
#: timer then waits for a time slice and /pose shows gaps of 100-600 ms on a
#: 2-core machine. Lowered, the workers yield the CPU whenever the loop wakes.
EPISODE_WORKER_NICENESS = 10


def _lower_thread_priority():
    """Lower this thread's priority by EPISODE_WORKER_NICENESS (Linux: niceness is per thread,
    and the threads numba starts for a parallel kernel inherit it)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), EPISODE_WORKER_NICENESS)
    except (AttributeError, OSError):  # not Linux, or not allowed: the workers run at the loop's priority
        pass


class EpisodeServices:
    """run_episode and run_episode_batch, checked on the executor's thread and integrated on the episode pool."""

    def _start_episode_pool(self) -> None:
        self._episode_pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=self._episode_worker_count(), thread_name_prefix="episodes", initializer=_lower_thread_priority
        )

    @staticmethod
    def _episode_worker_count() -> int:
        """EPISODE_WORKERS, or 1 where numba's threading layer is workqueue: it
        aborts the process when two threads launch parallel kernels at once."""
        try:
            layer = numba.threading_layer()
        except ValueError:  # no parallel kernel has run: the layer is not chosen yet
            return 1
        return 1 if layer == "workqueue" else EPISODE_WORKERS

    def _in_worker(self, work) -> Future:
        """Run ``work()`` on the episode pool; an rclpy Future a callback can await.

        rclpy's executor resumes a suspended callback only when something wakes
        it, so the worker wakes it once the result is set; otherwise the reply
        would wait for the next timer or message.
        """
        executor = self.executor
        future = Future(executor=executor)

        def done(thread_future: concurrent.futures.Future):
            try:
                future.set_result(thread_future.result())
            except BaseException as error:  # noqa: BLE001 - handed to the awaiting callback, which reports it
                future.set_exception(error)
            if executor is not None:
                executor.wake()

        self._episode_pool.submit(work).add_done_callback(done)
        return future

    def _episode_request(self, request):
        """Settings, model options and motor of a request; ValueError names what is wrong."""
        conv.check_objective(request.objective)
        settings = EpisodeSettings(
            duration_s=request.duration_s,
            steady_start_s=request.steady_start_s,
            initial_speed_mps=self.get_parameter("initial_speed_mps").value,
            episode_mode=request.episode_mode,
        )
        options = conv.model_options_from_msg(request.model)
        motor = conv.motor_from_msg(request.motor)
        if options.is_paper and request.objective in MOTOR_OBJECTIVES:
            raise ValueError(f"objective = {request.objective!r} needs model.tail_model = 'motor'")
        return settings, options, motor

    def _check_work(self, design_msgs, duration_s: float, episode_mode: str) -> None:
        """Refuse a request that asks for more work than the node's limits (ValueError names the limit);
        a duration or a mode that is no such thing is left to the request's own check."""
        n_designs = len(design_msgs)
        limit = self.get_parameter("max_batch_designs").value
        if n_designs > limit:
            raise ValueError(f"{n_designs} designs is more than max_batch_designs = {limit}")
        if not (math.isfinite(duration_s) and duration_s > 0):
            return
        limit = self.get_parameter("max_batch_episode_seconds").value
        if episode_mode == "periodic":
            # A frequency outside the bounds is refused later with its design; here it costs the slowest tail's.
            low, high = DESIGN_BOUNDS["frequency_hz"]
            frequency = [min(max(design.frequency_hz, low), high) if math.isfinite(design.frequency_hz) else low for design in design_msgs]
            total = episode_work_s(frequency, duration_s, episode_mode)
            if total > limit:
                raise ValueError(
                    f"{n_designs} periodic episodes (up to {MAX_SOLVE_PERIODS} tail periods and a fallback of duration_s = "
                    f"{duration_s:g} s each) are up to {total:g} s of episodes, more than max_batch_episode_seconds = {limit:g}"
                )
            return
        total = n_designs * duration_s
        if total > limit:
            raise ValueError(
                f"{n_designs} designs x duration_s = {duration_s:g} s is {total:g} s of episodes, "
                f"more than max_batch_episode_seconds = {limit:g}"
            )

    def _check_trajectory(self, request, settings: EpisodeSettings) -> None:
        period = request.trajectory_sample_period_s
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"trajectory_sample_period_s = {period!r} is invalid: must be > 0")
        # As simulate_trajectory counts them; capped first, since a denormal period gives inf, which floor refuses.
        samples = math.floor(min(settings.duration_s / period * (1 + 1e-12), 1e300)) + 1
        limit = self.get_parameter("max_trajectory_samples").value
        if samples > limit:
            raise ValueError(
                f"trajectory_sample_period_s = {period!r} over duration_s = {settings.duration_s:g} s is {samples:.6g} samples, "
                f"more than max_trajectory_samples = {limit}"
            )

    async def _on_run_episode(self, request, response):
        """run_episode: a batch of one design, with its trajectory when asked for."""
        design_msg = conv.design_to_msg(self.design) if request.use_current_parameters else request.design
        outcomes, trajectory = await self._serve_episodes("run_episode", request, [design_msg], request.return_trajectory)
        response.outcome = outcomes[0]
        if trajectory is not None:
            response.trajectory = trajectory
        return response

    async def _on_run_episode_batch(self, request, response):
        """run_episode_batch: one outcome per design, in the request's order."""
        response.outcomes, _ = await self._serve_episodes("run_episode_batch", request, list(request.designs), False)
        return response

    async def _serve_episodes(self, service: str, request, design_msgs, want_trajectory: bool):
        """Outcomes (one per design) and the first design's trajectory (or None).

        Whatever goes wrong becomes an outcome with a status, the node keeps serving.
        """
        try:
            return await self._run_episodes(service, request, design_msgs, want_trajectory)
        except Exception as error:  # noqa: BLE001 - a fault here must not take the node down
            self.get_logger().error(f"{service} failed: {type(error).__name__}: {error}")
            return [self._failed_outcome(error, design, request.duration_s, request.steady_start_s) for design in design_msgs], None

    @staticmethod
    def _failed_outcome(error, design_msg, duration_s, steady_start_s) -> EpisodeOutcome:
        return conv.invalid_request_outcome(
            f"the simulator failed on this request ({type(error).__name__}: {error})",
            design_msg,
            duration_s,
            steady_start_s,
            status=EpisodeOutcome.STATUS_WORKER_FAILED,
        )

    async def _run_episodes(self, service: str, request, design_msgs, want_trajectory: bool):
        """Checked and snapshotted here, in the executor's thread; integrated on a worker."""
        try:
            # The size first, from the request's own numbers: a request over the limits is refused as a
            # whole, with one outcome. Answering each of 20,000 designs cost the live loop 0.5 s of this
            # thread (their outcomes built and serialised); the request's own decoding is all it costs now.
            self._check_work(design_msgs, request.duration_s, request.episode_mode)
        except ValueError as error:
            self.get_logger().warn(f"{service} refused: {error}")
            return [conv.invalid_request_outcome(f"the whole request: {error}", design_msgs[0], request.duration_s, request.steady_start_s)], None
        try:
            settings, options, motor = self._episode_request(request)
            if want_trajectory:
                self._check_trajectory(request, settings)
        except ValueError as error:
            self.get_logger().warn(f"{service} refused: {error}")
            return [conv.invalid_request_outcome(str(error), design, request.duration_s, request.steady_start_s) for design in design_msgs], None
        if not design_msgs:
            return [], None
        # The worker sees only these values, taken now: a parameter change
        # meanwhile replaces self.constants and friends, never mutates them.
        steps = self.get_parameter("episode_steps_per_cycle").value
        constants = self.constants
        rows = [conv.design_row(design) for design in design_msgs]
        objective = request.objective
        period = request.trajectory_sample_period_s if want_trajectory else None

        def work():
            batch = evaluate_batch(rows, settings, constants, steps, options=options, motor=motor)
            outcomes = [conv.outcome_msg(batch, index, objective, settings) for index in range(len(rows))]
            trajectory = None
            if want_trajectory and not batch.messages[0]:
                samples = simulate_trajectory(
                    Design.from_array(batch.designs[0]), settings, period, constants, steps, options=options, motor=motor
                )
                trajectory = conv.trajectory_msg(samples, period)
            return outcomes, batch.messages, trajectory

        outcomes, messages, trajectory = await self._in_worker(work)
        if len(rows) == 1 and messages[0]:
            # One episode's failure also goes to the log; a larger batch's would flood it, they stay in the outcomes.
            self.get_logger().warn(f"{service}: {messages[0]}")
        return outcomes, trajectory
