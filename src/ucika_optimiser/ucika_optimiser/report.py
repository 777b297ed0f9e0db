"""The run folder's summary (JSON and Markdown) and plots, free of ROS.

Trajectories are any objects with the arrays of ucika_msgs/EpisodeTrajectory
(time_s, x_m, y_m, vx_mps, tail_angle_rad, fin_force_x_n, ...).
"""

from __future__ import annotations

import json
import math
import pathlib

from typing import Optional

import numpy as np
from ucika_sim.physics.design import DESIGN_FIELDS, PAPER_SYMBOLS
from ucika_sim.physics.metrics import METRIC_NAMES, OBJECTIVES, PLANAR_METRIC_NAMES

from .rules import binding_limit, binding_limits
from .run import GEAR, EpisodeRecord, RunResult


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _clean(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(item) for item in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def _design_dict(design) -> dict:
    return dict(zip(DESIGN_FIELDS, np.asarray(design, dtype=float).tolist())) if design is not None else None


def _write_summary(folder, result, table1: EpisodeRecord, run_settings, seed: int, own: dict, extra: dict, markdown) -> dict:
    """summary.json and summary.md of either kind of run: what both record (Table 1, history, counts,
    settings, ``extra``) and the kind's ``own`` entries; ``markdown(summary)`` writes the Markdown."""
    summary = {
        "model": run_settings.model.family,
        **own,
        "table1_design": _design_dict(table1.design),
        "table1_metrics": table1.metrics,
        "history": result.history,
        "episodes_evaluated": result.episodes_evaluated,
        "episodes_reused": result.episodes_reused,
        "failed_episodes": result.failures,
        "periodic_solve": periodic_solve(result.records, run_settings),
        "seed": seed,
        "settings": run_settings.to_dict(),
        **extra,
    }
    summary = _clean(summary)
    folder = pathlib.Path(folder)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (folder / "summary.md").write_text(markdown(summary))
    return summary


def write_summary(folder, result: RunResult, table1: EpisodeRecord, table1_value: float, extra: dict) -> dict:
    """summary.json and summary.md: best design and metrics beside Table 1's, every setting."""
    best = result.best_record
    settings = result.settings
    own = {
        "objective": settings.objective,
        "direction": settings.direction,
        "optimised_metric": OBJECTIVES[settings.objective],
        "best_binding_limit": binding_limit(best, settings) if best is not None else None,
        "best_binding_limits": binding_limits(best, settings) if best is not None else [],
        "reproducibility": reproducibility(result.search, settings.strategy),
        "table1_binding_limit": binding_limit(table1, settings) if table1.ok else None,
        "best_value": result.best_value if result.best_design is not None else None,
        "best_design": _design_dict(result.best_design),
        "best_metrics": best.metrics if best is not None else None,
        "table1_value": table1_value,
    }
    return _write_summary(folder, result, table1, settings, settings.pso.seed, own, extra, summary_markdown)


def periodic_solve(records, run_settings) -> Optional[dict]:
    """How the periodic mode found the run's swims: episodes, fallbacks to time-marching and cycles that did
    not converge (None in the window mode)."""
    if run_settings.episode.episode_mode != "periodic":
        return None
    ran = [record for record in records if record.ok]
    return {
        "episodes": len(ran),
        "fallbacks": sum(record.periodic_fallback for record in ran),
        "not_converged": sum(not record.periodic_converged for record in ran),
    }


def _mode_line(summary: dict) -> list:
    solve = summary.get("periodic_solve")
    if not solve:
        return ["Episodes: the 30 s window from the launch (episode_mode window).", ""]
    return [f"Episodes: each design's steady cycle solved for (episode_mode periodic): {solve['episodes']} swims, "
            f"{solve['fallbacks']} fell back to time-marching, {solve['not_converged']} did not converge.", ""]


def reproducibility(search: dict, strategy: str) -> Optional[dict]:
    """How sure the multi-start answer is: local searches run, how many ended within the agreement share of
    the best, and the gear ratio the relaxed (continuous-ratio) optimum wants. None for other strategies."""
    if strategy != "multistart" or not search:
        return None
    searches = search["searches"]
    return {
        "stop_reason": search["stop_reason"],
        "local_searches": len(searches),
        "final_searches": search["final_searches"],
        "agreeing_searches": search["agreeing_searches"],
        "relaxed_searches_agreeing": search.get("relaxed_agreeing", 0),
        "relaxed_best_value": search["relaxed_best_value"],
        "relaxed_gear_ratio": None if search["relaxed_best"] is None or len(search["relaxed_best"]) <= GEAR else search["relaxed_best"][GEAR],
    }


def _search_line(summary: dict) -> str:
    settings = summary["settings"]
    if settings.get("strategy") == "multistart":
        found = summary.get("reproducibility") or {}
        return (f"multi-start SQP, seed {summary['seed']}: {found.get('local_searches', 0)} local searches, "
                f"{found.get('relaxed_searches_agreeing', 0)} of them agreeing within 1% on the relaxed optimum; stopped: {found.get('stop_reason', 'n/a')}")
    return (f"seed {summary['seed']}, {settings['pso']['n_particles']} particles x "
            f"{settings['pso']['n_iterations']} iterations, {settings.get('strategy', 'pso')}, {settings['pso']['topology']}")


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.6g}"


