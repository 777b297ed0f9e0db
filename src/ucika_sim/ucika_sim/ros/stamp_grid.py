"""Stamps of a fixed-rate stream that catches up instead of skipping (free of ROS).

A timer that fires late on a busy machine would lose messages; the nodes ask
this grid which stamps are due and publish each one, so the rate holds and
stamps stay evenly spaced. After a stall longer than ``max_lag_s`` the grid
restarts at the current time rather than sending a burst of stale stamps.
"""

from __future__ import annotations


class StampGrid:
    """Due stamps t0, t0 + period, ... [s]; ``restart(t0)`` fixes t0, else the first ``due`` call does."""

    def __init__(self, max_lag_s: float):
        self.max_lag_s = max_lag_s
        self.next_s = None

    def restart(self, start_s=None) -> None:
        self.next_s = start_s

    def due(self, now_s: float, period_s: float) -> list:
        """Every stamp up to now (1% of a period early counts as on time), in order."""
        if self.next_s is None or now_s - self.next_s > self.max_lag_s:
            self.next_s = now_s
        stamps = []
        while self.next_s <= now_s + 0.01 * period_s:
            stamps.append(self.next_s)
            self.next_s += period_s
        return stamps
