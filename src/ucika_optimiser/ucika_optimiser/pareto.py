"""A multi-objective design-optimisation run, free of ROS: speed against energy, its Pareto front.

The loop is the single-objective one (:func:`ucika_optimiser.run.run_optimisation`)
with the multi-objective swarm (:class:`ucika_optimiser.strategies.mopso.MultiObjectiveSwarm`)
in place of PSO: the same evaluator interface, the same eligibility rules
(an ineligible episode tells NaN for every objective) and constraint handling
(:class:`ucika_optimiser.run.ConstraintViolation`, so that Deb's rules lead a
swarm among designs the motor cannot drive towards ones it can), the same
gear-ratio rounding at evaluation, and the same resume: the swarm is
re-created with the seed and fed the recorded outcomes, which reproduces it
and its archive bit for bit, and only the episodes that never finished are
evaluated again.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from ucika_sim.physics.metrics import MOTOR_OBJECTIVES, OBJECTIVE_DIRECTIONS, OBJECTIVES

from ucika_optimiser.strategies.epsilon_front import EpsilonConstraintFront, EpsilonFrontSettings
from ucika_optimiser.strategies.mopso import MOPSOSettings, MultiObjectiveSwarm
from .rules import ConstraintViolation, design_key, episode_margins, ineligibility
from .run import DIRECTIONS, EpisodeRecord, Evaluator, GenerationEvaluator, RunSettings

#: Searches of a front: the epsilon-constraint method (ucika_optimiser.strategies.epsilon_front, the default for
#: two objectives) or the multi-objective swarm (ucika_optimiser.strategies.mopso, the only one for three).
FRONT_STRATEGIES = ("epsilon", "mopso")

#: Units of the objectives, for axes and tables.
OBJECTIVE_UNITS = {
    "speed": "m/s",
    "cost_of_transport": "-",
    "energy_per_metre": "J/m",
    "eta_electrical": "-",
    "eta_froude": "-",
    "eta_froude_no_regen": "-",
    "eta_paper": "N m/rad",
}
#: The swarm for a front of the fish: 20 particles x 25 iterations (500 episodes), half of them
#: anchors (five per objective searching it alone, mopso's "Anchors", starting with random
#: velocities), the random starts re-drawn until they keep the amplitude limit and span > chord
#: (seven in eight do not), steps onto designs that break either halved up to three times
#: (mopso's "Backtracking": one episode in seven went to such designs, which the swarm knows to
#: be ineligible before simulating), and an archive of 100 (which 500 episodes do not fill: the
#: front is every non-dominated eligible design found, so truncation never acts); in the last 10
#: iterations the anchors refine their ends (mopso's "End refinement": normal steps of 0.1 of the
#: range on half the variables around the archive's best in their objective).
#: benchmarks/bench_pareto_coverage.py, speed against cost of transport, against single-objective
#: PSO runs of half the budget each: see docs/optimiser.md ("The Pareto front") for what it covers.
DEFAULT_MOPSO = MOPSOSettings(
    n_particles=20, n_iterations=25, archive_size=100, anchor_share=0.5, init_attempts=100, backtracking=3,
    anchor_refinement=10, refinement_step=0.1, refinement_probability=0.5,
)


@dataclass(frozen=True)
class ParetoSettings:
    """Everything that defines a multi-objective run (stored in its bag and summary).

    run: the single-objective settings whose model, motor, episode, bounds and
        eligibility rules the run shares (its objective, direction and PSO
        settings are not used; the objective is set to the first one here).
    objectives: two or three keys of ucika_sim.physics.metrics.OBJECTIVES, distinct.
    directions: "maximise" or "minimise" per objective; empty: each objective's
        own (ucika_sim.physics.metrics.OBJECTIVE_DIRECTIONS: cost of transport
        minimised, the others maximised).
    mopso: the swarm's settings (size, iterations, seed, archive size, ...);
        its directions are set from ``directions``; its seed is the run's.
    strategy: "epsilon" or "mopso" (FRONT_STRATEGIES); empty: epsilon for two
        objectives, mopso for three.
    front: the epsilon-constraint search's settings (its multistart seed is
        the run's, mopso's).
    """

    run: RunSettings = RunSettings.physical()
    objectives: tuple = ("speed", "eta_electrical")
    directions: tuple = ()
    mopso: MOPSOSettings = DEFAULT_MOPSO
    strategy: str = ""
    front: EpsilonFrontSettings = EpsilonFrontSettings()

    def __post_init__(self):
        objectives = tuple(self.objectives)
        if not 2 <= len(objectives) <= 3:
            raise ValueError(f"objectives = {list(objectives)!r} is invalid: choose two or three")
        for name in objectives:
            if name not in OBJECTIVES:
                raise ValueError(f"objective {name!r} is invalid: choose from {', '.join(OBJECTIVES)}")
            if self.run.model.is_paper and name in MOTOR_OBJECTIVES:
                raise ValueError(f"objective {name!r} needs the motor-driven tail: use the physical model")
        if len(set(objectives)) != len(objectives):
            raise ValueError(f"objectives = {list(objectives)!r} is invalid: each may appear once")
        directions = tuple(self.directions) or tuple(OBJECTIVE_DIRECTIONS[name] for name in objectives)
        if len(directions) != len(objectives) or any(d not in DIRECTIONS for d in directions):
            raise ValueError(
                f"directions = {list(self.directions)!r} is invalid: one of maximise/minimise per objective ({len(objectives)})"
            )
        run = self.run
        if run.objective != objectives[0] or run.direction != directions[0]:
            run = dataclasses.replace(run, objective=objectives[0], direction=directions[0])
        object.__setattr__(self, "objectives", objectives)
        object.__setattr__(self, "directions", directions)
        object.__setattr__(self, "run", run)
        if self.mopso.directions != directions:
            object.__setattr__(self, "mopso", self.mopso.replace(directions=directions))
        strategy = self.strategy or ("epsilon" if len(objectives) == 2 else "mopso")
        if strategy not in FRONT_STRATEGIES:
            raise ValueError(f"strategy = {self.strategy!r} is invalid: choose one of {', '.join(FRONT_STRATEGIES)}")
        if strategy == "epsilon" and len(objectives) != 2:
            raise ValueError("strategy 'epsilon' takes two objectives: a front of three is the swarm's (strategy 'mopso')")
        object.__setattr__(self, "strategy", strategy)
        if not isinstance(self.front, EpsilonFrontSettings):
            raise ValueError(f"front must be an EpsilonFrontSettings, got {type(self.front).__name__}")
        if self.front.multistart.seed != self.mopso.seed:
            object.__setattr__(self, "front", self.front.replace(multistart=self.front.multistart.replace(seed=self.mopso.seed)))

    @property
    def iterations_total(self) -> int:
        """Planned iterations; 0 for the epsilon-constraint search (it stops on convergence)."""
        return 0 if self.strategy == "epsilon" else self.mopso.n_iterations

    @property
    def episodes_total(self) -> int:
        """The run's episode budget (the epsilon-constraint search's cap; it usually stops well before it)."""
        if self.strategy == "epsilon":
            return 2 * self.front.multistart.max_evaluations + self.front.interior_points * self.front.search_evaluations
        return self.mopso.n_particles * self.mopso.n_iterations

    @property
    def signs(self) -> np.ndarray:
        """+1 for a maximised objective, -1 for a minimised one (sign * value: larger is better)."""
        return np.array([1.0 if d == "maximise" else -1.0 for d in self.directions])

    def to_dict(self) -> dict:
        mopso = dataclasses.asdict(self.mopso)
        mopso["directions"] = list(self.directions)
        return {"objectives": list(self.objectives), "directions": list(self.directions), "mopso": mopso, "run": self.run.to_dict(),
                "strategy": self.strategy, "front": self.front.to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> "ParetoSettings":
        mopso = dict(data["mopso"])
        for key in ("directions", "inertia", "cognitive", "social"):
            mopso[key] = tuple(mopso[key])
        if isinstance(mopso.get("epsilon"), list):
            mopso["epsilon"] = tuple(mopso["epsilon"])
        return cls(
            run=RunSettings.from_dict(data["run"]),
            objectives=tuple(data["objectives"]),
            directions=tuple(data["directions"]),
            mopso=MOPSOSettings(**mopso),
            # A run recorded before the epsilon-constraint search was the swarm's.
            strategy=data.get("strategy", "mopso"),
            front=EpsilonFrontSettings.from_dict(data["front"]) if "front" in data else EpsilonFrontSettings(),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


def is_pareto_settings(data: dict) -> bool:
    """Whether a settings.json dictionary describes a multi-objective run."""
    return "objectives" in data


def objective_values(record: EpisodeRecord, settings: ParetoSettings) -> np.ndarray:
    """The values the swarm sees, shape (M,): the objectives, NaN everywhere when the episode does not count."""
    if ineligibility(record, settings.run):
        return np.full(len(settings.objectives), math.nan)
    return np.array([float(record.metrics[OBJECTIVES[name]]) for name in settings.objectives])


@dataclass
class ParetoIterationReport:
    """What the loop hands over after each iteration."""

    iteration: int  # 1-based count of finished iterations
    records: list  # EpisodeRecord per particle
    values: np.ndarray  # (n, M) objective values told to the swarm
    front_designs: np.ndarray  # (a, 8) the archive as evaluated designs (gear ratio rounded)
    front_values: np.ndarray  # (a, M) their objectives, in the user's sense
    episodes_done: int
    reused: int  # episodes taken from a previous run's bag


@dataclass
class ParetoResult:
    settings: ParetoSettings
    front_designs: np.ndarray  # (a, 8)
    front_values: np.ndarray  # (a, M)
    front_records: list  # EpisodeRecord per front row
    archive_positions: np.ndarray  # (a, free fields), the swarm's own (continuous gear ratio)
    history: list  # per iteration: {"iteration", "front_size", "best": {objective: value}}
    episodes_evaluated: int
    episodes_reused: int
    failures: int
    records: list = field(repr=False, default_factory=list)
    stopped_early: str = ""
    search: dict = field(default_factory=dict)  # what the front's search reports (epsilon: its ends' and levels' searches)


def run_pareto(
    settings: ParetoSettings,
    evaluate: Evaluator,
    on_episode: Optional[Callable[[EpisodeRecord, int, int], None]] = None,
    on_iteration: Optional[Callable[[ParetoIterationReport], None]] = None,
    recorded: Optional[dict] = None,
    should_stop: Optional[Callable[[], bool]] = None,
) -> ParetoResult:
    """Run the multi-objective swarm to the end (or until ``should_stop()``), evaluating whole swarms.

    The arguments are those of :func:`ucika_optimiser.run.run_optimisation`:
    ``evaluate`` takes designs (m, 8) and returns m EpisodeRecords (it may
    raise EvaluationStopped), ``recorded`` maps design_key to the
    EpisodeRecords of a previous run of the same settings, which are reused.
    """
    recorded = recorded or {}
    run = settings.run
    constraint = ConstraintViolation(run)
    swarm = make_front_strategy(settings, constraint)
    epsilon = settings.strategy == "epsilon"
    # The epsilon-constraint search places the gear ratio itself (relaxed, then at catalogue values).
    designs_of = run.full_positions if epsilon else run.designs_from_positions
    generation = GenerationEvaluator(evaluate, recorded, on_episode)
    all_records = []
    by_key = {}
    history = []
    while not swarm.done and not (should_stop and should_stop()):
        swarm_positions = swarm.ask()
        records = generation(designs_of(swarm_positions), swarm.iteration)
        if records is None:
            break
        values = np.array([objective_values(record, settings) for record in records])
        constraint.learn(swarm_positions, records)
        if epsilon:
            objectives = np.array([
                [record.metrics[OBJECTIVES[name]] if record.ok else math.nan for name in settings.objectives] for record in records
            ])
            swarm.tell(values, objectives=objectives, margins=np.array([episode_margins(record, run) for record in records]))
        else:
            swarm.tell(values)
        all_records.extend(records)
        by_key.update((design_key(record.design), record) for record in records)
        _, front_designs, front_values = _sorted_front(swarm, run)
        history.append(
            {
                "iteration": swarm.iteration,
                "front_size": int(len(front_values)),
                "best": {
                    name: (float(np.max(sign * front_values[:, k]) * sign) if len(front_values) else None)
                    for k, (name, sign) in enumerate(zip(settings.objectives, settings.signs))
                },
            }
        )
        if on_iteration is not None:
            on_iteration(
                ParetoIterationReport(
                    iteration=swarm.iteration,
                    records=records,
                    values=values,
                    front_designs=front_designs,
                    front_values=front_values,
                    episodes_done=swarm.n_evaluations,
                    reused=generation.reused,
                )
            )
    swarm.close()
    archive, front_designs, front_values = _sorted_front(swarm, run)
    return ParetoResult(
        settings=settings,
        front_designs=front_designs,
        front_values=front_values,
        front_records=[by_key[design_key(row)] for row in front_designs],
        archive_positions=archive,
        history=history,
        episodes_evaluated=generation.evaluated,
        episodes_reused=generation.reused,
        failures=generation.failures,
        records=all_records,
        stopped_early=generation.stopped_early,
        search=swarm.report(),
    )


def make_front_strategy(settings: ParetoSettings, constraint: Optional[ConstraintViolation] = None):
    """The front's search of ``settings.strategy`` over the free design fields."""
    lower, upper, catalogue, known = settings.run.search_space()
    if settings.strategy == "epsilon":
        return EpsilonConstraintFront(lower, upper, settings.front, settings.signs, catalogue=catalogue, known_margins=known)
    return MultiObjectiveSwarm(lower, upper, settings.mopso, constraint=constraint)


