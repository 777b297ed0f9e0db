"""The simulator node's parameters: each declared once, with its default, range and meaning
(:mod:`ucika_sim.ros.simulator_node` reads them)."""

from __future__ import annotations

import math

from rcl_interfaces.msg import ParameterDescriptor

from ucika_sim.physics.batch import DEFAULT_STEPS_PER_CYCLE, MAX_STEPS_PER_CYCLE
from ucika_sim.physics.design import CONSTANT_BOUNDS, DESCRIPTIONS, DESIGN_BOUNDS, DESIGN_FIELDS, TABLE1, FixedConstants
from ucika_sim.physics.live import DEFAULT_MAX_BODY_SPEED_MPS, TailLimits
from ucika_sim.physics.model_options import MODEL_OPTION_BOUNDS, MOTOR_BOUNDS, MOTOR_DESCRIPTIONS, PRESETS, STAND_IN_MOTOR, TAIL_MODELS, ModelOptions, MotorParameters

from .parameters import float_descriptor, int_descriptor

CONSTANT_FIELDS = tuple(CONSTANT_BOUNDS)
OPTION_FIELDS = tuple(ModelOptions.__dataclass_fields__)
MOTOR_FIELDS = tuple(MotorParameters.__dataclass_fields__)
#: Motor fields declared as ROS parameters in another unit (parameter name, parameter units per SI
#: unit): `ros2 param load` passes each value through str() and YAML 1.1, which reads 4e-06 as a
#: string, so a dump of the default J_m could not be loaded back. Datasheets give J_m in g cm^2.
MOTOR_PARAMETER_UNITS = {"rotor_inertia_kg_m2": ("rotor_inertia_g_cm2", 1e7)}
MOTOR_PARAMETER_DESCRIPTIONS = {"rotor_inertia_kg_m2": "rotor inertia J_m [g cm^2] (1 g cm^2 = 1e-7 kg m^2), reflected to the joint as N_g^2 J_m"}


def motor_parameter_name(field: str) -> str:
    """The ROS parameter of a MotorParameters field."""
    return MOTOR_PARAMETER_UNITS.get(field, (field, 1.0))[0]


#: The ROS parameters of the motor, in the order of its fields.
MOTOR_PARAMETERS = tuple(motor_parameter_name(field) for field in MOTOR_FIELDS)


def motor_parameter_declarations(motor: MotorParameters = STAND_IN_MOTOR):
    """(parameter name, default, description, low, high) of each motor field as a ROS parameter."""
    for field in MOTOR_FIELDS:
        name, scale = MOTOR_PARAMETER_UNITS.get(field, (field, 1.0))
        low, high = MOTOR_BOUNDS[field]
        yield name, getattr(motor, field) * scale, MOTOR_PARAMETER_DESCRIPTIONS.get(field, MOTOR_DESCRIPTIONS[field]), low * scale, high * scale


def motor_parameter_values(motor_fields) -> dict:
    """{parameter name: value} of a mapping of MotorParameters field to value (SI units), each in its parameter's unit."""
    out = {}
    for field, value in motor_fields.items():
        name, scale = MOTOR_PARAMETER_UNITS.get(field, (field, 1.0))
        out[name] = float(value) * scale
    return out


def motor_from_parameters(values) -> MotorParameters:
    """The motor of a mapping of parameter name to value (in the parameters' units)."""
    return MotorParameters(**{
        field: values[name] / scale for field, (name, scale) in ((f, MOTOR_PARAMETER_UNITS.get(f, (f, 1.0))) for f in MOTOR_FIELDS)
    })