def summary_markdown(summary: dict) -> str:
    verb = "Minimised" if summary["direction"] == "minimise" else "Maximised"
    lines = [
        f"# Optimisation run: {summary['objective']} ({summary['model']} model)",
        "",
        f"{verb} {summary['optimised_metric']} over {summary['episodes_evaluated'] + summary['episodes_reused']} episodes "
        f"({_search_line(summary)}).",
        f"Best {summary['objective']}: {_fmt(summary['best_value'])} (Table 1: {_fmt(summary['table1_value'])}).",
        "",
        *_mode_line(summary),
        "Limits that hold the optimum where it is:",
        "",
        *([f"- {line}" for line in summary.get("best_binding_limits") or []] or ["- none: the optimum is interior"]),
        "",
        *headline(summary),
        "| parameter | best | Table 1 |",
        "|---|---|---|",
    ]
    best_design = summary["best_design"] or {}
    for name in DESIGN_FIELDS:
        lines.append(f"| {PAPER_SYMBOLS[name]} `{name}` | {_fmt(best_design.get(name))} | {_fmt(summary['table1_design'][name])} |")
    lines += ["", "| metric | best | Table 1 |", "|---|---|---|"]
    best_metrics = summary["best_metrics"] or {}
    planar = summary.get("model") == "planar"
    for name in METRIC_NAMES if planar else METRIC_NAMES[: -len(PLANAR_METRIC_NAMES)]:
        lines.append(f"| {name} | {_fmt(best_metrics.get(name))} | {_fmt(summary['table1_metrics'].get(name))} |")
    lines += ["", "Settings:", "", "```json", json.dumps(summary["settings"], indent=2), "```", ""]
    return "\n".join(lines)


#: The designer's view of a design: (label, metric, unit, scale).
HEADLINE = (
    ("speed", "mean_speed", "m/s", 1.0),
    ("speed", "speed_body_lengths", "body lengths/s", 1.0),
    ("Strouhal number at point 2", "strouhal", "", 1.0),
    ("Strouhal number at the trailing edge", "strouhal_trailing_edge", "", 1.0),
    ("electrical power", "mean_electrical_power", "W", 1.0),
    ("electrical efficiency", "eta_electrical", "%", 100.0),
    ("Froude efficiency, no regeneration", "eta_froude_no_regen", "%", 100.0),
    ("cost of transport", "cost_of_transport", "", 1.0),
    ("cost of transport", "cost_of_transport_j_per_kg_m", "J/(kg m)", 1.0),
    ("energy per metre", "energy_per_metre", "J/m", 1.0),
    ("tracking error", "tracking_error_ratio", "% of the amplitude", 100.0),
    ("RMS current", "rms_current_ratio", "% of the continuous rating", 100.0),
)
#: The planar model's lines of the designer's view.
PLANAR_HEADLINE = (
    ("yaw amplitude", "yaw_amplitude", "deg", 180.0 / math.pi),
    ("head's lateral excursion, peak to peak", "head_excursion", "mm", 1000.0),
    ("tail tip's excursion in the water, peak to peak", "tail_tip_excursion_body_lengths", "body lengths", 1.0),
    ("turn rate", "turn_rate", "deg/s", 180.0 / math.pi),
    ("turning radius", "turning_radius", "m", 1.0),
)


