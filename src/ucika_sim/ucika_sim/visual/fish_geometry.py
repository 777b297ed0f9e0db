"""The fish's rigid geometry and where its tail is, for drawing it (TF, URDF, markers).

Frames (REP 103): ``base_link`` at the body's centre of mass, X forward, Z up;
``tail_link`` at the tail joint (the rear of the body, x = -l1/2), turned by
the tail angle theta2 about Z; ``fin_link`` at point 2 (the peduncle/fin
joint, x = -l2 in ``tail_link``), fixed to the peduncle. The fin's chord runs
along the peduncle from point 2 backwards, its span is vertical (MODEL.md,
eqs. 2 and 5). Plain numpy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ucika_sim.physics.design import Design, FixedConstants, body_mass_kg, tail_mass_kg

#: Drawn thickness of the fin plate and width of the peduncle bar [m]; the model has no thickness.
FIN_THICKNESS_M = 0.004
PEDUNCLE_WIDTH_M = 0.012
#: The peduncle's height when the model options give none (the physical model's default) [m].
DEFAULT_PEDUNCLE_HEIGHT_M = 0.025


@dataclass(frozen=True)
class FishGeometry:
    """Dimensions of one design as drawn [m, kg]."""

    body_semi_axes_m: tuple  # (x, y, z) = (l1/2, b, a)
    peduncle_length_m: float  # l2
    peduncle_height_m: float
    fin_span_m: float  # L
    fin_chord_m: float  # 2 CC
    body_mass_kg: float  # m1
    tail_mass_kg: float  # m2

    @classmethod
    def from_design(
        cls, design: Design, constants: FixedConstants = FixedConstants(), peduncle_height_m: float = DEFAULT_PEDUNCLE_HEIGHT_M
    ) -> "FishGeometry":
        row = design.as_array()
        return cls(
            body_semi_axes_m=(constants.body_length_m / 2, design.body_horizontal_semi_axis_m, design.body_vertical_semi_axis_m),
            peduncle_length_m=design.peduncle_length_m,
            peduncle_height_m=float(peduncle_height_m),
            fin_span_m=design.fin_span_m,
            fin_chord_m=2 * design.fin_half_chord_m,
            body_mass_kg=float(body_mass_kg(row, constants)),
            tail_mass_kg=float(tail_mass_kg(row, constants)),
        )

    @property
    def tail_joint_xyz(self) -> tuple:
        """Origin of ``tail_link`` in ``base_link`` [m]: the rear of the body, b1 = l1/2 behind the centre."""
        return (-self.body_semi_axes_m[0], 0.0, 0.0)

    @property
    def fin_joint_xyz(self) -> tuple:
        """Origin of ``fin_link`` (point 2) in ``tail_link`` [m]."""
        return (-self.peduncle_length_m, 0.0, 0.0)

    @property
    def fin_centre_xyz(self) -> tuple:
        """Centre of the fin plate in ``fin_link`` [m]: half a chord behind point 2."""
        return (-self.fin_chord_m / 2, 0.0, 0.0)

    @property
    def fin_size_xyz(self) -> tuple:
        """Chord, thickness, span of the fin plate [m]."""
        return (self.fin_chord_m, FIN_THICKNESS_M, self.fin_span_m)

    @property
    def peduncle_size_xyz(self) -> tuple:
        return (self.peduncle_length_m, PEDUNCLE_WIDTH_M, self.peduncle_height_m)


def yaw_quaternion(theta):
    """Quaternions (x, y, z, w) of turns by ``theta`` [rad] about Z; shape theta.shape + (4,)."""
    half = 0.5 * np.asarray(theta, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def yaw_of_quaternion(quaternion):
    """The turn about Z [rad] of quaternions (x, y, z, w) of shape (..., 4) that turn about Z only."""
    q = np.asarray(quaternion, dtype=float)
    return 2.0 * np.arctan2(q[..., 2], q[..., 3])


def tail_point_xy(geometry: FishGeometry, x, y, theta, distance_m, heading=0.0):
    """Where the point ``distance_m`` behind the tail joint along the peduncle is, in ``odom`` [m].

    ``x``, ``y``: the body's centre (x1, y1) [m]; ``theta``: tail angle theta2
    [rad]; ``heading``: the body's yaw psi [rad] (the planar model; 0 where the
    heading is held); broadcast together. Returns shape (..., 2). ``distance_m`` = l2 is
    point 2 (eq. 2), l2 + 2 CC the fin's trailing edge.
    """
    x, y, theta, heading = np.broadcast_arrays(*(np.asarray(value, dtype=float) for value in (x, y, theta, heading)))
    # In the body frame first, then turned by the heading.
    bx = geometry.tail_joint_xyz[0] - distance_m * np.cos(theta)
    by = -distance_m * np.sin(theta)
    cos_psi, sin_psi = np.cos(heading), np.sin(heading)
    return np.stack([x + cos_psi * bx - sin_psi * by, y + sin_psi * bx + cos_psi * by], axis=-1)


def fin_trailing_edge_xy(geometry: FishGeometry, x, y, theta, heading=0.0):
    """The fin's trailing edge (the tip that draws the wake) in ``odom`` [m], shape (..., 2)."""
    return tail_point_xy(geometry, x, y, theta, geometry.peduncle_length_m + geometry.fin_chord_m, heading)


def fin_force_origin_xy(geometry: FishGeometry, theta, at_mid_chord: bool = False):
    """Where the fin force acts, in ``base_link`` [m], shape theta.shape + (2,): point 2, or mid-chord l2 + CC."""
    distance = geometry.peduncle_length_m + (geometry.fin_chord_m / 2 if at_mid_chord else 0.0)
    return tail_point_xy(geometry, 0.0, 0.0, theta, distance)

