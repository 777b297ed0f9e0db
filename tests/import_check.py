"""What a module imports, for the tests that keep the optimiser's core free of ROS and other packages."""

from __future__ import annotations

import ast
from pathlib import Path

#: The standard-library modules and numpy that the swarms may import.
NUMPY_AND_STANDARD = {'__future__', 'dataclasses', 'math', 'numbers', 'typing', 'numpy'}


def imported_modules(path) -> set:
    """Top-level names of the modules a source file imports; relative ones keep their dots ('.swarm_core')."""
    modules = set()
    for node in ast.walk(ast.parse(Path(path).read_text())):
        if isinstance(node, ast.Import):
            modules |= {alias.name.split('.')[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module is None:  # from . import name
            modules |= {'.' * node.level + alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            modules.add('.' * node.level + node.module.split('.')[0])
    return modules


def assert_swarm_imports(module) -> None:
    """A swarm module imports numpy, the standard library and swarm_core only, and swarm_core no more than the first two."""
    path = Path(module.__file__)
    assert imported_modules(path) <= NUMPY_AND_STANDARD | {'.swarm_core'}, imported_modules(path)
    core = path.with_name('swarm_core.py')
    assert imported_modules(core) <= NUMPY_AND_STANDARD, imported_modules(core)
