"""The worker pool: load balancing, and workers that die, hang or reply nonsense."""

import concurrent.futures
import threading
import time

import numpy as np
import pytest

from ucika_optimiser.dispatch import NoWorkersError, WorkerPool
from ucika_optimiser.run import EpisodeRecord, EvaluationStopped
from ucika_sim.physics.metrics import EpisodeStatus


def fake_record(design):
    return EpisodeRecord(design=np.asarray(design), metrics={"mean_speed": float(design[0])}, status=0)


class FakeWorkers:
    """Workers as threads; behaviour per name: ok, slow, dead, hang, short.

    ``dies_after`` maps a worker to the number of calls it answers before it
    hangs for good (a SIGKILLed process whose service is still listed).
    """

    def __init__(self, behaviours, dies_after=None):
        self.behaviours = dict(behaviours)
        self.dies_after = dict(dies_after or {})
        self.executor = concurrent.futures.ThreadPoolExecutor(max_workers=8)
        self.calls = {name: 0 for name in behaviours}
        self.probes = {name: 0 for name in behaviours}
        self.release = threading.Event()

    def probe(self, worker):
        self.probes[worker] += 1
        return self.submit(worker, np.empty((0, 7)), count=False)

    def discover(self):
        return list(self.behaviours)

    def submit(self, worker, designs, count=True):
        if count:
            self.calls[worker] += 1
        behaviour = self.behaviours[worker]
        if worker in self.dies_after and self.calls[worker] > self.dies_after[worker]:
            behaviour = "hang"

        def work():
            if behaviour == "dead":
                raise ConnectionError(f"{worker} is gone")
            if behaviour == "hang":
                self.release.wait(10)
                return [fake_record(row) for row in designs]
            if behaviour == "slow":
                time.sleep(0.05)
            if behaviour == "short":
                return [fake_record(row) for row in designs[:-1]]
            return [fake_record(row) for row in designs]

        return self.executor.submit(work)

    def close(self):
        self.release.set()
        self.executor.shutdown(wait=True)


@pytest.fixture
def designs():
    return np.arange(40, dtype=float).reshape(40, 1).repeat(7, axis=1)


def test_every_design_evaluated_in_order_and_faster_workers_take_more(designs):
    workers = FakeWorkers({"fast": "ok", "slow": "slow"})
    try:
        pool = WorkerPool(workers.submit, workers.discover, chunk_size=4)
        records = pool.evaluate(designs)
    finally:
        workers.close()
    assert [r.metrics["mean_speed"] for r in records] == list(range(40))
    assert workers.calls["fast"] > workers.calls["slow"]
    assert pool.events == []


@pytest.mark.parametrize("bad", ["dead", "hang", "short"])
def test_a_failing_worker_loses_nothing(designs, bad):
    workers = FakeWorkers({"good": "ok", "bad": bad})
    events = []
    try:
        pool = WorkerPool(workers.submit, workers.discover, call_timeout_s=0.2, chunk_size=5, on_event=events.append)
        records = pool.evaluate(designs)
    finally:
        workers.close()
    assert all(r.status == EpisodeStatus.OK for r in records)
    assert [r.metrics["mean_speed"] for r in records] == list(range(40))
    assert all(r.worker == "good" for r in records)
    assert len(events) == 1 and events[0].worker == "bad"
    assert {"dead": "failed", "hang": "timed_out", "short": "bad_reply"}[bad] == events[0].kind
    assert "another worker" in events[0].message


def test_no_live_worker_stops_with_the_finished_records(designs):
    workers = FakeWorkers({"only": "dead"})
    try:
        pool = WorkerPool(workers.submit, workers.discover, worker_wait_s=0.1, quarantine_s=60)
        with pytest.raises(NoWorkersError, match="no simulator worker") as stopped:
            pool.evaluate(designs[:6])
    finally:
        workers.close()
    assert stopped.value.partial == [None] * 6
    assert [e.kind for e in pool.events] == ["failed", "no_workers"]


def test_chunks_failing_everywhere_stop_after_max_attempts(designs):
    workers = FakeWorkers({"a": "dead", "b": "dead", "c": "dead"})
    try:
        pool = WorkerPool(workers.submit, workers.discover, quarantine_s=0.0, max_attempts=2, chunk_size=3)
        records = pool.evaluate(designs[:3])
    finally:
        workers.close()
    assert [r.status for r in records] == [EpisodeStatus.WORKER_FAILED] * 3
    assert "failed on 2 workers" in records[0].message