#: Bounds of the model options as ROS parameters (booleans and the tail model have none): the table
#: the options themselves are checked against, so a parameter and a request accept the same values.
OPTION_BOUNDS = MODEL_OPTION_BOUNDS
OPTION_DESCRIPTIONS = {
    "fin_profile_drag_coefficient": "fin profile drag coefficient C_D0 [-]; 0 = off",
    "fin_crossflow_drag_coefficient": "fin cross-flow drag coefficient C_Dn [-]; 0 = off",
    "peduncle_drag_coefficient": "peduncle cross-flow drag coefficient C_Dp [-]; 0 = off",
    "peduncle_height_m": "peduncle height facing the cross-flow h_p [m]",
    "helmbold_lift_slope": "Helmbold's low-aspect-ratio lift slope instead of 2 pi",
    "fin_force_at_mid_chord": "fin forces at mid-chord l2 + CC instead of at l2",
    "body_drag_factor": "factor k_B on the body's X drag [-]",
    "tail_model": f"{' or '.join(TAIL_MODELS)}: the tail follows its command, or is driven by the DC gearmotor's servo",
    "body_yaw": "the planar model: the body yaws (Lamb's body added mass, the tail rod's inertia)",
    "tail_bias_rad": "tail bias theta0 [rad], planar model only: theta_cmd = theta0 - A sin(2 pi f t); > 0 turns clockwise",
}

#: Default limits on the work one episode request may ask for. A trajectory
#: sample costs about 800 bytes on its way out (eleven float lists, Python
#: floats, the serialised reply): 200000 samples (a 30 s episode every 0.15 ms)
#: is about 160 MB. 1024 designs is 16 times the optimiser's chunk, and 1e5
#: episode-seconds (3300 of the paper's 30 s episodes) a few seconds of the
#: batch kernel at the default steps per cycle: an episode worker is never
#: taken for long, and a shutdown waits only for the requests already running.
DEFAULT_MAX_TRAJECTORY_SAMPLES = 200_000
DEFAULT_MAX_BATCH_DESIGNS = 1024
DEFAULT_MAX_BATCH_EPISODE_SECONDS = 1e5


