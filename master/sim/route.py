"""A route through a map for the goal-seeking operator: the path a person reading the map picks.

The operator sees the map in the UI; to reach a goal they pick a way through the doors that
keeps off the walls. :func:`plan_route` does the same on the map's distance grid (distance from
each node to the nearest obstacle, world frame): Dijkstra over an 8-connected grid of
``spacing``, through nodes with at least ``min_clearance`` of free space, each step costing its
length times ``1 + weight·max(0, 1 − clearance/preferred)²`` so that the route keeps to the
middle of corridors and doors. The grid path is then smoothed by a moving average. Pure numpy
and scipy; no clock, no I/O.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Sequence
from math import hypot

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from common.config import param, validate
from common.errors import TeleopError
from common.world.grid import DistanceGrid

FloatArray = NDArray[np.float64]
Vec2 = tuple[float, float]


class NoRouteError(TeleopError):
    """No route with enough clearance joins two points of the map (says which)."""


@dataclasses.dataclass(frozen=True, slots=True)
class RouteParams:
    """How the operator picks a route on the map."""

    spacing: float = param(0.1, 0.02, 1.0, doc="planning grid spacing [m]")
    min_clearance: float = param(0.32, 0.0, 5.0, doc="least free space around P0 on the route [m]")
    preferred_clearance: float = param(
        0.9, 0.01, 10.0, doc="clearance beyond which a step costs only its length [m]"
    )
    weight: float = param(6.0, 0.0, 1e3, doc="extra cost of a step with no clearance [1]")
    smoothing: float = param(0.5, 0.0, 5.0, doc="moving-average window along the route [m]")

    def __post_init__(self) -> None:
        validate(self, "route.")


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Route:
    """A polyline from a start to a goal, world frame [m], with its arc length."""

    points: FloatArray
    """Vertices, shape (N, 2) [m], N ≥ 2; the last one is the goal itself."""
    s: FloatArray
    """Arc length at each vertex, shape (N,) [m]; ``s[0] = 0``."""
    _xs: list[float] = dataclasses.field(init=False, repr=False)
    _ys: list[float] = dataclasses.field(init=False, repr=False)
    _arc: list[float] = dataclasses.field(init=False, repr=False)
    """The same vertices and arc lengths as plain lists, for :meth:`at` and :meth:`project`
    (compiled, a list of floats is read without numpy's per-call overhead)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_xs", self.points[:, 0].tolist())
        object.__setattr__(self, "_ys", self.points[:, 1].tolist())
        object.__setattr__(self, "_arc", self.s.tolist())

    @staticmethod
    def through(points: Sequence[Vec2] | FloatArray) -> Route:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
        keep[-1] = True
        pts = pts[keep]
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        pts.setflags(write=False)
        s.setflags(write=False)
        return Route(pts, s)

    @property
    def length(self) -> float:
        """Total length [m]."""
        return float(self.s[-1])

    @property
    def goal(self) -> Vec2:
        return float(self.points[-1, 0]), float(self.points[-1, 1])

    def at(self, s: float) -> Vec2:
        """The point at arc length ``s`` [m] (clamped to the ends)."""
        arc, xs, ys = self._arc, self._xs, self._ys
        s = min(max(s, 0.0), arc[-1])
        i = bisect.bisect_right(arc, s) - 1  # = searchsorted(s, s, "right") - 1
        i = min(max(i, 0), len(arc) - 2)
        s0, s1 = arc[i], arc[i + 1]
        ax, ay, bx, by = xs[i], ys[i], xs[i + 1], ys[i + 1]
        span = s1 - s0
        f = 0.0 if span <= 0.0 else (s - s0) / span
        return ax + f * (bx - ax), ay + f * (by - ay)

    def project(self, p: Vec2, s_lo: float, s_hi: float) -> tuple[float, float]:
        """(arc length, distance [m]) of the point of the route nearest ``p`` with s in
        [s_lo, s_hi] (the operator follows the route onwards, never jumps back far)."""
        # The segments i with s[i+1] >= s_lo and s[i] <= s_hi: one contiguous run, since s
        # never decreases (found by bisection: a route is hundreds of segments). The window
        # holds a few dozen, so plain floats beat numpy's per-call overhead here (this runs
        # twice per state the goal-seeking operator receives).
        arc, xs, ys = self._arc, self._xs, self._ys
        n = len(arc)
        lo = bisect.bisect_left(arc, s_lo, 1) - 1  # = searchsorted(s[1:], s_lo, "left")
        hi = bisect.bisect_right(arc, s_hi, 0, n - 1)  # = searchsorted(s[:-1], s_hi, "right")
        if hi <= lo:
            lo, hi = n - 2, n - 1
        qx, qy = float(p[0]), float(p[1])
        best_d = best_s = math.nan
        for j in range(lo, hi):
            ax, ay, bx, by = xs[j], ys[j], xs[j + 1], ys[j + 1]
            ex, ey = bx - ax, by - ay
            len2 = ex * ex + ey * ey
            f = ((qx - ax) * ex + (qy - ay) * ey) / len2 if len2 > 0.0 else 0.0
            f = 0.0 if f < 0.0 else 1.0 if f > 1.0 else f
            d = hypot(ax + f * ex - qx, ay + f * ey - qy)
            if j == lo or d < best_d:  # the first nearest, as numpy's argmin
                best_d, best_s = d, arc[j] + f * math.sqrt(len2)
        return min(max(best_s, s_lo), s_hi), best_d


class _Graph:
    """The 8-connected planning graph of one distance grid (built once per map)."""

    def __init__(self, grid: DistanceGrid, params: RouteParams) -> None:
        step = max(1, round(params.spacing / grid.spacing))
        self.h = grid.spacing * step
        self.x0, self.y0 = grid.x0, grid.y0
        self.clear = np.asarray(grid.values[::step, ::step], dtype=float)
        ny, nx = self.clear.shape
        self.nx, self.ny = nx, ny
        free = self.clear >= params.min_clearance
        self.free = free
        cost = (
            1.0
            + params.weight * np.maximum(0.0, 1.0 - self.clear / params.preferred_clearance) ** 2
        )
        rows: list[NDArray[np.intp]] = []
        cols: list[NDArray[np.intp]] = []
        vals: list[FloatArray] = []
        index = np.arange(nx * ny).reshape(ny, nx)
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            i0, i1 = max(0, -di), ny - max(0, di)
            j0, j1 = max(0, -dj), nx - max(0, dj)
            a = (slice(i0, i1), slice(j0, j1))
            b = (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))
            ok = free[a] & free[b]
            w = 0.5 * (cost[a] + cost[b]) * self.h * hypot(di, dj)
            rows.append(index[a][ok])
            cols.append(index[b][ok])
            vals.append(w[ok])
        r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        n = nx * ny
        self.matrix = csr_matrix(
            (np.concatenate([v, v]), (np.concatenate([r, c]), np.concatenate([c, r]))), (n, n)
        )

    def xy(self, node: int) -> Vec2:
        i, j = divmod(node, self.nx)
        return self.x0 + j * self.h, self.y0 + i * self.h

    def nearest_free(self, p: Vec2, what: str) -> int:
        ii, jj = np.nonzero(self.free)
        if len(ii) == 0:
            raise NoRouteError(f"no place in the map has {what} clearance for the robot")
        d2 = (self.x0 + jj * self.h - p[0]) ** 2 + (self.y0 + ii * self.h - p[1]) ** 2
        k = int(np.argmin(d2))
        return int(ii[k] * self.nx + jj[k])


