"""The optimiser node's parameters: each declared once, with its default, range and meaning.

A table a reader (and ``ros2 param describe``) can check: the node reads them in
:mod:`ucika_optimiser.ros.optimiser_node`.
"""

from __future__ import annotations

from rclpy.parameter import Parameter
from ucika_sim.physics.design import DESIGN_FIELDS
from ucika_sim.physics.episode import EPISODE_MODES
from ucika_sim.physics.metrics import OBJECTIVES
from ucika_sim.ros.parameters import descriptor
from ucika_sim.physics.model_options import MODEL_OPTION_BOUNDS, PRESETS
from ucika_sim.ros.simulator_parameters import OPTION_DESCRIPTIONS, motor_parameter_declarations

#: The model's fluid coefficients a run may set (a robot fitted by ``ucika-bag fit``): each defaults to its preset's.
FLUID_COEFFICIENTS = ("fin_profile_drag_coefficient", "fin_crossflow_drag_coefficient", "peduncle_drag_coefficient", "body_drag_factor")

from ucika_optimiser.pareto import DEFAULT_MOPSO, FRONT_STRATEGIES
from ucika_optimiser.run import STRATEGIES, RunSettings
from ucika_optimiser.strategies.epsilon_front import EpsilonFrontSettings
from ucika_optimiser.strategies.pso import BOUNDARY_MODES, PSOSettings