def _gear(design) -> str:
    return "n/a" if not design else f"{design['gear_ratio']:g}:1"


def headline(summary: dict) -> list:
    """Markdown lines: the best design and Table 1 as a robot designer reads them."""
    best = summary["best_metrics"] or {}
    table1 = summary["table1_metrics"] or {}
    lines = ["| | best | Table 1 |", "|---|---|---|"]
    for label, name, unit, scale in HEADLINE + (PLANAR_HEADLINE if summary.get("model") == "planar" else ()):
        def cell(metrics):
            value = metrics.get(name)
            return "n/a" if value is None else f"{value * scale:.4g}"

        lines.append(f"| {label}{f' [{unit}]' if unit else ''} | {cell(best)} | {cell(table1)} |")
    lines.append(f"| gear ratio | {_gear(summary['best_design'])} | {_gear(summary['table1_design'])} |")
    lines.append(f"| binding limit | {summary.get('best_binding_limit') or 'n/a'} | {summary.get('table1_binding_limit') or 'n/a'} |")
    return lines + [""]


def plot_convergence(path, history, episode_values, table1_value, objective: str) -> None:
    """Best-so-far per iteration over every episode's objective value, with Table 1's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axis = plt.subplots(figsize=(7, 4))
    iterations = np.arange(1, len(history) + 1)
    for iteration, values in enumerate(episode_values, start=1):
        values = np.asarray(values, dtype=float)
        axis.scatter(np.full(len(values), iteration), values, s=8, color="tab:grey", alpha=0.5, label="episodes" if iteration == 1 else None)
    axis.plot(iterations, history, color="tab:blue", linewidth=2, label="best so far")
    if table1_value is not None and math.isfinite(table1_value):
        axis.axhline(table1_value, color="tab:red", linestyle="--", label="Table 1")
    axis.set_xlabel("iteration")
    axis.set_ylabel(objective)
    axis.set_title(f"PSO convergence ({objective})")
    axis.grid(alpha=0.3)
    axis.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trajectories(path, best, table1) -> None:
    """x, y, speed, tail angle and thrust against time, best design beside Table 1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7, 8))
    for trajectory, label, color in ((best, "best design", "tab:blue"), (table1, "Table 1", "tab:red")):
        if trajectory is None or len(trajectory.time_s) == 0:
            continue
        t = np.asarray(trajectory.time_s)
        axes[0].plot(t, trajectory.x_m, color=color, label=label)
        axes[1].plot(t, np.asarray(trajectory.y_m) * 1000, color=color)
        axes[2].plot(t, trajectory.vx_mps, color=color, linewidth=0.8)
        axes[3].plot(t, trajectory.tail_angle_rad, color=color, linewidth=0.8)
    for axis, label in zip(axes, ("x1 [m]", "y1 [mm]", "dx1 [m/s]", "theta2 [rad]")):
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_title("Best design against Table 1")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# -- the Pareto front of a multi-objective run ------------------------------

#: Axis and column labels of the objectives.
OBJECTIVE_LABELS = {
    "speed": "mean speed [m/s]",
    "cost_of_transport": "cost of transport [-]",
    "energy_per_metre": "energy per metre [J/m]",
    "eta_electrical": "electrical efficiency [-]",
    "eta_froude": "Froude efficiency [-]",
    "eta_froude_no_regen": "Froude efficiency, no regeneration [-]",
    "eta_paper": "eta_paper [N m/rad]",
}
#: Columns of the representative-designs table: (header, metric, scale, format).
FRONT_TABLE_METRICS = (
    ("speed [m/s]", "mean_speed", 1.0, ".3f"),
    ("speed [body lengths/s]", "speed_body_lengths", 1.0, ".2f"),
    ("COT [-]", "cost_of_transport", 1.0, ".3f"),
    ("electrical power [W]", "mean_electrical_power", 1.0, ".3g"),
    ("eta_electrical [%]", "eta_electrical", 100.0, ".2f"),
    ("Strouhal (trailing edge)", "strouhal_trailing_edge", 1.0, ".3f"),
)


