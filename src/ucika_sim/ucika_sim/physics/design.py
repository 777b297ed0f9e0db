"""The UC-Ika 1 design: the seven optimised parameters, the fixed constants,
their bounds and validation (shared ``MODEL.md``, Table 1 of the paper).

A :class:`Design` is always valid: its constructor rejects non-finite
values, non-positive lengths or frequency, values outside
:data:`DESIGN_BOUNDS` and a fin whose span does not exceed its chord. The
error names the field, the value and the limit, so nothing half-valid is ever
integrated. Batches of designs are plain ``(n, 8)`` float arrays whose
columns follow :data:`DESIGN_FIELDS`; :func:`validate_design_array` checks
them row by row without raising.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .fields import FieldError, check_fields

#: Field names of a design, in the column order of design arrays.
DESIGN_FIELDS = (
    "amplitude_rad",
    "frequency_hz",
    "body_vertical_semi_axis_m",
    "body_horizontal_semi_axis_m",
    "peduncle_length_m",
    "fin_span_m",
    "fin_half_chord_m",
    "gear_ratio",
)

#: The paper's seven parameters; the paper's model ignores the gear ratio.
PAPER_FIELDS = DESIGN_FIELDS[:7]

#: Gear ratio of a design that does not name one (the physical model's motor-driven tail).
DEFAULT_GEAR_RATIO = 30.0

#: The paper's symbol of each field.
PAPER_SYMBOLS = dict(zip(DESIGN_FIELDS, ("A", "f", "a", "b", "l2", "L", "CC", "N_g")))

#: Human-readable meaning of each field, used in errors and ROS parameter descriptors.
DESCRIPTIONS = {
    "amplitude_rad": "tail pitching amplitude A [rad]",
    "frequency_hz": "tail pitching frequency f [Hz]",
    "body_vertical_semi_axis_m": "vertical semi-axis a of the body ellipsoid [m]",
    "body_horizontal_semi_axis_m": "horizontal semi-axis b of the body ellipsoid [m]",
    "peduncle_length_m": "tail peduncle length l2 [m]",
    "fin_span_m": "caudal fin span L [m]",
    "fin_half_chord_m": "caudal fin half chord CC [m]",
    "gear_ratio": "gear ratio N_g of the tail's gearmotor [-] (motor-driven tail only)",
}

#: Search and validity bounds (inclusive), chosen as physically sensible for a
#: robot of body length l1 = 0.26 m with Table 1 well inside:
#: - A: 0.5 deg to 30 deg, the range of carangiform tail-beat amplitudes;
#: - f: 0.2 Hz to 5 Hz, what a geared DC motor driving the tail can do;
#: - a, b: 0.02 m up to l1/2 = 0.13 m, so the ellipsoid stays prolate along X;
#: - l2: 0.03 m to 0.30 m, a peduncle shorter than about one body length;
#: - L: 0.05 m to 0.40 m, CC: 0.01 m to 0.15 m, with the span > chord rule on top;
#: - N_g: the catalogue's 6.25:1 to 150:1 (ucika_sim.physics.model_options.GEAR_RATIOS).
DESIGN_BOUNDS = {
    "amplitude_rad": (math.radians(0.5), math.radians(30.0)),
    "frequency_hz": (0.2, 5.0),
    "body_vertical_semi_axis_m": (0.02, 0.13),
    "body_horizontal_semi_axis_m": (0.02, 0.13),
    "peduncle_length_m": (0.03, 0.30),
    "fin_span_m": (0.05, 0.40),
    "fin_half_chord_m": (0.01, 0.15),
    "gear_ratio": (6.25, 150.0),
}


#: Validity bounds (inclusive) of the fixed constants, wide enough for other
#: robots and waters, narrow enough to reject nonsense.
CONSTANT_BOUNDS = {
    "body_length_m": (0.05, 2.0),
    "water_density_kg_m3": (900.0, 1100.0),
    "body_drag_coefficient_x": (0.01, 5.0),
    "body_drag_coefficient_y": (0.01, 5.0),
    "reference_body_mass_kg": (0.01, 1000.0),
    "reference_tail_mass_kg": (0.001, 100.0),
    "reference_vertical_semi_axis_m": (0.005, 1.0),
    "reference_horizontal_semi_axis_m": (0.005, 1.0),
    "reference_peduncle_length_m": (0.005, 1.0),
}


class DesignError(FieldError):
    """A design value (or fixed constant) is invalid; ``field``, ``value`` and ``limit`` say why."""


@dataclass(frozen=True)
class FixedConstants:
    """Constants of the model that are not optimised (Table 1).

    The reference masses are those of Table 1's geometry; masses of other
    designs scale with the body volume (MODEL.md: "masses follow the geometry").
    """

    body_length_m: float = 0.260
    water_density_kg_m3: float = 998.0
    body_drag_coefficient_x: float = 0.5
    body_drag_coefficient_y: float = 0.5
    reference_body_mass_kg: float = 3.076
    reference_tail_mass_kg: float = 0.479
    reference_vertical_semi_axis_m: float = 0.084
    reference_horizontal_semi_axis_m: float = 0.050
    reference_peduncle_length_m: float = 0.140

    def __post_init__(self):
        check_fields(self, CONSTANT_BOUNDS, DesignError)


@dataclass(frozen=True)
class Design:
    """One UC-Ika 1 design: the seven parameters the paper optimises (SI units)."""

    amplitude_rad: float
    frequency_hz: float
    body_vertical_semi_axis_m: float
    body_horizontal_semi_axis_m: float
    peduncle_length_m: float
    fin_span_m: float
    fin_half_chord_m: float
    gear_ratio: float = DEFAULT_GEAR_RATIO

    def __post_init__(self):
        for name in DESIGN_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise DesignError(name, value, "must be a real number")
            object.__setattr__(self, name, float(value))
        error = design_error(self.as_array())
        if error is not None:
            raise error

    @classmethod
    def from_symbols(cls, A, f, a, b, l2, L, CC, N_g=DEFAULT_GEAR_RATIO) -> "Design":
        """Build a design from the paper's symbols (SI units, f in Hz) and a gear ratio."""
        return cls(A, f, a, b, l2, L, CC, N_g)

    @classmethod
    def from_array(cls, row) -> "Design":
        """Build a design from a sequence in :data:`DESIGN_FIELDS` order (7 values: the default gear ratio)."""
        row = np.asarray(row, dtype=float)
        if row.shape == (len(PAPER_FIELDS),):
            row = np.append(row, DEFAULT_GEAR_RATIO)
        if row.shape != (len(DESIGN_FIELDS),):
            raise ValueError(f"a design needs {len(DESIGN_FIELDS)} values, got shape {row.shape}")
        return cls(*row.tolist())

    def as_array(self) -> np.ndarray:
        """The design as a float array of shape (8,), columns :data:`DESIGN_FIELDS`."""
        return np.array([getattr(self, name) for name in DESIGN_FIELDS], dtype=float)

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in DESIGN_FIELDS}

    def replace(self, **changes) -> "Design":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def body_mass_kg(self, constants: FixedConstants = FixedConstants()) -> float:
        return float(body_mass_kg(self.as_array(), constants))

    def tail_mass_kg(self, constants: FixedConstants = FixedConstants()) -> float:
        return float(tail_mass_kg(self.as_array(), constants))