def plan_route(
    grid: DistanceGrid, start: Vec2, goals: Sequence[Vec2], params: RouteParams | None = None
) -> list[Route]:
    """One :class:`Route` per leg: ``start`` → ``goals[0]`` → ``goals[1]`` → …

    Each leg starts and ends exactly at its points (joined to the nearest node with enough
    clearance). Raises :class:`NoRouteError` when a leg has no route.
    """
    p = params if params is not None else RouteParams()
    graph = _Graph(grid, p)
    legs: list[Route] = []
    here = start
    for k, goal in enumerate(goals):
        a = graph.nearest_free(here, f"{p.min_clearance:g} m")
        b = graph.nearest_free(goal, f"{p.min_clearance:g} m")
        _, pred = dijkstra(graph.matrix, indices=a, return_predecessors=True)
        if b != a and pred[b] < 0:
            raise NoRouteError(
                f"no route with {p.min_clearance:g} m clearance from ({here[0]:.2f}, "
                f"{here[1]:.2f}) to goal {k + 1} at ({goal[0]:.2f}, {goal[1]:.2f}) m"
            )
        nodes = [b]
        while nodes[-1] != a:
            nodes.append(int(pred[nodes[-1]]))
        pts = np.array([here, *(graph.xy(n) for n in reversed(nodes)), goal], dtype=float)
        legs.append(Route.through(_smooth(pts, p.smoothing, graph.h)))
        here = goal
    return legs


def _smooth(pts: FloatArray, window: float, h: float) -> FloatArray:
    """Moving average of the inner vertices over ``window`` [m] (the ends stay put)."""
    n = round(window / h)
    if n < 2 or len(pts) < 3:
        return pts
    kernel = np.ones(n) / n
    pad = n // 2
    padded = np.vstack([np.repeat(pts[:1], pad, 0), pts, np.repeat(pts[-1:], n - 1 - pad, 0)])
    out = np.column_stack([np.convolve(padded[:, k], kernel, mode="valid") for k in (0, 1)])
    out[0], out[-1] = pts[0], pts[-1]
    return out