def _objective_label(name: str, direction: str) -> str:
    return f"{OBJECTIVE_LABELS.get(name, name)} ({'max' if direction == 'maximise' else 'min'}imised)"


def write_front_csv(path, result) -> None:
    """front.csv: one row per front design (sorted by the first objective): the objectives, the knee flag,
    the design and every metric, in SI units."""
    import csv

    from .pareto import knee_index

    settings = result.settings
    knee = knee_index(result.front_values, settings.directions) if len(result.front_values) else -1
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["index", *settings.objectives, "knee", *DESIGN_FIELDS, *METRIC_NAMES])
        for row, (values, design, record) in enumerate(zip(result.front_values, result.front_designs, result.front_records)):
            writer.writerow(
                [row, *(repr(float(v)) for v in values), int(row == knee), *(repr(float(v)) for v in design),
                 *(repr(float(record.metrics[name])) for name in METRIC_NAMES)]
            )


def write_pareto_summary(folder, result, table1: EpisodeRecord, table1_values, extra: dict) -> dict:
    """summary.json and summary.md of a multi-objective run: the front, its knee, five representative designs.

    ``best_design`` and ``best_metrics`` are the knee's, so that ucika-replay swims it; ``settings`` are the
    shared run settings (model, motor, episode), ``pareto_settings`` the whole multi-objective settings.
    """
    from .pareto import knee_index, representative_indices

    settings = result.settings
    front = [
        {"design": _design_dict(design), "objectives": dict(zip(settings.objectives, values.tolist())), "metrics": record.metrics,
         "binding_limit": binding_limit(record, settings.run)}
        for design, values, record in zip(result.front_designs, result.front_values, result.front_records)
    ]
    knee = knee_index(result.front_values, settings.directions) if front else None
    representatives = representative_indices(result.front_values, settings.directions) if front else []
    own = {
        "kind": "pareto",
        "objectives": list(settings.objectives),
        "directions": list(settings.directions),
        "front_size": len(front),
        "front": front,
        "front_ranges": {
            name: ([float(result.front_values[:, k].min()), float(result.front_values[:, k].max())] if front else None)
            for k, name in enumerate(settings.objectives)
        },
        "knee_index": knee,
        "representative_indices": representatives,
        "best_design": front[knee]["design"] if front else None,
        "best_metrics": front[knee]["metrics"] if front else None,
        "best_binding_limit": front[knee]["binding_limit"] if front else None,
        "table1_objectives": dict(zip(settings.objectives, np.asarray(table1_values, dtype=float).tolist())),
        "pareto_settings": settings.to_dict(),
    }
    return _write_summary(folder, result, table1, settings.run, settings.mopso.seed, own, extra, pareto_markdown)