def body_mass_kg(designs, constants: FixedConstants = FixedConstants()):
    """Body mass m1 [kg] of designs of shape (..., 8): Table 1's m1 scaled by a*b (l1 fixed)."""
    designs = np.asarray(designs, dtype=float)
    a, b = designs[..., 2], designs[..., 3]
    reference = constants.reference_vertical_semi_axis_m * constants.reference_horizontal_semi_axis_m
    return constants.reference_body_mass_kg * (a * b) / reference


def tail_mass_kg(designs, constants: FixedConstants = FixedConstants()):
    """Tail mass m2 [kg] of designs of shape (..., 8): Table 1's m2 scaled by a*b*l2."""
    designs = np.asarray(designs, dtype=float)
    a, b, l2 = designs[..., 2], designs[..., 3], designs[..., 4]
    reference = (
        constants.reference_vertical_semi_axis_m
        * constants.reference_horizontal_semi_axis_m
        * constants.reference_peduncle_length_m
    )
    return constants.reference_tail_mass_kg * (a * b * l2) / reference


def design_error(row) -> DesignError | None:
    """The first thing wrong with one design row of shape (8,), or None if valid."""
    row = np.asarray(row, dtype=float)
    for name, value in zip(DESIGN_FIELDS, row.tolist()):
        low, high = DESIGN_BOUNDS[name]
        if not math.isfinite(value):
            return DesignError(name, value, "must be finite")
        if value <= 0:
            return DesignError(name, value, "must be > 0")
        if value < low:
            return DesignError(name, value, f"below the lower bound {low:.6g} of {DESCRIPTIONS[name]}")
        if value > high:
            return DesignError(name, value, f"above the upper bound {high:.6g} of {DESCRIPTIONS[name]}")
    span, half_chord = row[5], row[6]
    if not span > 2.0 * half_chord:
        return DesignError(
            "fin_span_m",
            float(span),
            f"the fin span must exceed its chord 2*fin_half_chord_m = {2.0 * half_chord:.6g} m",
        )
    return None


