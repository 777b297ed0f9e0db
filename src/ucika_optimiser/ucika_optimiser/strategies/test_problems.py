"""Standard benchmark problems as plain numpy functions, vectorised over points.

Every function takes positions ``x`` of shape (n, d) and returns values of
shape (n,) (single objective, minimised) or (n, M) (multi-objective, all
minimised). ``Problem`` bundles a problem with its box, the number of
objectives and, for the multi-objective ones, its true Pareto front (used to
normalise objectives before computing a hypervolume).

Single objective (global minimum 0):

* ``rastrigin``: ``10 d + sum(x^2 - 10 cos(2 pi x))``, usual box [-5.12, 5.12]^d,
  minimum at 0.
* ``rosenbrock``: ``sum(100 (x_{j+1} - x_j^2)^2 + (1 - x_j)^2)``, usual box
  [-30, 30]^d (or [-2.048, 2.048]^d), minimum at (1, ..., 1).
* ``sphere``: ``sum(x^2)``.

Multi-objective, minimised, box [0, 1]^d:

* ZDT1, ZDT2, ZDT3 (Zitzler, Deb and Thiele 2000 [1]), two objectives,
  usually d = 30. ``f1 = x_0``, ``g = 1 + 9 mean(x_1..x_{d-1})``,
  ``f2 = g h(f1, g)`` with ``h = 1 - sqrt(f1/g)`` (ZDT1, convex front),
  ``1 - (f1/g)^2`` (ZDT2, concave), ``1 - sqrt(f1/g) - (f1/g) sin(10 pi f1)``
  (ZDT3, five disconnected pieces). Pareto optimal where ``x_1.. = 0``.
* DTLZ2 (Deb, Thiele, Laumanns and Zitzler 2005 [2]), M objectives, usually
  d = M + 9: ``g = sum((x_j - 0.5)^2, j >= M-1)``, ``f_i = (1 + g) prod
  cos(x_k pi/2, k < M-1-i) [sin(x_{M-1-i} pi/2) if i > 0]``; the front is the
  positive octant of the unit sphere.

References
----------
[1] E. Zitzler, K. Deb and L. Thiele, "Comparison of multiobjective
    evolutionary algorithms: empirical results", Evolutionary Computation
    8(2), pp. 173-195, 2000.
[2] K. Deb, L. Thiele, M. Laumanns and E. Zitzler, "Scalable test problems
    for evolutionary multiobjective optimization", in Evolutionary
    Multiobjective Optimization, Springer, pp. 105-145, 2005.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

__all__ = [
    'Problem',
    'ZDT3_PIECES',
    'dtlz2',
    'dtlz2_front',
    'get_problem',
    'rastrigin',
    'rosenbrock',
    'sphere',
    'zdt1',
    'zdt1_front',
    'zdt2',
    'zdt2_front',
    'zdt3',
    'zdt3_front',
]


def _points(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f'positions must have shape (n, d), got {x.shape}')
    return x


# ---------------------------------------------------------- single objective

def sphere(x) -> np.ndarray:
    """Sum of squares, (n, d) -> (n,)."""
    return np.sum(_points(x) ** 2, axis=1)


def rastrigin(x) -> np.ndarray:
    """Rastrigin function, (n, d) -> (n,); minimum 0 at the origin."""
    x = _points(x)
    return np.sum(x ** 2 - 10.0 * np.cos(2.0 * np.pi * x) + 10.0, axis=1)


def rosenbrock(x) -> np.ndarray:
    """Rosenbrock function, (n, d) -> (n,), d >= 2; minimum 0 at (1, ..., 1)."""
    x = _points(x)
    if x.shape[1] < 2:
        raise ValueError('rosenbrock needs d >= 2')
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


# ----------------------------------------------------------------- ZDT, DTLZ

def _zdt(x, h) -> np.ndarray:
    x = _points(x)
    if x.shape[1] < 2:
        raise ValueError('ZDT problems need d >= 2')
    f1 = x[:, 0]
    g = 1.0 + 9.0 * np.mean(x[:, 1:], axis=1)
    return np.column_stack([f1, g * h(f1, g)])


def zdt1(x) -> np.ndarray:
    """ZDT1, (n, d) -> (n, 2), minimised; convex front f2 = 1 - sqrt(f1)."""
    return _zdt(x, lambda f1, g: 1.0 - np.sqrt(f1 / g))


def zdt2(x) -> np.ndarray:
    """ZDT2, (n, d) -> (n, 2), minimised; concave front f2 = 1 - f1^2."""
    return _zdt(x, lambda f1, g: 1.0 - (f1 / g) ** 2)


def zdt3(x) -> np.ndarray:
    """ZDT3, (n, d) -> (n, 2), minimised; front in five disconnected pieces."""
    return _zdt(x, lambda f1, g: 1.0 - np.sqrt(f1 / g) - (f1 / g) * np.sin(10.0 * np.pi * f1))


def dtlz2(x, n_objectives: int = 3) -> np.ndarray:
    """DTLZ2, (n, d) -> (n, n_objectives), minimised; d >= n_objectives."""
    x = _points(x)
    m = int(n_objectives)
    if m < 2 or x.shape[1] < m:
        raise ValueError(f'DTLZ2 needs 2 <= n_objectives <= d, got {m} and d = {x.shape[1]}')
    g = np.sum((x[:, m - 1:] - 0.5) ** 2, axis=1)
    angle = 0.5 * np.pi * x[:, :m - 1]
    cos, sin = np.cos(angle), np.sin(angle)
    f = np.empty((x.shape[0], m))
    for i in range(m):
        term = np.prod(cos[:, :m - 1 - i], axis=1)
        if i > 0:
            term = term * sin[:, m - 1 - i]
        f[:, i] = (1.0 + g) * term
    return f


#: f1 intervals of the five pieces of the ZDT3 front (where f2 is non-dominated).
ZDT3_PIECES = ((0.0, 0.0830015349), (0.1822287280, 0.2577623634),
               (0.4093136748, 0.4538821041), (0.6183967944, 0.6525117038),
               (0.8233317983, 0.8518328654))


def zdt1_front(n_points: int = 1000) -> np.ndarray:
    """Points of the ZDT1 Pareto front, shape (n_points, 2)."""
    f1 = np.linspace(0.0, 1.0, n_points)
    return np.column_stack([f1, 1.0 - np.sqrt(f1)])


def zdt2_front(n_points: int = 1000) -> np.ndarray:
    """Points of the ZDT2 Pareto front, shape (n_points, 2)."""
    f1 = np.linspace(0.0, 1.0, n_points)
    return np.column_stack([f1, 1.0 - f1 ** 2])


def zdt3_front(n_points: int = 1000) -> np.ndarray:
    """Points of the ZDT3 Pareto front, shape (about n_points, 2), spread over its pieces."""
    lengths = np.array([b - a for a, b in ZDT3_PIECES])
    counts = np.maximum(2, np.round(n_points * lengths / lengths.sum()).astype(int))
    f1 = np.concatenate([np.linspace(a, b, k) for (a, b), k in zip(ZDT3_PIECES, counts)])
    return np.column_stack([f1, 1.0 - np.sqrt(f1) - f1 * np.sin(10.0 * np.pi * f1)])


def dtlz2_front(n_points: int = 1000, n_objectives: int = 3) -> np.ndarray:
    """Points of the DTLZ2 front (unit sphere, positive orthant), shape (n, n_objectives).

    Two objectives: n_points on the quarter circle. Three: a triangular grid
    of angles with about n_points points.
    """
    if n_objectives == 2:
        t = np.linspace(0.0, 0.5 * np.pi, n_points)
        return np.column_stack([np.cos(t), np.sin(t)])
    if n_objectives != 3:
        raise ValueError('dtlz2_front supports 2 or 3 objectives')
    k = max(2, int(np.sqrt(2 * n_points)))
    rows = [(i, j) for i in range(k + 1) for j in range(k + 1 - i)]
    w = np.array([(i, j, k - i - j) for i, j in rows], dtype=float) / k
    return w / np.linalg.norm(w, axis=1, keepdims=True)


@dataclass(frozen=True)
class Problem:
    """A bounded test problem.

    Attributes:
        name: e.g. "zdt1".
        function: positions (n, d) -> values (n,) or objectives (n, M), minimised.
        lower, upper: box, shape (d,).
        n_objectives: 1 for single-objective problems.
        front: for multi-objective problems, a callable n_points -> points
            of the true Pareto front, shape (n, M); None otherwise.
        ideal, nadir: componentwise minimum and maximum of the true front,
            shape (M,) (None for single-objective problems); objectives
            normalised as ``(f - ideal) / (nadir - ideal)`` put the front in [0, 1]^M.
    """

    name: str
    function: Callable[[np.ndarray], np.ndarray]
    lower: np.ndarray
    upper: np.ndarray
    n_objectives: int = 1
    front: Optional[Callable[[int], np.ndarray]] = None
    ideal: Optional[np.ndarray] = None
    nadir: Optional[np.ndarray] = None

    @property
    def n_variables(self) -> int:
        return int(self.lower.size)

    def __call__(self, x) -> np.ndarray:
        return self.function(x)

    def normalise(self, objectives) -> np.ndarray:
        """Objectives (n, M) scaled by the true front's ideal and nadir points."""
        if self.ideal is None:
            raise ValueError(f'{self.name} has no Pareto front to normalise by')
        return (np.asarray(objectives, dtype=float) - self.ideal) / (self.nadir - self.ideal)