def test_quarantined_worker_comes_back_after_its_quarantine():
    now = [0.0]
    workers = FakeWorkers({"w": "ok"})
    try:
        pool = WorkerPool(workers.submit, workers.discover, quarantine_s=5.0, clock=lambda: now[0])
        pool._quarantine("w", "failed", "test", 1)
        assert pool.live_workers() == []
        now[0] = 5.0
        assert pool.live_workers() == ["w"]
    finally:
        workers.close()


def test_a_dead_worker_still_listed_is_not_readmitted_and_the_run_stops(designs):
    # "only" answers its first call, then hangs for good but stays in discover():
    # after its quarantine it must fail its probes, not get work again.
    workers = FakeWorkers({"only": "ok"}, dies_after={"only": 1})
    try:
        pool = WorkerPool(
            workers.submit, workers.discover, probe=workers.probe, chunk_size=5,
            call_timeout_s=0.2, quarantine_s=0.05, probe_timeout_s=0.05, worker_wait_s=0.5,
        )
        started = time.monotonic()
        with pytest.raises(NoWorkersError) as stopped:
            pool.evaluate(designs[:10])
        took = time.monotonic() - started
    finally:
        workers.close()
    partial = stopped.value.partial
    assert [r.metrics["mean_speed"] for r in partial[:5]] == [0, 1, 2, 3, 4]
    assert partial[5:] == [None] * 5
    assert workers.calls["only"] == 2  # the answered call and the one that hung; no work after that
    assert workers.probes["only"] >= 2  # probed again and again while the wait ran
    assert [e.kind for e in pool.events] == ["timed_out", "no_workers"]
    # call timeout + worker_wait_s, not the quarantine cycles of a listed dead worker
    assert 0.7 <= took < 1.5


def test_a_failed_worker_that_answers_its_probe_gets_work_again(designs):
    workers = FakeWorkers({"w": "dead"})
    try:
        pool = WorkerPool(workers.submit, workers.discover, probe=workers.probe, chunk_size=5, quarantine_s=0.05, worker_wait_s=5.0)
        original = workers.submit

        def submit_then_recover(worker, designs, count=True):
            future = original(worker, designs, count)
            workers.behaviours[worker] = "ok"  # the first call fails, the worker then recovers
            return future

        pool.submit = submit_then_recover
        records = pool.evaluate(designs[:10])
    finally:
        workers.close()
    assert [r.metrics["mean_speed"] for r in records] == list(range(10))
    assert [e.kind for e in pool.events] == ["failed", "readmitted"]
    assert workers.probes["w"] == 1


def test_a_probe_that_fails_keeps_the_worker_out():
    now = [0.0]
    workers = FakeWorkers({"w": "dead"})
    try:
        pool = WorkerPool(workers.submit, workers.discover, probe=workers.probe, quarantine_s=5.0, clock=lambda: now[0])
        pool._quarantine("w", "failed", "test", 1)
        now[0] = 5.0
        assert pool.live_workers() == []  # its quarantine is over, but the probe has not answered yet
        time.sleep(0.1)  # the probe fails at once
        assert pool.live_workers() == []
        assert workers.probes["w"] == 1
        assert pool._quarantined["w"] == 10.0  # a new quarantine from the failed probe
        now[0] = 9.0
        assert pool.live_workers() == [] and workers.probes["w"] == 1  # no probe within the new quarantine
    finally:
        workers.close()


def test_should_stop_ends_the_evaluation_without_waiting_for_calls_in_flight(designs):
    workers = FakeWorkers({"fast": "ok", "stuck": "hang"})
    started = time.monotonic()
    try:
        pool = WorkerPool(
            workers.submit, workers.discover, chunk_size=5, call_timeout_s=30.0,
            should_stop=lambda: time.monotonic() - started > 0.3,
        )
        with pytest.raises(EvaluationStopped, match="interrupted") as stopped:
            pool.evaluate(designs[:10])
        took = time.monotonic() - started
    finally:
        workers.close()
    assert not isinstance(stopped.value, NoWorkersError)
    partial = stopped.value.partial
    assert sum(r is not None for r in partial) == 5  # the fast worker's chunk is kept
    assert took < 2.0