def as_design_array(designs) -> np.ndarray:
    """Designs as a float array of shape (n, 8) from an array (7 columns: the default gear ratio) or :class:`Design` s."""
    if isinstance(designs, Design):
        designs = [designs]
    if len(designs) and isinstance(designs[0], Design):
        return np.array([design.as_array() for design in designs])
    array = np.asarray(designs, dtype=float)
    return as_full_designs(array.reshape(1, -1) if array.ndim == 1 else array)


def validate_design_array(designs) -> list:
    """Check every row of a design array of shape (n, 8) without raising.

    Returns a list of length n holding None for a valid row and the
    :class:`DesignError` of an invalid one.
    """
    designs = as_full_designs(designs)
    if designs.ndim != 2 or designs.shape[1] != len(DESIGN_FIELDS):
        raise ValueError(f"design arrays have shape (n, {len(DESIGN_FIELDS)}), got {designs.shape}")
    return [design_error(row) for row in designs]


def as_full_designs(designs) -> np.ndarray:
    """Design rows of 7 paper values get the default gear ratio appended; 8-column rows pass as they are."""
    designs = np.asarray(designs, dtype=float)
    if designs.ndim >= 1 and designs.shape[-1] == len(PAPER_FIELDS):
        ratio = np.full(designs.shape[:-1] + (1,), DEFAULT_GEAR_RATIO)
        designs = np.concatenate([designs, ratio], axis=-1)
    return designs


def bounds_arrays() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds, each of shape (8,), in :data:`DESIGN_FIELDS` order."""
    low = np.array([DESIGN_BOUNDS[name][0] for name in DESIGN_FIELDS])
    high = np.array([DESIGN_BOUNDS[name][1] for name in DESIGN_FIELDS])
    return low, high


def random_designs(n: int, rng: np.random.Generator) -> np.ndarray:
    """n valid designs drawn uniformly within the bounds (rejecting invalid ones), shape (n, 8)."""
    low, high = bounds_arrays()
    rows = []
    while len(rows) < n:
        candidates = low + (high - low) * rng.random((2 * (n - len(rows)) + 1, len(DESIGN_FIELDS)))
        rows.extend(row for row, error in zip(candidates, validate_design_array(candidates)) if error is None)
    return np.array(rows[:n])


#: Table 1 of the paper: the paper's optimum, the default design everywhere.
TABLE1 = Design(
    amplitude_rad=math.pi / 60,
    frequency_hz=1.502,
    body_vertical_semi_axis_m=0.084,
    body_horizontal_semi_axis_m=0.050,
    peduncle_length_m=0.140,
    fin_span_m=0.260,
    fin_half_chord_m=0.070,
)
