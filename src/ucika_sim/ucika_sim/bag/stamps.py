"""The time stamps of a swim's streams, checked before anything is estimated from them.

A stamp comes from whoever published the message (a motion-capture driver,
a motor controller, the simulator), so one stream may carry a wrong one. Three
things are looked for, each named by topic, message index and stamp:

* an **outlying** stamp, far from the rest of its stream (a gap of more than
  :data:`OUTLYING_GAP_STEPS` of the stream's median step cuts it off). It is
  **refused**: every estimate is a function of the time span (the steady window
  ends at the last pose, the spectra resample over the whole record), so one
  such stamp either makes the result wrong (a mean speed of -1e-6 m/s for 0.1)
  or asks for a grid over years. Dropping it silently would hide a clock that
  jumped; keeping it would be wrong; the user decides (fix the bag, or
  ``--time log``, the recorder's own clock).
* **out-of-order** stamps within the stream's range (a stamp earlier than one
  logged before it). They are **kept, with a warning** naming the first: the
  estimators sort by stamp, which is right when the stamps are true and the
  messages only arrived out of order (a network between driver and recorder).
* pose and tail streams whose ranges are **disjoint**: the tail's frequency and
  the body's speed would come from two different swims (or two clocks), so the
  analysis is refused, naming both ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A stamp cut off from the rest of its stream by a gap longer than this many median steps is
#: outlying (1000 steps: a 10 s drop-out of a 100 Hz stream is still one swim).
OUTLYING_GAP_STEPS = 1000


class StampError(ValueError):
    """The stamps of a stream cannot be trusted (worded for the user)."""


@dataclass(frozen=True)
class Stream:
    """One stream's times [s] in log order, and the index of each sample's message on its topic."""

    topic: str
    time_s: np.ndarray  # (n,)
    message_index: np.ndarray  # (n,)

    @classmethod
    def of(cls, topic: str, time_s, message_index) -> "Stream":
        return cls(topic, np.asarray(time_s, dtype=float), np.asarray(message_index, dtype=int))


def _median_step(sorted_times: np.ndarray) -> float:
    steps = np.diff(sorted_times)
    steps = steps[steps > 0]
    return float(np.median(steps)) if len(steps) else 0.0


def main_run(time_s: np.ndarray) -> np.ndarray:
    """Mask of the samples in the stream's main run: the most samples no outlying gap separates."""
    finite = np.isfinite(time_s)
    keep = np.zeros(len(time_s), dtype=bool)
    times = np.sort(time_s[finite])
    step = _median_step(times)
    if len(times) < 2 or step == 0.0:
        keep[finite] = True
        return keep
    cuts = np.flatnonzero(np.diff(times) > OUTLYING_GAP_STEPS * step)
    bounds = np.concatenate([[0], cuts + 1, [len(times)]])
    longest = int(np.argmax(np.diff(bounds)))
    low, high = times[bounds[longest]], times[bounds[longest + 1] - 1]
    keep[finite] = (time_s[finite] >= low) & (time_s[finite] <= high)
    return keep


def _range(stream: Stream) -> str:
    times = stream.time_s[np.isfinite(stream.time_s)]
    return f"{times.min():.9g} to {times.max():.9g} s" if len(times) else "no finite stamps"


def check_outlying(stream: Stream) -> None:
    """Raise :class:`StampError` naming the first outlying stamp of a stream (see the module docstring)."""
    inside = main_run(stream.time_s)
    outlying = np.flatnonzero(~inside & np.isfinite(stream.time_s))
    if not len(outlying):
        return
    first = outlying[0]
    rest = Stream(stream.topic, stream.time_s[inside], stream.message_index[inside])
    step = _median_step(np.sort(rest.time_s))
    raise StampError(
        f"{stream.topic}: message {stream.message_index[first]} is stamped {stream.time_s[first]:.9g} s, far outside the rest"
        f" of its stream ({_range(rest)}, median step {step:.3g} s; cap: a gap of {OUTLYING_GAP_STEPS} steps);"
        f" {len(outlying)} such stamp(s). Fix the stamps, or analyse by log time (--time log)"
    )


def out_of_order(stream: Stream) -> str | None:
    """A warning naming a stream's stamps earlier than one logged before them, or None."""
    times = stream.time_s
    finite = np.isfinite(times)
    if np.count_nonzero(finite) < 2:
        return None
    latest = np.maximum.accumulate(np.where(finite, times, -np.inf))
    late = np.flatnonzero(finite[1:] & (times[1:] < latest[:-1])) + 1
    if not len(late):
        return None
    k = late[0]
    return (
        f"{stream.topic}: {len(late)} stamp(s) out of order, the first message {stream.message_index[k]} stamped"
        f" {times[k]:.9g} s after one stamped {latest[k - 1]:.9g} s; analysed in stamp order"
    )


def check_overlap(pose: Stream, joint: Stream) -> None:
    """Raise :class:`StampError` if the pose and tail streams' time ranges are disjoint."""
    p, j = pose.time_s[np.isfinite(pose.time_s)], joint.time_s[np.isfinite(joint.time_s)]
    if not len(p) or not len(j) or (p.max() >= j.min() and j.max() >= p.min()):
        return
    raise StampError(
        f"{pose.topic} ({_range(pose)}) and {joint.topic} ({_range(joint)}) do not overlap in time: not one swim"
        " (if their clocks differ, analyse by log time with --time log)"
    )


def check_streams(streams: dict, pose: str = "pose", joint: str = "joint") -> list:
    """Check every stream of ``{name: Stream}`` (outlying stamps, then pose and tail overlap);
    returns the warnings (out-of-order stamps). Raises :class:`StampError`."""
    for stream in streams.values():
        check_outlying(stream)
    if pose in streams and joint in streams:
        check_overlap(streams[pose], streams[joint])
    return [warning for warning in map(out_of_order, streams.values()) if warning]
