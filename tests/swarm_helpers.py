"""Helpers of the swarm tests (test_pso, test_mopso): driving a swarm through ask/tell, and the
libraries a module imports, which keep a numerical core on numpy and the standard library alone."""

import ast
from pathlib import Path

def drive(swarm, function, steps=None) -> list:
    """Ask and tell until the swarm is done (or for ``steps`` tells), ``function`` mapping the positions
    (m, d) asked to the values told ((m,) or (m, M)); returns the list of asked positions."""
    asked = []
    while not swarm.done and (steps is None or len(asked) < steps):
        x = swarm.ask()
        asked.append(x)
        swarm.tell(function(x))
    return asked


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
