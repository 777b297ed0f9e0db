"""One design-optimisation run, free of ROS: settings, the PSO loop, resume.

The loop asks the swarm for designs, has them evaluated by any evaluator
(in-process, or simulator workers over ROS), turns the outcomes into
objective values and tells the swarm. Every finished episode and every
iteration is handed to callbacks (the optimiser node logs them to the run
bag). A killed run resumes by replaying: the swarm is re-created with the
same seed and fed the recorded outcomes, which reproduces it bit for bit,
and only the episodes that never finished are evaluated again.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from ucika_sim.physics.design import DEFAULT_GEAR_RATIO, DESIGN_BOUNDS, DESIGN_FIELDS, FixedConstants, design_error
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.fields import checked_number
from ucika_sim.physics.metrics import METRIC_NAMES, MOTOR_OBJECTIVES, OBJECTIVE_DIRECTIONS, OBJECTIVES, EpisodeStatus
from ucika_sim.physics.model_options import (
    GEAR_RATIOS, PAPER, PHYSICAL, PLANAR_MODEL, PRESETS, STAND_IN_MOTOR, ModelOptions, MotorParameters, nearest_gear_ratio,
)

from ucika_optimiser.strategies.cmaes import check_settings as check_cma_settings
from ucika_optimiser.strategies.multistart import MultiStartSettings
from ucika_optimiser.strategies.pso import ParticleSwarm, PSOSettings
from ucika_optimiser.rules import ConstraintViolation, design_key, episode_margins, known_margins, objective_value


DIRECTIONS = ("maximise", "minimise")
#: Search strategies of a single-objective run: the paper's PSO, CMA-ES (the ``cma`` package), or
#: multi-start SQP (ucika_optimiser.strategies.multistart, the physical model's default).
STRATEGIES = ("pso", "cma", "multistart")
GEAR = DESIGN_FIELDS.index("gear_ratio")
#: Search bounds of the paper's setup: the seven parameters, the gear ratio fixed (the paper has no motor).
PAPER_LOWER = tuple(DESIGN_BOUNDS[name][0] for name in DESIGN_FIELDS[:GEAR]) + (DEFAULT_GEAR_RATIO,)
PAPER_UPPER = tuple(DESIGN_BOUNDS[name][1] for name in DESIGN_FIELDS[:GEAR]) + (DEFAULT_GEAR_RATIO,)


@dataclass(frozen=True)
class RunSettings:
    """Everything that defines a run (and is stored in its bag and summary).

    objective: a key of ucika_sim.physics.metrics.OBJECTIVES.
    direction: "maximise" or "minimise"; empty: the objective's own
        (cost_of_transport and energy_per_metre are minimised, the others maximised).
    lower, upper: search bounds per design field (within DESIGN_BOUNDS); a
        field whose bounds are equal is fixed and not searched.
    require_steady: only episodes steady by the window start count (the
        paper: thrust and speed "must be calculated under steady state"); in
        the physical model also steady by the power balance: mean thrust power
        within ``max_power_balance_error`` of mean drag power.
    min_mean_speed_mps: only episodes at least this fast count; the default
        0.05 m/s is the launch speed, so a design must swim, not glide.
    model, motor: the model (ucika_sim.physics.model_options) and the tail's motor.
    max_rms_current_ratio: motor-driven tail: RMS current within this share of
        the continuous rating.
    max_tracking_error_ratio: motor-driven tail: RMS tracking error within this
        share of the commanded amplitude.
    max_tail_tip_excursion_body_lengths: the fish-like amplitude limit, the
        tail tip's peak-to-peak excursion 2 (l2 + 2 CC) sin A in body lengths
        (about 0.2 in swimming fish); 0 = none. A constraint of the search.
    max_turning_radius_m: the planar model with a tail bias: only episodes whose mean turning
        radius is within this count (a robot that turns within a radius); 0 = none.
    strategy: "pso" (the paper's), "cma" (CMA-ES, ucika_optimiser.strategies.cmaes:
        population n_particles, generations n_iterations, the seed of pso) or
        "multistart" (ucika_optimiser.strategies.multistart, settings ``multistart``, the
        seed of pso; the physical model's default).
    multistart: the multi-start search's settings (its seed and direction are
        taken from ``pso``).
    """

    objective: str = "eta_froude"
    pso: PSOSettings = PSOSettings()
    lower: tuple = PAPER_LOWER
    upper: tuple = PAPER_UPPER
    episode: EpisodeSettings = EpisodeSettings()
    require_steady: bool = True
    min_mean_speed_mps: float = 0.05
    direction: str = ""
    model: ModelOptions = PAPER
    motor: MotorParameters = STAND_IN_MOTOR
    max_power_balance_error: float = 0.02
    max_rms_current_ratio: float = 1.0
    max_tracking_error_ratio: float = 0.1
    max_tail_tip_excursion_body_lengths: float = 0.0
    max_turning_radius_m: float = 0.0
    strategy: str = "pso"
    multistart: MultiStartSettings = MultiStartSettings()

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy = {self.strategy!r} is invalid: choose one of {', '.join(STRATEGIES)}")
        if self.strategy == "cma":
            check_cma_settings(self.pso)
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective = {self.objective!r} is invalid: choose one of {', '.join(OBJECTIVES)}")
        direction = self.direction or OBJECTIVE_DIRECTIONS[self.objective]
        if direction not in DIRECTIONS:
            raise ValueError(f"direction = {self.direction!r} is invalid: choose maximise or minimise")
        object.__setattr__(self, "direction", direction)
        if self.pso.maximize != (direction == "maximise"):
            object.__setattr__(self, "pso", self.pso.replace(maximize=direction == "maximise"))
        if not isinstance(self.multistart, MultiStartSettings):
            raise ValueError(f"multistart must be a MultiStartSettings, got {type(self.multistart).__name__}")
        if self.multistart.maximize != self.pso.maximize or self.multistart.seed != self.pso.seed:
            object.__setattr__(self, "multistart", self.multistart.replace(maximize=self.pso.maximize, seed=self.pso.seed))
        if isinstance(self.model, str):
            if self.model not in PRESETS:
                raise ValueError(f"model = {self.model!r} is invalid: choose one of {', '.join(PRESETS)}")
            object.__setattr__(self, "model", PRESETS[self.model])
        if self.model.is_paper and self.objective in MOTOR_OBJECTIVES:
            raise ValueError(f"objective = {self.objective!r} needs the motor-driven tail: use the physical model")
        lower = np.asarray(self.lower, dtype=float)
        upper = np.asarray(self.upper, dtype=float)
        if lower.shape == (GEAR,):  # the paper's seven fields: the gear ratio stays fixed
            lower, upper = np.append(lower, DEFAULT_GEAR_RATIO), np.append(upper, DEFAULT_GEAR_RATIO)
        if lower.shape != (len(DESIGN_FIELDS),) or upper.shape != (len(DESIGN_FIELDS),):
            raise ValueError(f"lower and upper need {len(DESIGN_FIELDS)} values each ({', '.join(DESIGN_FIELDS)})")
        for name, low, high in zip(DESIGN_FIELDS, lower, upper):
            limit_low, limit_high = DESIGN_BOUNDS[name]
            if not (math.isfinite(low) and math.isfinite(high) and limit_low <= low <= high <= limit_high):
                raise ValueError(
                    f"bounds of {name} = [{low}, {high}] are invalid: need {limit_low:.6g} <= lower <= upper <= {limit_high:.6g}"
                )
        if not np.any(lower < upper):
            raise ValueError("lower and upper fix every design field: nothing to search")
        for name in ("min_mean_speed_mps", "max_power_balance_error", "max_rms_current_ratio", "max_tracking_error_ratio",
                     "max_tail_tip_excursion_body_lengths", "max_turning_radius_m"):
            checked_number(name, getattr(self, name), -math.inf if name == "min_mean_speed_mps" else 0.0)
        if self.max_turning_radius_m > 0 and not self.model.body_yaw:
            raise ValueError(f"max_turning_radius_m = {self.max_turning_radius_m!r} needs the planar model (its body turns)")
        object.__setattr__(self, "lower", tuple(float(v) for v in lower))
        object.__setattr__(self, "upper", tuple(float(v) for v in upper))

    @classmethod
    def physical(cls, **changes) -> "RunSettings":
        """The physical model's setup: motor-driven tail with losses, the paper's criterion (its
        eq. 20 efficiency, counted at the battery: eta_electrical) maximised by the multi-start
        search, the gear ratio searched over the catalogue, the fish-like amplitude limit on, and
        a speed floor of 0.3 body lengths/s (the low end of a robot fish's useful range: the cost
        of transport keeps falling as a robot with no fixed power draw slows down, so without a
        floor its optimum is a design that barely swims)."""
        defaults = dict(
            objective="eta_electrical",
            strategy="multistart",
            min_mean_speed_mps=0.3 * FixedConstants().body_length_m,
            lower=tuple(DESIGN_BOUNDS[name][0] for name in DESIGN_FIELDS),
            upper=tuple(DESIGN_BOUNDS[name][1] for name in DESIGN_FIELDS),
            model=PHYSICAL,
            max_tail_tip_excursion_body_lengths=0.2,
        )
        defaults.update(changes)
        return cls(**defaults)

    @classmethod
    def planar(cls, **changes) -> "RunSettings":
        """The planar model's setup: the physical one's, the body yawing, and no tail-tip rule: the
        recoil the yaw brings, not a rule, is what limits the tail (the limit stays an option)."""
        defaults = {"model": PLANAR_MODEL, "max_tail_tip_excursion_body_lengths": 0.0,
                    # Two basins at least (a wide body, a tall one with a short fin): two searches
                    # agreeing on the wide one ended 2 of 5 seeds there, 3.4% below the other;
                    # 8 starts still did; 16 bring all five to the tall one.
                    "multistart": MultiStartSettings(min_starts=16, max_starts=32)}
        return cls.physical(**(defaults | changes))

    @classmethod
    def preset(cls, model: str, **changes) -> "RunSettings":
        """The setup of a model of ucika_sim.physics.model_options.PRESETS by name (paper, physical, planar)."""
        builders = {"paper": cls, "physical": cls.physical, "planar": cls.planar}
        if model not in builders:
            raise ValueError(f"model = {model!r} is invalid: choose one of {', '.join(builders)}")
        return builders[model](**changes)

    @property
    def free(self) -> np.ndarray:
        """Boolean mask (8,) of the searched design fields."""
        return np.array(self.lower) < np.array(self.upper)

    def designs_from_positions(self, positions) -> np.ndarray:
        """Full designs (n, 8) from swarm positions (n, free fields): fixed fields filled in,
        the gear ratio rounded to the nearest catalogue ratio (the swarm moves in the
        continuous ratio; rounding at evaluation keeps its velocities, as in Laskari,
        Parsopoulos and Vrahatis, "Particle swarm optimization for integer programming", CEC 2002)."""
        designs = self.full_positions(positions)
        if self.free[GEAR]:
            designs[:, GEAR] = nearest_gear_ratio(designs[:, GEAR])
        return designs

    def full_positions(self, positions) -> np.ndarray:
        """Swarm positions (n, free fields) as (n, 8) rows with the fixed fields filled in (no rounding)."""
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        designs = np.tile(np.array(self.lower), (len(positions), 1))
        designs[:, self.free] = positions
        return designs

    def search_space(self):
        """What a search moves in: the free fields' bounds (lower, upper), each (f,); the catalogue of a
        free gear ratio ({its index among the free fields: the ratios}, else {}); and the rules known
        before simulating, positions (n, f) -> margins (n, k), >= 0 where kept."""
        free = self.free
        lower, upper = np.array(self.lower)[free], np.array(self.upper)[free]
        catalogue = {int(np.count_nonzero(free[:GEAR])): GEAR_RATIOS} if free[GEAR] else {}
        return lower, upper, catalogue, lambda positions: known_margins(self.full_positions(positions), self)

    @property
    def iterations_total(self) -> int:
        """Planned iterations; 0 for the multi-start search (it stops on convergence)."""
        return 0 if self.strategy == "multistart" else self.pso.n_iterations

    @property
    def episodes_total(self) -> int:
        """The run's episode budget (the multi-start search's cap; it usually stops before it)."""
        if self.strategy == "multistart":
            return self.multistart.max_evaluations
        return self.pso.n_particles * self.pso.n_iterations

    def to_dict(self) -> dict:
        return {
            "objective": self.objective,
            "direction": self.direction,
            "pso": dataclasses.asdict(self.pso),
            "lower": dict(zip(DESIGN_FIELDS, self.lower)),
            "upper": dict(zip(DESIGN_FIELDS, self.upper)),
            "episode": dataclasses.asdict(self.episode),
            "require_steady": self.require_steady,
            "min_mean_speed_mps": self.min_mean_speed_mps,
            "model": self.model.to_dict(),
            "motor": {key: (value if math.isfinite(value) else str(value)) for key, value in self.motor.to_dict().items()},
            "max_power_balance_error": self.max_power_balance_error,
            "max_rms_current_ratio": self.max_rms_current_ratio,
            "max_tracking_error_ratio": self.max_tracking_error_ratio,
            "max_tail_tip_excursion_body_lengths": self.max_tail_tip_excursion_body_lengths,
            "max_turning_radius_m": self.max_turning_radius_m,
            "strategy": self.strategy,
            "multistart": dataclasses.asdict(self.multistart),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "RunSettings":
        def bounds(side):
            return tuple(data[side].get(name, DEFAULT_GEAR_RATIO) for name in DESIGN_FIELDS)

        motor = {key: float(value) for key, value in data.get("motor", {}).items()}
        return cls(
            objective=data["objective"],
            direction=data.get("direction", ""),
            pso=PSOSettings(**data["pso"]),
            lower=bounds("lower"),
            upper=bounds("upper"),
            episode=EpisodeSettings(**data["episode"]),
            require_steady=data["require_steady"],
            min_mean_speed_mps=data["min_mean_speed_mps"],
            model=ModelOptions(**data.get("model", {})),
            motor=MotorParameters(**motor),
            max_power_balance_error=data.get("max_power_balance_error", 0.02),
            max_rms_current_ratio=data.get("max_rms_current_ratio", 1.0),
            max_tracking_error_ratio=data.get("max_tracking_error_ratio", 0.1),
            max_tail_tip_excursion_body_lengths=data.get("max_tail_tip_excursion_body_lengths", 0.0),
            max_turning_radius_m=data.get("max_turning_radius_m", 0.0),
            strategy=data.get("strategy", "pso"),
            multistart=MultiStartSettings(**data.get("multistart", {})),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


@dataclass
class EpisodeRecord:
    """One evaluated design: metrics by METRIC_NAMES, a status and a message."""

    design: np.ndarray  # (8,)
    metrics: dict
    status: int
    message: str = ""
    worker: str = ""
    #: The periodic mode's solve held its tolerances (always True in the window mode).
    periodic_converged: bool = True
    #: The periodic mode's solve fell back to time-marching (always False in the window mode).
    periodic_fallback: bool = False

    @property
    def ok(self) -> bool:
        return self.status == EpisodeStatus.OK

    @classmethod
    def failed(cls, design, status: EpisodeStatus, message: str, worker: str = "") -> "EpisodeRecord":
        return cls(np.asarray(design, dtype=float), {name: math.nan for name in METRIC_NAMES}, int(status), message, worker)


@dataclass
class IterationReport:
    """What the loop hands over after each iteration."""

    iteration: int  # 1-based count of finished iterations
    records: list  # EpisodeRecord per particle
    values: np.ndarray  # objective values told to the swarm
    snapshot: dict  # ParticleSwarm.snapshot()
    best_value: float
    best_design: Optional[np.ndarray]
    episodes_done: int
    reused: int  # episodes taken from a previous run's bag


@dataclass
class RunResult:
    settings: RunSettings
    best_design: Optional[np.ndarray]
    best_value: float
    best_record: Optional[EpisodeRecord]
    history: list
    episodes_evaluated: int
    episodes_reused: int
    failures: int
    records: list = field(repr=False, default_factory=list)
    stopped_early: str = ""  # why the run ended before its budget ('' if it did not)
    search: dict = field(default_factory=dict)  # what the strategy reports of its search (multistart: its local searches)


Evaluator = Callable[[np.ndarray], list]


class EvaluationStopped(RuntimeError):
    """An evaluator gives up (e.g. no worker left); ``partial`` has the finished records, None elsewhere."""

    def __init__(self, message, partial):
        super().__init__(message)
        self.partial = partial


class GenerationEvaluator:
    """Records of one generation's designs: those in ``recorded`` reused, the rest evaluated.

    Shared by the single- and multi-objective run loops. Counts what it
    evaluated, reused and what failed; when the evaluator stops
    (:class:`EvaluationStopped`) it reports the episodes that did finish,
    keeps the reason in ``stopped_early`` and returns None.
    """

    def __init__(self, evaluate, recorded: dict, on_episode=None):
        self.evaluate = evaluate
        self.recorded = recorded
        self.on_episode = on_episode
        self.evaluated = self.reused = self.failures = 0
        self.stopped_early = ""

    def _done(self, record, iteration: int, index: int) -> None:
        self.evaluated += 1
        if self.on_episode is not None:
            self.on_episode(record, iteration, index)

    def __call__(self, designs: np.ndarray, iteration: int):
        records = [self.recorded.get(design_key(row)) for row in designs]
        missing = [index for index, record in enumerate(records) if record is None]
        self.reused += len(designs) - len(missing)
        if missing:
            try:
                fresh = self.evaluate(designs[missing])
            except EvaluationStopped as stopped:
                # Keep what did finish (it is logged, so a resume reuses it), then stop.
                for index, record in zip(missing, stopped.partial):
                    if record is not None and self.on_episode is not None:
                        self._done(record, iteration, index)
                self.stopped_early = str(stopped)
                return None
            if len(fresh) != len(missing):
                raise RuntimeError(f"the evaluator returned {len(fresh)} outcomes for {len(missing)} designs")
            for index, record in zip(missing, fresh):
                records[index] = record
                self._done(record, iteration, index)
        self.failures += sum(1 for record in records if not record.ok and design_error(record.design) is None)
        return records


def run_optimisation(
    settings: RunSettings,
    evaluate: Evaluator,
    on_episode: Optional[Callable[[EpisodeRecord, int, int], None]] = None,
    on_iteration: Optional[Callable[[IterationReport], None]] = None,
    recorded: Optional[dict] = None,
    should_stop: Optional[Callable[[], bool]] = None,
) -> RunResult:
    """Run the search of ``settings.strategy`` to its end (or until ``should_stop()``), evaluating whole batches.

    Parameters
    ----------
    settings : RunSettings
    evaluate : callable
        Takes designs of shape (m, 8) and returns m EpisodeRecords in order;
        it must not raise for a bad design or a failed worker (failures are
        records); it may raise EvaluationStopped to end the run early.
    on_episode : callable(record, iteration, particle), optional
        Called for every newly evaluated episode (not for reused ones).
    on_iteration : callable(IterationReport), optional
    recorded : dict, optional
        design_key -> EpisodeRecord of a previous run of the same settings;
        those episodes are reused instead of evaluated.
    """
    recorded = recorded or {}
    constraint = ConstraintViolation(settings)
    swarm = make_strategy(settings, constraint)
    # The multi-start search places the gear ratio itself (relaxed, then at catalogue values).
    designs_of = settings.full_positions if settings.strategy == "multistart" else settings.designs_from_positions
    generation = GenerationEvaluator(evaluate, recorded, on_episode)
    all_records = []
    try:
        while not swarm.done and not (should_stop and should_stop()):
            swarm_positions = swarm.ask()
            records = generation(designs_of(swarm_positions), swarm.iteration)
            if records is None:
                break
            values = np.array([objective_value(record, settings) for record in records])
            constraint.learn(swarm_positions, records)
            if settings.strategy == "multistart":
                objective = np.array([record.metrics[OBJECTIVES[settings.objective]] if record.ok else math.nan for record in records])
                margins = np.array([episode_margins(record, settings) for record in records])
                swarm.tell(values, objective=objective, margins=margins)
            else:
                swarm.tell(values)
            all_records.extend(records)
            if on_iteration is not None:
                on_iteration(
                    IterationReport(
                        iteration=swarm.iteration,
                        records=records,
                        values=values,
                        snapshot=_full_snapshot(swarm.snapshot(), settings),
                        best_value=swarm.best_value,
                        best_design=designs_of(swarm.best_position)[0] if swarm.best_position is not None else None,
                        episodes_done=swarm.n_evaluations,
                        reused=generation.reused,
                    )
                )
    finally:
        swarm.close()
    by_key = {design_key(record.design): record for record in all_records}
    best = designs_of(swarm.best_position)[0] if swarm.best_position is not None else None
    return RunResult(
        settings=settings,
        best_design=best,
        best_value=swarm.best_value,
        best_record=by_key.get(design_key(best)) if best is not None else None,
        history=list(swarm.history),
        episodes_evaluated=generation.evaluated,
        episodes_reused=generation.reused,
        failures=generation.failures,
        records=all_records,
        stopped_early=generation.stopped_early,
        search=swarm.report(),
    )


def make_strategy(settings: RunSettings, constraint: Optional["ConstraintViolation"] = None):
    """The single-objective strategy of ``settings.strategy`` over the free design fields."""
    lower, upper, catalogue, known = settings.search_space()
    if settings.strategy == "cma":
        from ucika_optimiser.strategies.cmaes import CMAESStrategy

        return CMAESStrategy(lower, upper, settings.pso, constraint=constraint)
    if settings.strategy == "multistart":
        from ucika_optimiser.strategies.multistart import MultiStartSQP

        return MultiStartSQP(lower, upper, settings.multistart, catalogue=catalogue, known_margins=known)
    return ParticleSwarm(lower, upper, settings.pso, constraint=constraint)


def _full_snapshot(snapshot: dict, settings: RunSettings) -> dict:
    """A swarm snapshot with its positions as full (n, 8) design rows."""
    snapshot = dict(snapshot)
    for key in ("positions", "personal_best_positions"):
        snapshot[key] = settings.full_positions(snapshot[key])
    if snapshot.get("global_best_position") is not None:
        snapshot["global_best_position"] = settings.full_positions(snapshot["global_best_position"])[0]
    return snapshot


def in_process_evaluator(settings: RunSettings, steps_per_cycle: Optional[int] = None) -> Evaluator:
    """Evaluate designs with the batch evaluator in this process (no ROS), in ``settings.model``."""
    from ucika_sim.physics.batch import DEFAULT_STEPS_PER_CYCLE, evaluate_batch

    steps = steps_per_cycle or DEFAULT_STEPS_PER_CYCLE

    def evaluate(designs):
        batch = evaluate_batch(designs, settings.episode, steps_per_cycle=steps, options=settings.model, motor=settings.motor)
        return [
            EpisodeRecord(
                design=batch.designs[row].copy(),
                metrics={name: float(batch.values[row, k]) for k, name in enumerate(METRIC_NAMES)},
                status=int(batch.status[row]),
                message=batch.messages[row],
                worker="in-process",
                periodic_converged=bool(batch.periodic.converged[row]) if batch.periodic is not None else True,
                periodic_fallback=bool(batch.periodic.fallback[row]) if batch.periodic is not None else False,
            )
            for row in range(len(batch))
        ]

    return evaluate