def _sorted_front(swarm: MultiObjectiveSwarm, run: RunSettings):
    """The archive as (swarm positions, evaluated designs (gear ratio rounded), objective values), sorted by the first objective."""
    positions, values = swarm.archive_positions, swarm.archive_objectives
    if not len(positions):
        return positions, np.empty((0, len(run.lower))), values
    order = np.argsort(values[:, 0], kind="stable")
    return positions[order], run.designs_from_positions(positions[order]), values[order]


def normalised_losses(values, directions) -> np.ndarray:
    """Objectives (a, M) as losses in [0, 1] over the front: 0 at the front's best value of each, 1 at its worst."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    signs = np.array([1.0 if d == "maximise" else -1.0 for d in directions])
    gains = values * signs
    best, worst = gains.max(axis=0), gains.min(axis=0)
    spread = np.where(best > worst, best - worst, 1.0)
    return (best - gains) / spread


def knee_index(values, directions) -> int:
    """The knee of a front (a, M): the design closest to the ideal point (every objective at the
    front's best) once each objective is scaled to [0, 1] over the front, i.e. the best compromise
    that no objective's units can tilt."""
    losses = normalised_losses(values, directions)
    return int(np.argmin(np.sqrt(np.sum(losses**2, axis=1))))


def representative_indices(values, directions, count: int = 5) -> list:
    """Rows of a front (a, M) that span it: the two ends in the first objective, the knee,
    and the rest evenly spaced in the first objective's order; sorted by the first objective."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    order = list(np.argsort(values[:, 0], kind="stable"))
    if len(order) <= count:
        return order
    positions = sorted({int(round(p)) for p in np.linspace(0, len(order) - 1, count)})
    knee_position = order.index(knee_index(values, directions))
    if knee_position not in positions:
        # the knee replaces the nearest inner pick, the ends stay
        inner = positions[1:-1]
        nearest = min(inner, key=lambda p: abs(p - knee_position))
        positions[positions.index(nearest)] = knee_position
    return [order[p] for p in sorted(positions)]


def covers(front_values, point, directions, tolerance: float = 0.0) -> bool:
    """Whether some row of a front (a, M) is at least as good as ``point`` (M,) in every objective,
    each allowed to fall short by ``tolerance`` of the point's magnitude (0.01: within 1%)."""
    front_values = np.atleast_2d(np.asarray(front_values, dtype=float))
    point = np.asarray(point, dtype=float)
    signs = np.array([1.0 if d == "maximise" else -1.0 for d in directions])
    slack = tolerance * np.abs(point)
    return bool(np.any(np.all(front_values * signs >= point * signs - slack, axis=1)))
