"""Options of the model beyond the paper: fin and peduncle losses, and a tail
driven by a brushed DC gearmotor (shared ``MODEL.md``, "The physical model").

:class:`ModelOptions` names each option (every one is off in :data:`PAPER`,
which is the paper's model bit for bit); :class:`MotorParameters` holds the
motor, its driver and its servo. :data:`PHYSICAL` turns every option on.
The equations that use them are in :mod:`ucika_sim.physics.model`;
:data:`PLANAR_MODEL` adds the body's yaw (:mod:`ucika_sim.physics.planar`).

Sources of the coefficients (MODEL.md):

- fin profile drag C_D0 = 0.03: two-sided laminar skin friction 0.011-0.022
  at chord Reynolds numbers 1.4-6e4 (Blasius, 1.328/sqrt(Re) per side), plus edges;
- fin and peduncle cross-flow drag C_Dn = C_Dp = 1.2: a flat plate or a bar
  broadside to the flow (Hoerner, "Fluid-Dynamic Drag", 1965, ch. 3);
- Helmbold's low-aspect-ratio lift slope 2 pi AR / (2 + sqrt(AR^2 + 4))
  (Helmbold 1942, as in Anderson, "Fundamentals of Aerodynamics", sec. 5.3);
- peduncle height h_p = 25 mm: assumed, the robot's drawings give none;
- fin forces at mid-chord r_f = l2 + CC: the quarter-to-half-chord centre of
  pressure of a pitching plate, instead of the paper's point 2;
- the stand-in motor: a 12 V 37 mm catalogue gearmotor (no-load 10,000 rpm at
  0.2 A, stall 5.5 A), so R = 12 V / 5.5 A = 2.18 ohm and
  k_t = k_e = (12 V - 0.2 A R) / 1047 rad/s = 0.0110 N m/A; rotor inertia
  4e-6 kg m^2 (assumed); driver peak 2.75 A, continuous 1.4 A.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .fields import check_fields

TAIL_MODELS = ("kinematic", "motor")

#: Gear ratios on offer (a 37 mm gearmotor range) and their gearbox
#: efficiencies. The catalogue states 0.80 for the single stage (6.25:1) and
#: 0.55 for the longest train (150:1); between them the efficiency is taken
#: log-linear in the ratio, i.e. a constant loss per factor of reduction.
GEAR_RATIOS = (6.25, 10.0, 18.75, 30.0, 50.0, 70.0, 100.0, 150.0)
GEAR_EFFICIENCY_RANGE = (0.80, 0.55)


def catalogue_gearbox_efficiency(gear_ratio):
    """Gearbox efficiency [-] of ratios in [6.25, 150] (log-linear between the catalogue's ends)."""
    ratio = np.asarray(gear_ratio, dtype=float)
    low, high = GEAR_RATIOS[0], GEAR_RATIOS[-1]
    share = np.log(np.clip(ratio, low, high) / low) / math.log(high / low)
    return GEAR_EFFICIENCY_RANGE[0] + share * (GEAR_EFFICIENCY_RANGE[1] - GEAR_EFFICIENCY_RANGE[0])


def nearest_gear_ratio(gear_ratio):
    """The catalogue ratio nearest (in log ratio) to each value, same shape."""
    ratio = np.asarray(gear_ratio, dtype=float)
    catalogue = np.log(np.array(GEAR_RATIOS))
    index = np.argmin(np.abs(np.log(np.clip(ratio, 1e-9, None))[..., None] - catalogue), axis=-1)
    return np.array(GEAR_RATIOS)[index]


#: Bounds of the numeric model options (inclusive).
MODEL_OPTION_BOUNDS = {name: (low, high) for name, low, high in (
    ("fin_profile_drag_coefficient", 0.0, 1.0),
    ("fin_crossflow_drag_coefficient", 0.0, 5.0),
    ("peduncle_drag_coefficient", 0.0, 5.0),
    ("peduncle_height_m", 0.001, 0.2),
    ("body_drag_factor", 0.1, 10.0),
    ("tail_bias_rad", -math.radians(30.0), math.radians(30.0)),
)}


@dataclass(frozen=True)
class PlanarOptions:
    """What the planar model adds to the physical model's options (defaults: the planar model)."""

    #: Lamb's added mass of the ellipsoidal body (surge, sway, yaw) in Kirchhoff's form.
    body_added_mass: bool = True
    #: The tail rod's mass at its own centre; False lumps it as the 2-DOF models do (check (a)).
    rigid_tail_rod: bool = True
    #: False holds the heading at 0: the 2-DOF models' body.
    yaw_free: bool = True
    #: theta0 [rad], the tail's bias: theta_cmd = theta0 - A sin(2 pi f t); positive turns clockwise.
    tail_bias_rad: float = 0.0

    def __post_init__(self):
        for name in ("body_added_mass", "rigid_tail_rod", "yaw_free"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} = {getattr(self, name)!r} is invalid: must be true or false")
        bias = self.tail_bias_rad
        if isinstance(bias, bool) or not isinstance(bias, (int, float, np.floating, np.integer)) or not math.isfinite(bias):
            raise ValueError(f"tail_bias_rad = {bias!r} is invalid: must be a finite real number")
        if abs(bias) > math.radians(30.0):
            raise ValueError(f"tail_bias_rad = {bias!r} is invalid: must be within +/-30 deg (0.5236 rad)")
        object.__setattr__(self, "tail_bias_rad", float(bias))



@dataclass(frozen=True)
class ModelOptions:
    """Which physics beyond the paper an episode includes (defaults: the paper's model).

    A coefficient of 0 switches its term off.
    """

    #: C_D0, chordwise profile drag of the fin, D = 1/2 rho S C_D0 U v_t.
    fin_profile_drag_coefficient: float = 0.0
    #: C_Dn, cross-flow drag of the fin, 1/2 rho S C_Dn |v_n| v_n added to its normal force.
    fin_crossflow_drag_coefficient: float = 0.0
    #: C_Dp, cross-flow drag of the peduncle bar, per length 1/2 rho C_Dp h_p |u_n| u_n.
    peduncle_drag_coefficient: float = 0.0
    #: h_p, the peduncle's height facing the cross-flow [m].
    peduncle_height_m: float = 0.025
    #: Lift slope: Helmbold's low-aspect-ratio value instead of the paper's 2 pi.
    helmbold_lift_slope: bool = False
    #: Fin forces at mid-chord r_f = l2 + CC instead of the paper's point 2 (r_f = l2).
    fin_force_at_mid_chord: bool = False
    #: k_B, factor on the body's X drag.
    body_drag_factor: float = 1.0
    #: "kinematic": theta2(t) imposed (the paper); "motor": driven by the DC gearmotor.
    tail_model: str = "kinematic"
    #: The planar model (MODEL.md, "The planar model"): the body yaws, with Lamb's added mass of
    #: the body and the tail rod's own inertia (:mod:`ucika_sim.physics.planar`).
    body_yaw: bool = False
    #: theta0, the tail's bias [rad] (planar model): theta_cmd = theta0 - A sin(2 pi f t); > 0 turns clockwise.
    tail_bias_rad: float = 0.0

    def __post_init__(self):
        check_fields(self, MODEL_OPTION_BOUNDS)
        for name in ("helmbold_lift_slope", "fin_force_at_mid_chord", "body_yaw"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} = {getattr(self, name)!r} is invalid: must be true or false")
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.tail_model not in TAIL_MODELS:
            raise ValueError(f"tail_model = {self.tail_model!r} is invalid: choose one of {', '.join(TAIL_MODELS)}")
        if self.tail_bias_rad != 0.0 and not self.body_yaw:
            # Both 2-DOF models hold the heading: a bias would only bend their straight swim.
            raise ValueError(f"tail_bias_rad = {self.tail_bias_rad!r} is invalid without body_yaw = true (the planar model)")

    @property
    def is_paper(self) -> bool:
        """True when every option is off: the paper's model, integrated by the paper's code."""
        return self == PAPER

    @property
    def motor(self) -> bool:
        return self.tail_model == "motor"

    @property
    def family(self) -> str:
        """Which model this is: "paper" (every option off), "planar" (the body yaws) or "physical"."""
        return "paper" if self.is_paper else "planar" if self.body_yaw else "physical"

    @property
    def planar(self):
        """The planar model's own options (:class:`PlanarOptions`), None if the heading is held."""
        if not self.body_yaw:
            return None
        return PlanarOptions(tail_bias_rad=self.tail_bias_rad)

    def replace(self, **changes) -> "ModelOptions":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: The paper's model: every option off.
PAPER = ModelOptions()
#: The physical model: every loss on, Helmbold's lift slope, forces at mid-chord, the motor-driven tail.
PHYSICAL = ModelOptions(
    fin_profile_drag_coefficient=0.03,
    fin_crossflow_drag_coefficient=1.2,
    peduncle_drag_coefficient=1.2,
    peduncle_height_m=0.025,
    helmbold_lift_slope=True,
    fin_force_at_mid_chord=True,
    body_drag_factor=1.0,
    tail_model="motor",
)
#: The planar model: the physical model, and the body yaws.
PLANAR_MODEL = PHYSICAL.replace(body_yaw=True)
PRESETS = {"paper": PAPER, "physical": PHYSICAL, "planar": PLANAR_MODEL}


#: Bounds of the motor parameters (inclusive): the one table that the episode request, the
#: simulator's parameters and a run's settings are checked against. All finite: a real motor has
#: a supply and a driver with limits (the unlimited drive is :class:`IdealMotor`'s alone).
MOTOR_BOUNDS = {
    "resistance_ohm": (0.0, 100.0),
    "torque_constant_nm_per_a": (1e-4, 1.0),
    "back_emf_constant_v_s_per_rad": (1e-4, 1.0),
    "no_load_current_a": (0.0, 10.0),
    "friction_speed_rad_s": (0.01, 1000.0),
    "rotor_inertia_kg_m2": (0.0, 1e-2),
    "gearbox_efficiency": (0.0, 1.0),
    "supply_voltage_v": (0.1, 1000.0),
    "peak_current_a": (0.01, 1000.0),
    "continuous_current_a": (0.01, 1000.0),
    "regeneration_efficiency": (0.0, 1.0),
    "hotel_power_w": (0.0, 1000.0),
    "servo_bandwidth_ratio": (0.5, 1000.0),
    "servo_min_bandwidth_hz": (0.1, 1000.0),
    "servo_damping_ratio": (0.1, 10.0),
}
#: The ideal drive's bounds: no back-EMF, and no supply or driver limit (+inf allowed).
IDEAL_MOTOR_BOUNDS = MOTOR_BOUNDS | {
    "back_emf_constant_v_s_per_rad": (0.0, 1.0),
    "supply_voltage_v": (0.1, 1000.0, True),
    "peak_current_a": (0.01, 1000.0, True),
    "continuous_current_a": (0.01, 1000.0, True),
}
#: k_t and k_e are one constant in SI units (the power k_t i omega the motor converts is the power
#: k_e omega i it draws for it); a relative difference within this is the rounding of a datasheet.
TORQUE_BACK_EMF_RTOL = 1e-6

#: Meaning and unit of each motor parameter (ROS parameter descriptors, errors).
MOTOR_DESCRIPTIONS = {
    "resistance_ohm": "motor armature resistance R [ohm]",
    "torque_constant_nm_per_a": "motor torque constant k_t [N m/A]: equals k_e (in SI units they are one constant), so set both at once",
    "back_emf_constant_v_s_per_rad": "motor back-EMF constant k_e [V s/rad]: equals k_t (in SI units they are one constant), so set both at once",
    "no_load_current_a": "no-load current i0 [A]: friction torque k_t i0 tanh(omega_m / friction_speed_rad_s)",
    "friction_speed_rad_s": "rotor speed scale of the friction torque's tanh [rad/s]",
    "rotor_inertia_kg_m2": "rotor inertia J_m [kg m^2], reflected to the joint as N_g^2 J_m",
    "gearbox_efficiency": "gearbox efficiency eta_g [-]; 0 = the catalogue value of the gear ratio",
    "supply_voltage_v": "supply voltage V_s [V]: the servo's voltage saturates at +/-V_s",
    "peak_current_a": "driver current limit i_max [A]",
    "continuous_current_a": "continuous current rating [A]: an eligible design keeps its RMS current within it",
    "regeneration_efficiency": "share of negative electrical power returned to the supply [-]; 0 = none counted",
    "hotel_power_w": "electronics hotel load added to the electrical power [W]",
    "servo_bandwidth_ratio": "servo natural frequency as a multiple of the tail frequency [-]",
    "servo_min_bandwidth_hz": "lowest servo natural frequency [Hz]",
    "servo_damping_ratio": "servo damping ratio zeta [-]",
}


@dataclass(frozen=True)
class MotorParameters:
    """The tail's brushed DC gearmotor, its driver and its position servo (the stand-in motor by default).

    The gear ratio is part of the design (``Design.gear_ratio``), not of the motor.
    """

    resistance_ohm: float = 2.18
    torque_constant_nm_per_a: float = 0.0110
    back_emf_constant_v_s_per_rad: float = 0.0110
    no_load_current_a: float = 0.2
    friction_speed_rad_s: float = 5.0
    rotor_inertia_kg_m2: float = 4e-6
    gearbox_efficiency: float = 0.0
    supply_voltage_v: float = 12.0
    peak_current_a: float = 2.75
    continuous_current_a: float = 1.4
    regeneration_efficiency: float = 0.0
    hotel_power_w: float = 0.0
    servo_bandwidth_ratio: float = 5.0
    servo_min_bandwidth_hz: float = 5.0
    servo_damping_ratio: float = 0.8

    def __post_init__(self):
        check_fields(self, IDEAL_MOTOR_BOUNDS if self.ideal else MOTOR_BOUNDS)
        if not self.ideal:
            self._check_real()
        if self.resistance_ohm == 0.0 and (self.back_emf_constant_v_s_per_rad != 0.0 or math.isfinite(self.supply_voltage_v)):
            raise ValueError(
                "resistance_ohm = 0 is invalid unless back_emf_constant_v_s_per_rad = 0 and supply_voltage_v = inf "
                "(an ideal current-driven motor)"
            )
        if self.continuous_current_a > self.peak_current_a:
            raise ValueError(
                f"continuous_current_a = {self.continuous_current_a!r} is invalid: must not exceed peak_current_a = {self.peak_current_a!r}"
            )

    @property
    def ideal(self) -> bool:
        """True only for :class:`IdealMotor`, the test drive no request or parameter can give."""
        return False

    def _check_real(self) -> None:
        """What physics asks of a real motor beyond the bounds; ValueError names the fields."""
        k_t, k_e = self.torque_constant_nm_per_a, self.back_emf_constant_v_s_per_rad
        if not math.isclose(k_t, k_e, rel_tol=TORQUE_BACK_EMF_RTOL, abs_tol=0.0):
            # A motor with k_e < k_t would make torque without drawing its power: efficiencies above 1.
            raise ValueError(
                f"torque_constant_nm_per_a = {k_t!r} and back_emf_constant_v_s_per_rad = {k_e!r} are invalid: "
                f"in SI units they are one constant, so they must be equal (within {TORQUE_BACK_EMF_RTOL:g} relative); "
                "set both at once"
            )
        if self.resistance_ohm == 0.0:
            raise ValueError("resistance_ohm = 0.0 is invalid: a real motor's armature has resistance (must be > 0)")

    def replace(self, **changes) -> "MotorParameters":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class IdealMotor(MotorParameters):
    """A drive without resistance, back-EMF, friction or limits: the kinematic tail, motor-driven.

    For tests of the motor model only (it must reproduce the imposed tail). Its electrical power is
    nothing but what it passes on, so its electrical efficiency is undefined; no real motor is like it,
    and the episode request, the simulator's parameters and a run's settings build only
    :class:`MotorParameters`, which refuse it.
    """

    @property
    def ideal(self) -> bool:
        return True


STAND_IN_MOTOR = MotorParameters()

#: An ideal drive: no resistance, back-EMF or friction, no limits, a very stiff servo (tests only).
IDEAL_MOTOR = IdealMotor(
    resistance_ohm=0.0,
    back_emf_constant_v_s_per_rad=0.0,
    no_load_current_a=0.0,
    rotor_inertia_kg_m2=0.0,
    gearbox_efficiency=1.0,
    supply_voltage_v=math.inf,
    peak_current_a=math.inf,
    continuous_current_a=math.inf,
    servo_bandwidth_ratio=60.0,
    servo_min_bandwidth_hz=5.0,
)
