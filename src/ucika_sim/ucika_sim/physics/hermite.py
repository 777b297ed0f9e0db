"""Cubic Hermite interpolation within an integrator step: the dense output both batch integrators
(:mod:`ucika_sim.physics.batch`, :mod:`ucika_sim.physics.physical_batch`) read their window's
start and end states from."""

import numba


@numba.njit(cache=True, error_model="numpy")
def hermite_weights(theta):
    """The cubic Hermite basis (h00, h10, h01, h11) at fraction theta of a step."""
    t2 = theta * theta
    t3 = t2 * theta
    return 2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + theta, -2.0 * t3 + 3.0 * t2, t3 - t2


@numba.njit(cache=True, error_model="numpy")
def _hermite(theta, h, s0, d0, s1, d1, out):
    """Cubic Hermite interpolation at fraction theta of a step of length h."""
    h00, h10, h01, h11 = hermite_weights(theta)
    for q in range(s0.shape[0]):
        out[q] = h00 * s0[q] + h10 * h * d0[q] + h01 * s1[q] + h11 * h * d1[q]