def declare_simulator_parameters(node) -> None:
    """Declares every parameter of the simulator node on ``node`` (a StrictParameters node), each with its descriptor."""
    for name in DESIGN_FIELDS:
        low, high = DESIGN_BOUNDS[name]
        node.declare(
            name,
            getattr(TABLE1, name),
            float_descriptor(f"{DESCRIPTIONS[name]}; live mode takes the tail motion from its input, episodes use it", low, high),
        )
    defaults = FixedConstants()
    for name in CONSTANT_FIELDS:
        low, high = CONSTANT_BOUNDS[name]
        node.declare(name, getattr(defaults, name), float_descriptor(f"fixed model constant {name} (SI units)", low, high))
    node.declare(
        "model",
        "paper",
        ParameterDescriptor(
            description=f"preset of the model options below ({', '.join(PRESETS)}); each option given on its own wins",
            read_only=True,
        ),
    )
    preset = PRESETS.get(node.get_parameter("model").value, PRESETS["paper"])
    for name in OPTION_FIELDS:
        default = getattr(preset, name)
        if name in OPTION_BOUNDS:
            low, high = OPTION_BOUNDS[name]
            node.declare(name, default, float_descriptor(OPTION_DESCRIPTIONS[name], low, high))
        else:
            node.declare(name, default, ParameterDescriptor(description=OPTION_DESCRIPTIONS[name]))
    for name, default, description, low, high in motor_parameter_declarations():
        node.declare(name, default, float_descriptor(description, low, high))
    node.declare("publish_rate_hz", 50.0, float_descriptor("rate of the state topics [Hz] (of simulated time in simulated mode)", 1.0, 1000.0))
    node.declare("physics_rate_hz", 1000.0, float_descriptor("largest RK4 step is 1/physics_rate_hz [Hz]", 10.0, 100000.0))
    node.declare(
        "clock_mode",
        "real_time",
        ParameterDescriptor(description="real_time: follow the ROS clock; simulated: own time from 0, published on /clock", read_only=True),
    )
    node.declare(
        "real_time_factor", 1.0, float_descriptor("simulated mode: simulated seconds per wall second; 0 = as fast as possible", 0.0, 10000.0)
    )
    node.declare(
        "lockstep",
        False,
        ParameterDescriptor(description="simulated mode: advance only once a tail sample stamped at the current time has arrived"),
    )
    node.declare(
        "start_paused",
        False,
        ParameterDescriptor(
            description="start paused: nothing is simulated until the pause service resumes (set the design, let a recorder get ready first); lock-stepped, the first step then waits for its tail sample",
            read_only=True,
        ),
    )
    node.declare("lockstep_timeout_s", 1.0, float_descriptor("lockstep: longest wait for a tail sample [s, wall time]", 0.001, 60.0))
    node.declare(
        "publisher_depth",
        10,
        int_descriptor("history depth of the state and /clock publishers (a slow reliable subscriber loses nothing until this far behind)", 1, 100000, read_only=True),
    )
    node.declare(
        "tail_source",
        "command",
        ParameterDescriptor(
            description="command: ucika_msgs/TailCommand on tail_command; joint_state: sensor_msgs/JointState on measured_joint_states (a real motor)",
            read_only=True,
        ),
    )
    node.declare("tail_joint_name", "tail_joint", ParameterDescriptor(description="name of the tail joint in JointState messages"))
    node.declare("command_timeout_s", 0.2, float_descriptor("no tail sample for this long [s]: hold the tail still", 0.001, 60.0))
    limits = TailLimits()
    node.declare("max_command_age_s", limits.max_age_s, float_descriptor("tail samples stamped further from now are stale [s]", 0.001, 60.0))
    node.declare("max_tail_angle_rad", limits.max_angle_rad, float_descriptor("largest accepted tail angle [rad]", 0.01, math.pi))
    node.declare("max_tail_velocity_rad_s", limits.max_velocity_rad_s, float_descriptor("largest accepted tail rate [rad/s]", 0.01, 1000.0))
    node.declare(
        "max_tail_acceleration_rad_s2", limits.max_acceleration_rad_s2, float_descriptor("largest accepted tail acceleration [rad/s^2]", 0.01, 1e6)
    )
    node.declare("initial_speed_mps", 0.05, float_descriptor("dx1 at start and after reset [m/s]", -10.0, 10.0))
    node.declare("odom_frame", "odom", ParameterDescriptor(description="world-fixed frame (REP 105)"))
    node.declare(
        "publish_tf",
        True,
        ParameterDescriptor(
            description="publish the fish's TF tree: odom -> base_link -> tail_link on /tf at the publish rate, "
            "tail_link -> fin_link on /tf_static"
        ),
    )
    node.declare(
        "marker_rate_hz",
        10.0,
        float_descriptor("rate of the fish's visualization markers on markers [Hz] (of simulated time in simulated mode); 0 = off", 0.0, 100.0),
    )
    node.declare("trail_duration_s", 5.0, float_descriptor("length of the fin tip's trail drawn in the markers [s]; 0 = none", 0.0, 60.0))
    node.declare("base_frame", "base_link", ParameterDescriptor(description="body frame (REP 105)"))
    node.declare(
        "episode_steps_per_cycle",
        DEFAULT_STEPS_PER_CYCLE,
        int_descriptor("episode services: RK4 steps per tail cycle (the work of an episode grows with it)", 8, MAX_STEPS_PER_CYCLE),
    )
    node.declare(
        "max_trajectory_samples",
        DEFAULT_MAX_TRAJECTORY_SAMPLES,
        int_descriptor("run_episode: most trajectory samples one request may ask for (duration / sample period + 1)", 1, 2_000_000),
    )
    node.declare(
        "max_batch_designs", DEFAULT_MAX_BATCH_DESIGNS, int_descriptor("run_episode_batch: most designs per request", 1, 100_000)
    )
    node.declare(
        "max_batch_episode_seconds",
        DEFAULT_MAX_BATCH_EPISODE_SECONDS,
        float_descriptor("episode services: most simulated seconds per request (designs x duration_s) [s]", 1.0, 1e7),
    )
    node.declare(
        "max_body_speed_mps",
        DEFAULT_MAX_BODY_SPEED_MPS,
        float_descriptor("live: a body speed beyond this is a diverged state, reported and reset [m/s]", 0.01, 100.0),
    )

