"""Spreading episodes over simulator workers, surviving workers that die or hang.

Free of ROS: a worker is a name, and ``submit(worker, designs)`` starts an
asynchronous evaluation and returns a future-like object (``done()``,
``result()``; ``result()`` raising means the call failed). The optimiser node
passes a submit function built on rclpy service clients; tests pass threads.

Designs are cut into chunks and queued; every idle live worker takes the
next chunk (so faster workers take more: load balancing). A call that fails
or exceeds ``call_timeout_s`` puts its worker in quarantine and its chunk
back in the queue for another worker; a chunk that has failed on
``max_attempts`` workers comes back as WORKER_FAILED records.

A quarantined worker is not trusted again just because its name is still
listed: a dead ROS service stays in the graph as long as our own client to it
exists. With ``probe`` given, a worker whose quarantine is over is re-admitted
only once a cheap call (``probe(worker)``, a future like ``submit``'s)
answers within ``probe_timeout_s``; a probe that fails or hangs starts a new
quarantine. With no live worker for ``worker_wait_s``, counted from the last
moment one was working or admitted, the evaluation stops with
:class:`NoWorkersError`, which carries the episodes that did finish.
Nothing is lost.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from ucika_sim.physics.metrics import EpisodeStatus

from .run import EpisodeRecord, EvaluationStopped


class NoWorkersError(EvaluationStopped):
    """No worker was available for ``worker_wait_s``; ``partial`` holds the finished records (None elsewhere)."""


@dataclass
class WorkerEvent:
    """Something that happened to a worker (logged in the run bag)."""

    worker: str
    kind: str  # "failed", "timed_out", "bad_reply", "no_workers", "readmitted"
    message: str
    designs: int


@dataclass
class _Call:
    worker: str
    chunk: np.ndarray  # row indices into the batch
    future: object
    started: float


@dataclass
class WorkerPool:
    """Dispatch batches of designs to workers.

    submit: callable(worker, designs (m, 7)) -> future whose result is m EpisodeRecords.
    discover: callable() -> list of worker names currently available.
    cancel: callable(worker, future), optional: abandon a call that timed out.
    probe: callable(worker) -> future, optional: a cheap call whose answer re-admits a
        quarantined worker (without it, a worker comes back when its quarantine ends).
    should_stop: callable() -> bool, optional: checked while waiting; True (Ctrl-C) ends the
        evaluation with EvaluationStopped("interrupted") and the finished records, not after
        the calls in flight time out.
    """

    submit: Callable
    discover: Callable
    cancel: Optional[Callable] = None
    probe: Optional[Callable] = None
    should_stop: Optional[Callable[[], bool]] = None
    probe_timeout_s: float = 5.0
    call_timeout_s: float = 30.0
    quarantine_s: float = 30.0
    worker_wait_s: float = 10.0
    max_attempts: int = 3
    chunk_size: int = 0  # 0: split a batch evenly over the live workers
    poll_period_s: float = 0.001
    clock: Callable[[], float] = time.monotonic
    events: list = field(default_factory=list)
    on_event: Optional[Callable[[WorkerEvent], None]] = None
    _quarantined: dict = field(default_factory=dict)  # worker -> until
    _probing: dict = field(default_factory=dict)  # worker -> (future, started)

    def live_workers(self) -> list:
        now = self.clock()
        for worker, until in list(self._quarantined.items()):
            if now < until or worker in self._probing:
                continue
            if self.probe is None:
                del self._quarantined[worker]
                continue
            try:
                self._probing[worker] = (self.probe(worker), now)
            except Exception:  # not even callable: stay out for another quarantine
                self._quarantined[worker] = now + self.quarantine_s
        for worker, (future, started) in list(self._probing.items()):
            if future.done():
                del self._probing[worker]
                try:
                    answered = future.result() is not None
                except Exception:
                    answered = False
                if answered:
                    del self._quarantined[worker]
                    self._note(worker, "readmitted", f"worker {worker} answered a probe; it gets work again", 0)
                else:
                    self._quarantined[worker] = now + self.quarantine_s
            elif now - started > self.probe_timeout_s:
                del self._probing[worker]
                if self.cancel is not None:
                    self.cancel(worker, future)
                self._quarantined[worker] = now + self.quarantine_s
        return [worker for worker in self.discover() if worker not in self._quarantined]

    def _note(self, worker, kind, message, designs):
        event = WorkerEvent(worker, kind, message, designs)
        self.events.append(event)
        if self.on_event is not None:
            self.on_event(event)

    def evaluate(self, designs) -> list:
        """EpisodeRecords for designs (n, 7), in order; failures become WORKER_FAILED records.

        Raises NoWorkersError when no worker is left to ask.
        """
        designs = np.asarray(designs, dtype=float)
        n = len(designs)
        results: list = [None] * n
        if n == 0:
            return results
        workers = self.live_workers()
        size = self.chunk_size or max(1, math.ceil(n / max(1, len(workers))))
        queue = deque((np.arange(start, min(start + size, n)), 0) for start in range(0, n, size))
        running: dict = {}  # worker -> (_Call, attempts)
        waiting_since = None
        while queue or running:
            if self.should_stop is not None and self.should_stop():
                for worker, (call, _) in running.items():
                    if self.cancel is not None:
                        self.cancel(worker, call.future)
                raise EvaluationStopped("interrupted", results)
            idle = [worker for worker in self.live_workers() if worker not in running]
            if queue and not idle and not running:
                # A probe in flight does not reset this clock: only a worker that works or
                # answered one does, so a dead worker still listed cannot keep the run waiting.
                waiting_since = waiting_since if waiting_since is not None else self.clock()
                if self.clock() - waiting_since > self.worker_wait_s:
                    message = f"no simulator worker answered for {self.worker_wait_s:g} s"
                    self._note("", "no_workers", message, sum(len(chunk) for chunk, _ in queue))
                    raise NoWorkersError(message, results)
            else:
                waiting_since = None
            while queue and idle:
                chunk, attempts = queue.popleft()
                worker = idle.pop(0)
                try:
                    future = self.submit(worker, designs[chunk])
                except Exception as error:  # a worker that vanished between discovery and the call
                    self._quarantine(worker, "failed", f"could not call: {error}", len(chunk))
                    self._requeue(queue, results, designs, chunk, attempts + 1, worker)
                    continue
                running[worker] = (_Call(worker, chunk, future, self.clock()), attempts)
            for worker, (call, attempts) in list(running.items()):
                if call.future.done():
                    del running[worker]
                    try:
                        records = call.future.result()
                    except Exception as error:
                        self._quarantine(worker, "failed", f"call failed: {error}", len(call.chunk))
                        self._requeue(queue, results, designs, call.chunk, attempts + 1, worker)
                        continue
                    if records is None or len(records) != len(call.chunk):
                        got = "nothing" if records is None else f"{len(records)} outcomes"
                        if records and records[0].message:  # a request refused as a whole says why
                            got += f" ({records[0].message})"
                        self._quarantine(worker, "bad_reply", f"replied {got} for {len(call.chunk)} designs", len(call.chunk))
                        self._requeue(queue, results, designs, call.chunk, attempts + 1, worker)
                        continue
                    for row, record in zip(call.chunk, records):
                        record.worker = record.worker or worker
                        results[row] = record
                elif self.clock() - call.started > self.call_timeout_s:
                    del running[worker]
                    if self.cancel is not None:
                        self.cancel(worker, call.future)
                    self._quarantine(worker, "timed_out", f"no reply within {self.call_timeout_s:g} s", len(call.chunk))
                    self._requeue(queue, results, designs, call.chunk, attempts + 1, worker)
            if running or queue:
                time.sleep(self.poll_period_s)
        return results

    def _quarantine(self, worker, kind, message, designs):
        self._quarantined[worker] = self.clock() + self.quarantine_s
        self._note(worker, kind, f"worker {worker}: {message}; its episodes go to another worker", designs)

    def _requeue(self, queue, results, designs, chunk, attempts, worker):
        if attempts >= self.max_attempts:
            self._fail(results, designs, chunk, f"failed on {attempts} workers, last {worker}")
        else:
            queue.append((chunk, attempts))

    def _fail(self, results, designs, chunk, message):
        for row in chunk:
            results[row] = EpisodeRecord.failed(designs[row], EpisodeStatus.WORKER_FAILED, message)
