"""The parameter tables of docs/ros_interfaces.md, written from the nodes' own declarations.

Each node declares its parameters in one function (``declare_simulator_parameters``,
``declare_optimiser_parameters``); this module calls it on a stand-in that records every
declaration (name, default, descriptor) instead of a node, so the tables are the code's and
need no ROS context. conf.py writes them into docs/_generated/ at every build.
"""

from __future__ import annotations

import math
import pathlib
from types import SimpleNamespace


class _Recorder:
    """Takes the calls a declaring function makes on a node and keeps each declaration."""

    def __init__(self, overrides=None):
        self.declared = []
        self._values = dict(overrides or {})

    def declare_parameter(self, name, default, descriptor):
        self.declared.append((name, default, descriptor))
        self._values.setdefault(name, default)

    declare = declare_parameter  # StrictParameters.declare

    def get_parameter(self, name):
        return SimpleNamespace(value=self._values[name])


def _default(value) -> str:
    from rclpy.parameter import Parameter

    if isinstance(value, Parameter.Type):
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "pi" if value == math.pi else f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_default(v) for v in value) + "]"
    if value == "":
        return "(empty)"
    return str(value)


def _range(descriptor) -> str:
    for bounds in (*descriptor.floating_point_range, *descriptor.integer_range):
        return f"{bounds.from_value:g} to {bounds.to_value:g}"
    return ""


def table(declare, overrides=None) -> str:
    """A Markdown table of what ``declare(node)`` declares: name, default, range, read-only, meaning."""
    recorder = _Recorder(overrides)
    declare(recorder)
    rows = ["| parameter | default | range | meaning |", "| --- | --- | --- | --- |"]
    for name, default, descriptor in recorder.declared:
        meaning = descriptor.description.replace("|", "\\|") + (" (read-only)" if descriptor.read_only else "")
        rows.append(f"| `{name}` | {_default(default).replace('|', chr(92) + '|')} | {_range(descriptor)} | {meaning} |")
    return "\n".join(rows) + "\n"


def write_tables(folder: pathlib.Path) -> None:
    """docs/_generated/{simulator,optimiser}_parameters.md from the declarations."""
    from ucika_optimiser.ros.optimiser_parameters import declare_optimiser_parameters
    from ucika_sim.ros.simulator_parameters import declare_simulator_parameters

    folder.mkdir(parents=True, exist_ok=True)
    for name, text in (
        ("simulator_parameters.md", table(declare_simulator_parameters)),
        ("optimiser_parameters.md", table(declare_optimiser_parameters)),
    ):
        path = folder / name
        if not path.exists() or path.read_text() != text:  # unchanged files keep Sphinx's cache valid
            path.write_text(text)