def pareto_markdown(summary: dict) -> str:
    objectives, directions = summary["objectives"], summary["directions"]
    mopso = summary["pareto_settings"]["mopso"]
    goals = " against ".join(f"{name} ({direction[:3]}imised)" for name, direction in zip(objectives, directions))
    lines = [
        f"# Pareto front: {goals} ({summary['model']} model)",
        "",
        f"Multi-objective swarm (OMOPSO-style, archive of at most {mopso['archive_size']}) over "
        f"{summary['episodes_evaluated'] + summary['episodes_reused']} episodes (seed {summary['seed']}, "
        f"{mopso['n_particles']} particles x {mopso['n_iterations']} iterations), the eligibility rules and "
        f"constraints of the single-objective run.",
        "",
        *_mode_line(summary),
    ]
    if not summary["front"]:
        return "\n".join(lines + ["No eligible design was found: the front is empty.", ""])
    lines.append(f"{summary['front_size']} non-dominated designs; over the front:")
    lines.append("")
    for name in objectives:
        low, high = summary["front_ranges"][name]
        lines.append(f"- {OBJECTIVE_LABELS.get(name, name)}: {low:.4g} to {high:.4g}")
    table1 = summary["table1_objectives"]
    lines += [
        "- Table 1 in the same model: " + ", ".join(f"{name} {_fmt(table1.get(name))}" for name in objectives),
        "",
        "The knee (marked) is the design closest to the ideal point once each objective is scaled to [0, 1] over "
        "the front: the best compromise independent of the objectives' units.",
        "",
        "Five designs across the front, sorted by the first objective:",
        "",
    ]
    symbols = [PAPER_SYMBOLS[name] for name in DESIGN_FIELDS]
    header = ["#", *(label for label, *_ in FRONT_TABLE_METRICS), *symbols, "binding limit"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def row(label, design, metrics, limit):
        cells = [label]
        for _, name, scale, form in FRONT_TABLE_METRICS:
            value = metrics.get(name)
            cells.append("n/a" if value is None else format(value * scale, form))
        cells += [f"{design[name]:.4g}" for name in DESIGN_FIELDS]
        return "| " + " | ".join(cells + [limit or "n/a"]) + " |"

    for index in summary["representative_indices"]:
        point = summary["front"][index]
        label = f"{index}" + (" (knee)" if index == summary["knee_index"] else "")
        lines.append(row(label, point["design"], point["metrics"], point["binding_limit"]))
    lines.append(row("Table 1", summary["table1_design"], summary["table1_metrics"] or {}, ""))
    lines += [
        "",
        "Units: A [rad], f [Hz], lengths [m], gear ratio [-]. The whole front is in front.csv, the picture in front.png.",
        "",
        "Settings:",
        "",
        "```json",
        json.dumps(summary["pareto_settings"], indent=2),
        "```",
        "",
    ]
    return "\n".join(lines)


def plot_front(path, result, episode_values, table1_values) -> None:
    """The front over every eligible episode, with Table 1 and the knee marked; axes in the objectives' units.

    episode_values: (k, M) objective values of the episodes (NaN rows for ineligible ones).
    Three objectives: the first two on the axes, the third as colour.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .pareto import knee_index

    settings = result.settings
    names, directions = settings.objectives, settings.directions
    front = np.asarray(result.front_values, dtype=float)
    episodes = np.atleast_2d(np.asarray(episode_values, dtype=float)) if len(episode_values) else np.empty((0, len(names)))
    episodes = episodes[np.all(np.isfinite(episodes), axis=1)]
    table1_values = np.asarray(table1_values, dtype=float)
    fig, axis = plt.subplots(figsize=(7, 5))
    axis.scatter(episodes[:, 0], episodes[:, 1], s=8, color="tab:grey", alpha=0.4, label="eligible episodes")
    if len(front):
        colour = dict(c=front[:, 2], cmap="viridis") if len(names) == 3 else dict(color="tab:blue")
        points = axis.scatter(front[:, 0], front[:, 1], s=28, zorder=3, label=f"Pareto front ({len(front)})", **colour)
        if len(names) == 2:
            order = np.argsort(front[:, 0])
            axis.plot(front[order, 0], front[order, 1], color="tab:blue", linewidth=1, zorder=2)
        else:
            fig.colorbar(points, ax=axis, label=_objective_label(names[2], directions[2]))
        knee = front[knee_index(front, directions)]
        axis.scatter([knee[0]], [knee[1]], s=160, facecolors="none", edgecolors="tab:orange", linewidths=2, zorder=4, label="knee")
    if np.all(np.isfinite(table1_values[:2])):
        axis.scatter([table1_values[0]], [table1_values[1]], marker="*", s=160, color="tab:red", zorder=4, label="Table 1")
    axis.set_xlabel(_objective_label(names[0], directions[0]))
    axis.set_ylabel(_objective_label(names[1], directions[1]))
    short = [OBJECTIVE_LABELS.get(name, name).split(" [")[0] for name in names]
    axis.set_title(f"Pareto front: {short[0]} against {short[1]}" + (f", colour: {short[2]}" if len(names) == 3 else ""))
    axis.grid(alpha=0.3)
    axis.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
