"""The distance grid: distance from the nodes of a square grid to the nearest obstacle [m].

Both sides use it: the slave's footprint queries start from it (slave/world.py), the master's
route planner searches it (master/sim/route.py).
"""

from __future__ import annotations

import math
from math import hypot
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.world.mapfile import FloatArray
from common.world.obstacles import Obstacles, inside_convex

IntArray = NDArray[np.intp]


class DistanceGrid:
    """Distance from the nodes of a square grid to the nearest obstacle [m], world frame.

    Built by marking the nodes next to obstacle samples, a Euclidean distance transform that
    finds the nearest marked node of every node, and the exact distance from each node to the
    obstacle that marked that node (or the one found for a 4-neighbour, if nearer). A node
    value is therefore the distance to a real obstacle: never below the true distance, above
    it by at most :attr:`error_bound` (≈1.8 × spacing); measured on the shipped maps: exact
    (< 0.1 mm) at 97 % of the nodes, ≤ 9 mm off at worst. Inside boxes and squares it is 0.
    The grid covers the obstacles' bounding box plus ``pad`` on every side; farther away every
    obstacle is more than ``pad`` away.
    """

    def __init__(
        self,
        obstacles: Obstacles,
        spacing: float,
        pad: float,
        values: NDArray[np.float32] | None = None,
    ) -> None:
        """The grid of ``obstacles``; ``values``: its node values as an earlier build of the
        same obstacles, spacing and pad computed them (common/world/grid_cache.py), checked
        for shape and type only."""
        self.spacing = spacing
        bounds = obstacles.bounds() or (0.0, 0.0, 0.0, 0.0)
        self.x0, self.y0 = bounds[0] - pad, bounds[1] - pad
        self.nx = math.ceil((bounds[2] + pad - self.x0) / spacing) + 1
        self.ny = math.ceil((bounds[3] + pad - self.y0) / spacing) + 1
        h = obstacles.half_size
        k = max(1, math.ceil(2.0 * h / (0.5 * spacing)))
        half_diag = math.sqrt(0.5) * spacing
        cover = max(0.25 * spacing, math.sqrt(0.5) * 2.0 * h / k) + half_diag
        self.error_bound = cover + half_diag
        if values is None:
            values = self._compute(obstacles, k)
        elif values.shape != (self.ny, self.nx) or values.dtype != np.float32:
            raise ValueError(
                f"grid values of shape {values.shape} and type {values.dtype}: this grid "
                f"needs ({self.ny}, {self.nx}) float32"
            )
        self.values = values
        self._flat = self.values.ravel()
        self._strides = np.array([1, self.nx], dtype=np.intp)
        self._corners = np.array([0, 1, self.nx, self.nx + 1], dtype=np.intp)

    def _compute(self, obstacles: Obstacles, k: int) -> NDArray[np.float32]:
        seg, sq, h, c = obstacles.segments, obstacles.squares, obstacles.half_size, self.spacing
        nseg = len(seg)
        # Samples on every segment (step <= c/2) and a k x k lattice inside every square.
        length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        count = np.ceil(length / (0.5 * c)).astype(np.intp) + 1
        owner = np.repeat(np.arange(nseg), count)
        start = np.cumsum(count) - count
        t = (np.arange(len(owner)) - start[owner]) / np.maximum(count[owner] - 1, 1)
        sx = seg[owner, 0] + t * (seg[owner, 2] - seg[owner, 0])
        sy = seg[owner, 1] + t * (seg[owner, 3] - seg[owner, 1])
        off = (np.arange(k) + 0.5) * (2.0 * h / k) - h
        ox, oy = (a.ravel() for a in np.meshgrid(off, off))
        qx = (sq[:, 0:1] + ox).ravel()
        qy = (sq[:, 1:2] + oy).ravel()
        labels_s = np.concatenate([owner, nseg + np.repeat(np.arange(len(sq)), k * k)])
        px, py = np.concatenate([sx, qx]), np.concatenate([sy, qy])
        ix = np.rint((px - self.x0) / c).astype(np.intp)
        iy = np.rint((py - self.y0) / c).astype(np.intp)
        if len(ix) == 0:
            return np.full((self.ny, self.nx), np.float32(1e6), dtype=np.float32)
        # Where several obstacles mark one node, the one passing closest to it writes last.
        gap = np.hypot(px - self.x0 - c * ix, py - self.y0 - c * iy)
        order = np.argsort(-gap, kind="stable")
        label = np.full((self.ny, self.nx), -1, dtype=np.int32)
        label[iy[order], ix[order]] = labels_s[order]
        from scipy.ndimage import distance_transform_edt  # 0.25 s to import: only to build

        nearest = distance_transform_edt(label < 0, return_distances=False, return_indices=True)
        lab = label[nearest[0], nearest[1]].ravel()
        del nearest, label
        table = _obstacle_table(obstacles)
        dist = self._exact(table, np.arange(len(lab)), lab)
        # The nearest marked node may belong to a slightly farther obstacle than the nearest
        # one: try the obstacles of the 4 neighbours too (this removes most of the error).
        grid_lab = lab.reshape(self.ny, self.nx)
        for di, dj in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            cand = np.full((self.ny, self.nx), -1, dtype=np.int32)
            dst = cand[max(0, di) : self.ny + min(0, di), max(0, dj) : self.nx + min(0, dj)]
            dst[...] = grid_lab[
                max(0, -di) : self.ny - max(0, di), max(0, -dj) : self.nx - max(0, dj)
            ]
            flat = cand.ravel()
            nodes = np.flatnonzero((flat != lab) & (flat >= 0))
            d = self._exact(table, nodes, flat[nodes])
            better = d < dist[nodes]
            dist[nodes[better]] = d[better]
            lab[nodes[better]] = flat[nodes[better]]
        values = dist.astype(np.float32).reshape(self.ny, self.nx)
        for box in obstacles.boxes:
            (j0, i0), (j1, i1) = (
                np.floor((box.min(0) - (self.x0, self.y0)) / c).astype(int),
                np.ceil((box.max(0) - (self.x0, self.y0)) / c).astype(int) + 1,
            )
            jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
            pts = np.stack([self.x0 + c * jj.ravel(), self.y0 + c * ii.ravel()], 1)
            inside = inside_convex(box[None], pts)
            values[ii.ravel()[inside], jj.ravel()[inside]] = 0.0
        return values

    def _exact(
        self, table: tuple[FloatArray, ...], nodes: IntArray, lab: NDArray[np.integer[Any]]
    ) -> FloatArray:
        """Exact distance [m] from grid nodes (flat indices) to obstacles ``lab`` of ``table``
        (see :func:`_obstacle_table`), in chunks to bound the temporary memory."""
        out = np.empty(len(nodes))
        chunk = 1 << 18
        for a in range(0, len(nodes), chunk):
            out[a : a + chunk] = self._exact_chunk(table, nodes[a : a + chunk], lab[a : a + chunk])
        return out

    def _exact_chunk(
        self, table: tuple[FloatArray, ...], nodes: IntArray, lab: NDArray[np.integer[Any]]
    ) -> FloatArray:
        ax, ay, ex, ey, inv, half = (col[lab] for col in table)
        x = self.x0 + self.spacing * (nodes % self.nx) - ax
        y = self.y0 + self.spacing * (nodes // self.nx) - ay
        t = np.minimum(np.maximum((x * ex + y * ey) * inv, 0.0), 1.0)
        dx = np.maximum(np.abs(x - t * ex) - half, 0.0)
        dy = np.maximum(np.abs(y - t * ey) - half, 0.0)
        return np.asarray(np.hypot(dx, dy))

    def node(self, x: float, y: float) -> tuple[float, float] | None:
        """(value at the node nearest (x, y) [m], distance from (x, y) to that node [m]),
        or None outside the grid."""
        c = self.spacing
        j = int((x - self.x0) / c + 0.5)
        i = int((y - self.y0) / c + 0.5)
        if not (0 <= i < self.ny and 0 <= j < self.nx):
            return None
        return float(self.values.item(i, j)), hypot(x - self.x0 - j * c, y - self.y0 - i * c)

    def bilinear(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Bilinear interpolation of the node values at points (x, y) [m], clamped to the grid."""
        gx = (x - self.x0) / self.spacing
        gy = (y - self.y0) / self.spacing
        j = np.clip(np.floor(gx).astype(np.intp), 0, self.nx - 2)
        i = np.clip(np.floor(gy).astype(np.intp), 0, self.ny - 2)
        return self._lerp(np.stack([j, i], 1), np.clip(np.stack([gx - j, gy - i], 1), 0.0, 1.0))

    def bilinear_inside(self, g: FloatArray) -> FloatArray:
        """Bilinear interpolation at points ``g`` (S, 2) given in grid units (x, y); the caller
        guarantees 0 <= g < (nx - 1, ny - 1) (no clamping: this is the fast path)."""
        ji = g.astype(np.intp)
        return self._lerp(ji, g - ji)

    def _lerp(self, ji: IntArray, f: FloatArray) -> FloatArray:
        k = ji @ self._strides
        v = self._flat.take(k[:, None] + self._corners)
        fx, fy = f[:, 0], f[:, 1]
        a = v[:, 0] + fx * (v[:, 1] - v[:, 0])
        b = v[:, 2] + fx * (v[:, 3] - v[:, 2])
        return np.asarray(a + fy * (b - a), dtype=float)

    def nearest_free_node(self, x: float, y: float, radius: float) -> tuple[float, float] | None:
        """The node nearest (x, y) whose guaranteed clearance exceeds ``radius`` [m], or None."""
        free = np.argwhere(self.values - self.error_bound > radius)
        if len(free) == 0:
            return None
        px = self.x0 + self.spacing * free[:, 1]
        py = self.y0 + self.spacing * free[:, 0]
        best = int(np.argmin((px - x) ** 2 + (py - y) ** 2))
        return float(px[best]), float(py[best])


def _obstacle_table(obstacles: Obstacles) -> tuple[FloatArray, ...]:
    """Columns (ax, ay, ex, ey, 1/|e|², half) for segments then squares, so that one formula
    gives the distance from p to either: the nearest point c = a + t e of the segment (a
    square is the zero-length segment at its centre), then the box of half side ``half``
    (0 for segments) around c."""
    seg, sq = obstacles.segments, obstacles.squares
    e = seg[:, 2:] - seg[:, :2]
    len2 = (e * e).sum(axis=1)
    zeros = np.zeros(len(sq))
    return (
        np.concatenate([seg[:, 0], sq[:, 0]]),
        np.concatenate([seg[:, 1], sq[:, 1]]),
        np.concatenate([e[:, 0], zeros]),
        np.concatenate([e[:, 1], zeros]),
        np.concatenate([np.where(len2 > 0, 1.0 / np.where(len2 > 0, len2, 1.0), 0.0), zeros]),
        np.concatenate([np.zeros(len(seg)), np.full(len(sq), obstacles.half_size)]),
    )