def get_problem(name: str, n_variables: Optional[int] = None) -> Problem:
    """One of "zdt1", "zdt2", "zdt3" (default 30 variables), "dtlz2" (3 objectives,
    default 12 variables), "rastrigin", "rosenbrock", "sphere" (default 10 variables)."""
    name = name.lower()
    if name in ('zdt1', 'zdt2', 'zdt3'):
        d = 30 if n_variables is None else n_variables
        function = {'zdt1': zdt1, 'zdt2': zdt2, 'zdt3': zdt3}[name]
        front = {'zdt1': zdt1_front, 'zdt2': zdt2_front, 'zdt3': zdt3_front}[name]
        points = front(10000)
        return Problem(name, function, np.zeros(d), np.ones(d), 2, front,
                       points.min(axis=0), points.max(axis=0))
    if name == 'dtlz2':
        d = 12 if n_variables is None else n_variables
        return Problem(name, dtlz2, np.zeros(d), np.ones(d), 3, dtlz2_front,
                       np.zeros(3), np.ones(3))
    boxes = {'rastrigin': (rastrigin, 5.12), 'rosenbrock': (rosenbrock, 30.0),
             'sphere': (sphere, 100.0)}
    if name in boxes:
        function, half = boxes[name]
        d = 10 if n_variables is None else n_variables
        return Problem(name, function, -half * np.ones(d), half * np.ones(d))
    raise ValueError(f'unknown problem {name!r}')