def declare_optimiser_parameters(node) -> None:
    """Declares every parameter of the optimiser node on ``node``, each with its descriptor (range, meaning)."""
    pso = PSOSettings()
    p = node.declare_parameter
    p("model", "paper", descriptor(
        f"{' or '.join(PRESETS)}: the paper's model, the physical one (losses, motor-driven tail), or the planar one "
        "(physical, the body yaws; no tail-tip rule by default)", read_only=True))
    model = node.get_parameter("model").value
    preset = RunSettings.preset(model if model in PRESETS else "paper")
    p("objective", "", descriptor(f"{', '.join(OBJECTIVES)}; empty: {preset.objective} for this model"))
    p("direction", "", descriptor("maximise or minimise; empty: the objective's own (cost_of_transport and energy_per_metre are minimised)"))
    p(
        "strategy",
        "",
        descriptor(
            f"single-objective search: {', '.join(STRATEGIES)} (cma: population n_particles, generations n_iterations; "
            f"multistart: multi-start SQP, sized by the multistart_* parameters); empty: {preset.strategy} for this model"
        ),
    )
    p("n_particles", pso.n_particles, descriptor("pso/cma: swarm size (paper: 5)", 1, 100000, integer=True))
    p("n_iterations", pso.n_iterations, descriptor("pso/cma: iterations (paper: 40)", 1, 1000000, integer=True))
    multistart = preset.multistart
    p("multistart_screen_size", multistart.screen_size, descriptor("multistart: quasi-random designs screened first", 1, 100000, integer=True))
    p("multistart_max_starts", multistart.max_starts, descriptor("multistart: most local searches before rounding (fewer once two agree)", 1, 1000, integer=True))
    p("multistart_min_starts", multistart.min_starts, descriptor("multistart: fewest local searches before two that agree end the search", 1, 1000, integer=True))
    p("multistart_max_evaluations", multistart.max_evaluations, descriptor("multistart: the run's episode cap", 1, 10000000, integer=True))
    p("seed", pso.seed, descriptor("random seed; the same seed gives the same run", 0, 2**31 - 1, integer=True))
    p("topology", pso.topology, descriptor("gbest (the paper's) or lbest (ring)"))
    p("ring_radius", pso.ring_radius, descriptor("lbest: neighbours on each side", 1, 1000, integer=True))
    p("inertia_start", pso.inertia_start, descriptor("inertia weight at the first iteration", 0.0, 2.0))
    p("inertia_end", pso.inertia_end, descriptor("inertia weight at the last iteration (= start: constant)", 0.0, 2.0))
    p("cognitive", pso.cognitive, descriptor("c1 (paper: 1.49)", 0.0, 4.0))
    p("social", pso.social, descriptor("c2 (paper: 1.49)", 0.0, 4.0))
    p("velocity_clamp", pso.velocity_clamp, descriptor("largest step per iteration as a fraction of each range (0: none)", 0.0, 1.0))
    p("boundary", pso.boundary, descriptor(f"handling of the bounds: {', '.join(BOUNDARY_MODES)}"))
    bounds_note = "SI units; equal bounds fix a field; the paper's seven alone fix the gear ratio"
    p("lower_bounds", list(preset.lower), descriptor(f"search lower bounds ({', '.join(DESIGN_FIELDS)}), {bounds_note}"))
    p("upper_bounds", list(preset.upper), descriptor(f"search upper bounds ({', '.join(DESIGN_FIELDS)}), {bounds_note}"))
    p("duration_s", 30.0, descriptor("episode length [s]", 0.1, 3600.0))
    p("steady_start_s", 15.0, descriptor("start of the steady window [s]", 0.0, 3600.0))
    p("episode_mode", "window", descriptor(
        f"{' | '.join(EPISODE_MODES)}: an episode of duration_s from the launch, or the steady swim's periodic cycle solved for"
        " (duration_s the longest fallback march)"))
    p("require_steady", True, descriptor("only steady episodes count: steady by steady_start_s (window), a converged cycle (periodic)"))
    p("min_mean_speed_mps", preset.min_mean_speed_mps, descriptor("only episodes at least this fast count [m/s]", -10.0, 100.0))
    p("max_power_balance_error", preset.max_power_balance_error, descriptor("physical model: steady means thrust and drag power within this share", 0.0, 10.0))
    p("max_rms_current_ratio", preset.max_rms_current_ratio, descriptor("motor: RMS current within this share of the continuous rating", 0.0, 100.0))
    p("max_tracking_error_ratio", preset.max_tracking_error_ratio, descriptor("motor: RMS tracking error within this share of the amplitude", 0.0, 100.0))
    p(
        "max_tail_tip_excursion_body_lengths",
        preset.max_tail_tip_excursion_body_lengths,
        descriptor("fish-like amplitude limit: tail-tip peak-to-peak excursion [body lengths]; 0 = none", 0.0, 10.0),
    )
    p("max_turning_radius_m", 0.0, descriptor("planar model with a tail bias: only episodes turning within this radius count [m]; 0 = none", 0.0, 1000.0))
    for name in FLUID_COEFFICIENTS:
        low, high = MODEL_OPTION_BOUNDS[name]
        p(name, float(getattr(preset.model, name)), descriptor(f"the run's model: {OPTION_DESCRIPTIONS[name]}; default: the model's", low, high))
    low, high = MODEL_OPTION_BOUNDS["tail_bias_rad"]
    p("tail_bias_rad", 0.0, descriptor("planar model: the tail's bias theta0 [rad], theta2 = theta0 - A sin(2 pi f t); > 0 turns clockwise", low, high))
    for name, default, description, low, high in motor_parameter_declarations():
        p(name, default, descriptor(f"the run's motor: {description}", low, high))
    p(
        "objectives",
        Parameter.Type.STRING_ARRAY,
        descriptor(
            f"two or three of {', '.join(OBJECTIVES)}: a multi-objective run and its Pareto front "
            "(n_particles, n_iterations and seed size it; unset or empty: the single-objective run of objective)"
        ),
    )
    p("directions", Parameter.Type.STRING_ARRAY, descriptor("maximise or minimise per objective of objectives; unset: each one's own"))
    p(
        "front_strategy",
        "",
        descriptor(f"multi-objective search: {', '.join(FRONT_STRATEGIES)}; empty: epsilon for two objectives, mopso for three"),
    )
    p("front_interior_points", EpsilonFrontSettings().interior_points, descriptor("epsilon front: designs searched between its ends", 0, 1000, integer=True))
    p("archive_size", DEFAULT_MOPSO.archive_size, descriptor("multi-objective run: the most front designs kept", 1, 100000, integer=True))
    p("workers", Parameter.Type.STRING_ARRAY, descriptor("namespaces of simulator workers; unset: every RunEpisodeBatch service of the domain"))
    p("min_workers", 1, descriptor("start once this many workers are found (within worker_wait_s)", 1, 10000, integer=True))
    p("call_timeout_s", 30.0, descriptor("a worker call taking longer has failed [s]", 0.01, 3600.0))
    p("worker_wait_s", 10.0, descriptor("longest wait for any worker [s]", 0.0, 3600.0))
    p("quarantine_s", 30.0, descriptor("a failed worker gets no work for this long, then only once it answers a probe [s]", 0.0, 3600.0))
    p("probe_timeout_s", 5.0, descriptor("a quarantined worker's probe (an empty batch) must be answered within this [s]", 0.01, 3600.0))
    p("chunk_size", 0, descriptor("designs per call (0: the swarm split evenly over the workers)", 0, 100000, integer=True))
    p("max_attempts", 3, descriptor("workers a chunk may fail on before its episodes count as failed", 1, 100, integer=True))
    p("runs_root", "runs", descriptor("folder under which a new run folder is made"))
    p("run_folder", "", descriptor("run folder (empty: runs_root/<time>-<objective>-seed<seed>)"))
    p("resume", "", descriptor("run folder of a killed run to continue (its settings are used)"))
    p("flush_period_s", 1.0, descriptor("the bag is flushed to disk this often [s]", 0.01, 3600.0))
    p("progress_bar", True, descriptor("show a progress bar on the terminal"))
    p("record_best_trajectory", True, descriptor("simulate and log the best design's trajectory at the end"))
    p("trajectory_sample_period_s", 0.02, descriptor("sample period of the logged trajectory [s]", 0.001, 10.0))

