"""The libraries a module imports, its own package's modules followed: for the tests that keep
a numerical core (the swarms) on numpy and the standard library alone."""

import ast
from pathlib import Path

#: What a plain numerical core may import.
NUMPY_AND_STANDARD_LIBRARY = {'__future__', 'dataclasses', 'math', 'numbers', 'typing', 'numpy'}


def imported_libraries(module) -> set:
    """Top-level names of the modules ``module`` (a module object) imports, directly or through
    the modules of its own package it imports relatively (those are read, not listed)."""
    libraries, seen = set(), set()
    pending = [Path(module.__file__)]
    while pending:
        path = pending.pop()
        if path in seen:
            continue
        seen.add(path)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                libraries |= {alias.name.split('.')[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                libraries.add(node.module.split('.')[0])
            elif isinstance(node, ast.ImportFrom):
                folder = path.parents[node.level - 1]
                names = [node.module] if node.module else [alias.name for alias in node.names]
                pending += [folder.joinpath(*name.split('.')).with_suffix('.py') for name in names]
    return libraries
