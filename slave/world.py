"""The robot's world: a map's obstacles, fast footprint queries, and the same world in pymunk.

Geometry (world frame, m): wall segments (``LINES`` and the edges of ``Sim.BoxObstacle`` boxes,
zero thickness), solid boxes, and one axis-aligned square of side ``resolution`` per ``DATA``
point (as MobileSim's occupancy cells). Squares whose four neighbours are all occupied are
dropped: they can neither be touched by a footprint nor hit first by a ray from outside.

The closed loop asks, at 1 kHz, whether the footprint box at a pose overlaps an obstacle
(:meth:`World.collides`) and how far it is from one (:meth:`World.clearance`). Both start from
a :class:`DistanceGrid`; ``collides`` then settles close calls exactly against the obstacles
stored per cell (separating-axis tests in numpy). The pymunk :attr:`World.space` holds the same
geometry (for ray queries and as a reference); it is built on first use.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pymunk
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from common.errors import TeleopError
from slave.mapfile import FloatArray, MapData, Pose
from slave.robot import RobotParams

IntArray = NDArray[np.intp]

WORLD_CATEGORY = 0b01
"""pymunk collision category of the map's shapes."""
ROBOT_CATEGORY = 0b10
"""pymunk collision category of the robot footprint (rays must not hit it)."""
NEAR_BAND = 0.03
"""Below this grid clearance [m], :meth:`World.clearance` computes the distance exactly."""
RUN_MAX = 0.5
"""Longest run of DATA squares merged into one rectangle for ray casting [m]."""
START_MARGIN = 0.1
"""Extra free space around the footprint's bounding circle for a fallback start pose [m]."""


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Obstacles:
    """Obstacle geometry in the world frame [m]; arrays are read-only."""

    segments: FloatArray
    """Wall segments and box edges, shape (N, 4): x1 y1 x2 y2."""
    squares: FloatArray
    """Centres of the DATA point squares (outline only), shape (M, 2)."""
    half_size: float
    """Half the side of every square [m]."""
    boxes: FloatArray
    """Solid boxes (their edges are also in ``segments``), shape (K, 4, 2) CCW corners."""

    @classmethod
    def from_map(cls, data: MapData) -> Obstacles:
        corners = data.box_corners()
        edges = np.concatenate([corners, np.roll(corners, -1, axis=1)], axis=2).reshape(-1, 4)
        segments = np.concatenate([data.lines.reshape(-1, 4), edges])
        squares = outline_squares(data.points, data.resolution)
        for a in (segments, squares, corners):
            a.setflags(write=False)
        return cls(segments, squares, 0.5 * data.resolution, corners)

    def bounds(self) -> tuple[float, float, float, float] | None:
        """(xmin, ymin, xmax, ymax) of all obstacles [m], or None when there are none."""
        h = self.half_size
        parts = [self.segments.reshape(-1, 2), self.squares - h, self.squares + h]
        xy = np.concatenate([*parts, self.boxes.reshape(-1, 2)])
        if len(xy) == 0:
            return None
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def point_distance(self, x: float, y: float) -> float:
        """Exact distance from (x, y) to the nearest obstacle [m], inf if none (brute force)."""
        best = math.inf
        s = self.segments
        if len(s):
            best = min(best, float(_point_segment_distance(x, y, s).min()))
        if len(self.squares):
            d = np.maximum(np.abs(self.squares - (x, y)) - self.half_size, 0.0)
            best = min(best, float(np.hypot(d[:, 0], d[:, 1]).min()))
        if len(self.boxes) and _inside_convex(self.boxes, np.array([[x, y]])).any():
            best = 0.0
        return best


def outline_squares(points: FloatArray, resolution: float) -> FloatArray:
    """Distinct ``points`` (M, 2) [m] without those whose 4 lattice neighbours (at
    ``resolution``) are all points too; points off the lattice of the first one are all kept."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 5:
        return pts
    k = (pts - pts[0]) / resolution
    kr = np.round(k)
    on = np.all(np.abs(k - kr) < 1e-6, axis=1)
    ki = kr.astype(np.int64)
    ki -= ki.min(axis=0) - 1
    span = int(ki[:, 1].max()) + 2
    keys = np.sort(ki[on, 0] * span + ki[on, 1])
    inner = on.copy()
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        nk = (ki[:, 0] + dx) * span + ki[:, 1] + dy
        pos = np.minimum(np.searchsorted(keys, nk), len(keys) - 1)
        inner &= keys[pos] == nk
    return np.asarray(pts[~inner], dtype=float)


def merge_squares(centres: FloatArray, h: float, max_run: float) -> FloatArray:
    """Axis-aligned rectangles ``xlo ylo xhi yhi`` (R, 4) [m] covering exactly the squares of
    half side ``h`` at ``centres`` (M, 2): runs of lattice neighbours along x, then the lone
    squares left over along y, each run at most ``max_run`` m long (squares off the lattice
    of the first one stay single). Edges are ``centre ± h`` of the end squares, exactly as
    the squares' own corners."""
    sq = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(sq) == 0:
        return np.zeros((0, 4))
    k = (sq - sq[0]) / (2.0 * h)
    ki = np.round(k).astype(np.int64)
    on = np.all(np.abs(k - ki) < 1e-6, axis=1)
    cap = max(1, int(max_run / (2.0 * h)))
    rects = [np.hstack([sq[~on] - h, sq[~on] + h])]
    lone = np.flatnonzero(on)  # indices of squares not in a run yet
    for axis in (0, 1):
        other = 1 - axis
        idx = lone[np.lexsort((ki[lone, axis], ki[lone, other]))]
        if len(idx) == 0:
            break
        step = np.diff(ki[idx], axis=0)
        start = np.r_[True, (step[:, other] != 0) | (step[:, axis] != 1)]
        run = np.cumsum(start) - 1
        pos = np.arange(len(idx)) - np.flatnonzero(start)[run]
        start |= pos % cap == 0
        run = np.cumsum(start) - 1
        length = np.bincount(run)
        first = np.flatnonzero(start)
        keep = length > 1 if axis == 0 else np.ones(len(first), dtype=bool)
        lo, hi = sq[idx[first[keep]]], sq[idx[first[keep] + length[keep] - 1]]
        rects.append(np.hstack([lo - h, hi + h]))
        lone = idx[~keep[run]]
    return np.concatenate(rects)


def _point_segment_distance(
    x: float | FloatArray, y: float | FloatArray, s: FloatArray
) -> FloatArray:
    """Distance from points (x, y) to segments ``s`` (broadcast) [m]."""
    dx, dy = s[..., 2] - s[..., 0], s[..., 3] - s[..., 1]
    len2 = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(len2 > 0, ((x - s[..., 0]) * dx + (y - s[..., 1]) * dy) / len2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.asarray(np.hypot(x - s[..., 0] - t * dx, y - s[..., 1] - t * dy))


def _inside_convex(polys: FloatArray, pts: FloatArray) -> NDArray[np.bool_]:
    """(P,) True where point ``pts[p]`` (P, 2) lies inside or on any CCW polygon (K, V, 2)."""
    a = polys[None, :, :, :]
    b = np.roll(polys, -1, axis=1)[None]
    p = pts[:, None, None, :]
    cross = (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        p[..., 0] - a[..., 0]
    )
    return np.asarray(np.all(cross >= 0.0, axis=2).any(axis=1))


def build_space(obstacles: Obstacles) -> pymunk.Space:
    """A pymunk space whose static body holds the obstacles (category :data:`WORLD_CATEGORY`):
    segments of radius 0, the point squares as Polys (merged into runs of at most
    :data:`RUN_MAX`, see :func:`merge_squares`: the same union, half the shapes), one Poly
    per box."""
    space = pymunk.Space()
    body = space.static_body
    shapes: list[pymunk.Shape] = [
        pymunk.Segment(body, (x1, y1), (x2, y2), 0.0)
        for x1, y1, x2, y2 in obstacles.segments.tolist()
    ]
    rects = merge_squares(obstacles.squares, obstacles.half_size, RUN_MAX)
    shapes += [
        pymunk.Poly(body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
        for x0, y0, x1, y1 in rects.tolist()
    ]
    shapes += [pymunk.Poly(body, [tuple(c) for c in box]) for box in obstacles.boxes.tolist()]
    world = pymunk.ShapeFilter(categories=WORLD_CATEGORY)
    for shape in shapes:
        shape.filter = world
    if shapes:
        space.add(*shapes)
    return space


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

    def __init__(self, obstacles: Obstacles, spacing: float, pad: float) -> None:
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
        self.values = self._compute(obstacles, k)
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
            inside = _inside_convex(box[None], pts)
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
        return float(self.values.item(i, j)), math.hypot(x - self.x0 - j * c, y - self.y0 - i * c)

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


class _Cells:
    """Obstacles within ``reach`` of each square cell, as CSR arrays ready for the narrow phase.

    Segment rows: ``Mx My Hx Hy nx ny o 1`` (midpoint, half vector, unit normal, n·M); square
    rows: ``x y 1``.
    """

    def __init__(self, obstacles: Obstacles, grid: DistanceGrid, size: float, reach: float) -> None:
        self.x0, self.y0, self.size = grid.x0, grid.y0, size
        self.nx = math.ceil(grid.nx * grid.spacing / size) + 1
        self.ny = math.ceil(grid.ny * grid.spacing / size) + 1
        seg, sq, h = obstacles.segments, obstacles.squares, obstacles.half_size
        lo = np.minimum(seg[:, :2], seg[:, 2:]) - reach
        hi = np.maximum(seg[:, :2], seg[:, 2:]) + reach
        owner, cell = self._cover(lo, hi)
        centre = np.stack(
            [self.x0 + (cell % self.nx + 0.5) * size, self.y0 + (cell // self.nx + 0.5) * size], 1
        )
        near = _point_segment_distance(centre[:, 0], centre[:, 1], seg[owner])
        keep = near <= reach + math.sqrt(0.5) * size
        self.seg_start, order = self._csr(cell[keep])
        s = seg[owner[keep][order]]
        mid, half = 0.5 * (s[:, :2] + s[:, 2:]), 0.5 * (s[:, 2:] - s[:, :2])
        norm = np.hypot(half[:, 0], half[:, 1])
        n = np.stack([-half[:, 1], half[:, 0]], 1) / np.where(norm > 0, norm, 1.0)[:, None]
        ones = np.ones((len(s), 1))
        self.seg_rows = np.hstack([mid, half, n, (n * mid).sum(1, keepdims=True), ones])
        owner, cell = self._cover(sq - h - reach, sq + h + reach)
        self.sq_start, order = self._csr(cell)
        self.sq_rows = np.hstack([sq[owner[order]], np.ones((len(order), 1))])

    def _cover(self, lo: FloatArray, hi: FloatArray) -> tuple[IntArray, IntArray]:
        """(owner, cell) pairs of every box [lo, hi] (n, 2) with every cell it overlaps."""
        origin = np.array([self.x0, self.y0])
        c0 = np.clip(np.floor((lo - origin) / self.size).astype(np.intp), 0, None)
        c1 = np.floor((hi - origin) / self.size).astype(np.intp)
        c1 = np.minimum(c1, [self.nx - 1, self.ny - 1])
        w, hgt = c1[:, 0] - c0[:, 0] + 1, c1[:, 1] - c0[:, 1] + 1
        count = w * hgt
        owner = np.repeat(np.arange(len(lo)), count)
        k = np.arange(len(owner)) - (np.cumsum(count) - count)[owner]
        cx = c0[owner, 0] + k % w[owner]
        cy = c0[owner, 1] + k // w[owner]
        return owner, cy * self.nx + cx

    def _csr(self, cell: IntArray) -> tuple[list[int], IntArray]:
        order = np.argsort(cell, kind="stable")
        start = np.searchsorted(cell[order], np.arange(self.nx * self.ny + 1))
        return start.tolist(), order

    def index(self, x: float, y: float) -> int:
        """Cell index of (x, y), or -1 outside."""
        j, i = int((x - self.x0) / self.size), int((y - self.y0) / self.size)
        if x < self.x0 or y < self.y0 or j >= self.nx or i >= self.ny:
            return -1
        return i * self.nx + j


class World:
    """Obstacles of one map plus footprint queries for one robot.

    Not thread-safe (queries reuse scratch buffers). Poses are (x [m], y [m], phi [rad]) of the
    axle midpoint P0 in the world frame; the footprint is ``robot.footprint``.
    """

    def __init__(
        self,
        data: MapData,
        robot: RobotParams | None = None,
        *,
        grid_spacing: float = 0.02,
        clearance_range: float = 1.0,
        cell_size: float = 0.5,
    ) -> None:
        """``grid_spacing`` [m] sets the distance grid; ``clearance_range`` [m] is the largest
        clearance :meth:`clearance` reports; ``cell_size`` [m] buckets the exact tests."""
        self.map = data
        self.robot = robot if robot is not None else RobotParams()
        self.obstacles = Obstacles.from_map(data)
        self.clearance_range = clearance_range
        xs = [p[0] for p in self.robot.footprint]
        ys = [p[1] for p in self.robot.footprint]
        self._cx, self._cy = 0.5 * (max(xs) + min(xs)), 0.5 * (max(ys) + min(ys))
        self._a, self._b = 0.5 * (max(xs) - min(xs)), 0.5 * (max(ys) - min(ys))
        self._r_out = self.robot.bounding_radius
        self._r_in = max(0.0, min(max(xs), -min(xs), max(ys), -min(ys)))
        # Far enough that the outline of a footprint within clearance_range of an obstacle
        # stays one node inside the grid (see clearance).
        pad = clearance_range + 2.0 * self._r_out + 6.0 * grid_spacing
        self.grid = DistanceGrid(self.obstacles, grid_spacing, pad)
        self._cells = _Cells(self.obstacles, self.grid, cell_size, self._r_out + NEAR_BAND)
        lo_x, hi_x, lo_y, hi_y = min(xs), max(xs), min(ys), max(ys)
        self._box = np.array([[hi_x, lo_y], [hi_x, hi_y], [lo_x, hi_y], [lo_x, lo_y]])  # CCW
        outline = _perimeter(lo_x, hi_x, lo_y, hi_y, grid_spacing)
        self._perimeter = outline / grid_spacing  # robot frame, grid units
        self._sat = _BoxTest(self._a, self._b, self.obstacles.half_size)
        self._square_corners = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        # If an obstacle lay inside the box, some outline sample would be within this of it.
        self._inner = min(self._a, self._b) + (0.5 + math.sqrt(2.0)) * grid_spacing
        self._pymunk_parts: tuple[pymunk.Space, pymunk.Body, pymunk.Poly] | None = None

    # -- exact-enough fast queries -------------------------------------------------------------

    def collides(self, x: float, y: float, phi: float) -> bool:
        """True if the footprint at pose (x, y, phi) overlaps or touches an obstacle (exact)."""
        nv = self.grid.node(x, y)
        if nv is None:
            return False
        d, dn = nv
        if d - dn - self.grid.error_bound > self._r_out:
            return False
        if d + dn < self._r_in:
            return True
        return self._overlaps(x, y, phi)

    def _overlaps(self, x: float, y: float, phi: float) -> bool:
        """Exact test of the footprint box against the obstacles stored for its cell."""
        cell = self._cells.index(x, y)
        if cell < 0:
            return False
        c, s = math.cos(phi), math.sin(phi)
        cells, sat = self._cells, self._sat
        sat.set_pose(x + self._cx * c - self._cy * s, y + self._cx * s + self._cy * c, c, s)
        lo, hi = cells.seg_start[cell], cells.seg_start[cell + 1]
        if hi > lo and sat.hits_segments(cells.seg_rows[lo:hi]):
            return True
        lo, hi = cells.sq_start[cell], cells.sq_start[cell + 1]
        return hi > lo and sat.hits_squares(cells.sq_rows[lo:hi])

    def clearance(self, x: float, y: float, phi: float, max_distance: float = 1.0) -> float:
        """Distance from the footprint at (x, y, phi) to the nearest obstacle [m], 0 when it
        collides, capped at ``min(max_distance, clearance_range)``.

        From the distance grid sampled along the footprint's outline (bilinear, one sample per
        grid spacing), exact below NEAR_BAND. Measured against brute force: error < 1 mm at
        95 %, < 5 mm always (worst case bounded by the grid's error_bound).
        """
        cap = min(max_distance, self.clearance_range)
        if cap <= 0.0:
            return 0.0
        nv = self.grid.node(x, y)
        if nv is None:
            return cap
        d, dn = nv
        if d - dn - self.grid.error_bound - self._r_out >= cap:
            return cap
        if d + dn < self._r_in:
            return 0.0
        c, s = math.cos(phi), math.sin(phi)
        g = self._perimeter @ np.array(((c, s), (-s, c)))
        g += ((x - self.grid.x0) / self.grid.spacing, (y - self.grid.y0) / self.grid.spacing)
        value = float(self.grid.bilinear_inside(g).min())
        if value <= self._inner + self.grid.error_bound and self._overlaps(x, y, phi):
            return 0.0
        if value < NEAR_BAND:
            value = self._exact_clearance(x, y, phi)
        return min(max(value, 0.0), cap)

    def _exact_clearance(self, x: float, y: float, phi: float) -> float:
        """Exact distance [m] from the (not overlapping) footprint to the obstacles stored for
        its cell, which hold every obstacle within NEAR_BAND of it: the closest points of two
        disjoint convex shapes include a vertex of one of them."""
        cells, h = self._cells, self.obstacles.half_size
        cell = cells.index(x, y)
        c, s = math.cos(phi), math.sin(phi)
        rot = np.array(((c, -s), (s, c)))  # robot -> world
        corners = self._box @ rot.T + (x, y)
        (lo_x, lo_y), (hi_x, hi_y) = self._box[3], self._box[1]

        def to_box(p: FloatArray) -> FloatArray:  # distance from world points to the box
            q = (p - (x, y)) @ rot
            dx = np.maximum(np.maximum(lo_x - q[:, 0], q[:, 0] - hi_x), 0.0)
            dy = np.maximum(np.maximum(lo_y - q[:, 1], q[:, 1] - hi_y), 0.0)
            return np.asarray(np.hypot(dx, dy))

        best = math.inf
        rows = cells.seg_rows[cells.seg_start[cell] : cells.seg_start[cell + 1]]
        if len(rows):
            seg = np.hstack([rows[:, 0:2] - rows[:, 2:4], rows[:, 0:2] + rows[:, 2:4]])
            best = min(best, float(to_box(seg.reshape(-1, 2)).min()))
            d = _point_segment_distance(corners[:, 0:1], corners[:, 1:2], seg[None])
            best = min(best, float(d.min()))
        rows = cells.sq_rows[cells.sq_start[cell] : cells.sq_start[cell + 1]]
        if len(rows):
            q = rows[:, None, 0:2] + self._square_corners * h
            best = min(best, float(to_box(q.reshape(-1, 2)).min()))
            d = np.maximum(np.abs(corners[:, None] - rows[None, :, 0:2]) - h, 0.0)
            best = min(best, float(np.hypot(d[..., 0], d[..., 1]).min()))
        return best

    def distance(self, x: float, y: float) -> float:
        """Distance from point (x, y) to the nearest obstacle [m] from the grid (bilinear);
        beyond the grid's reach the exact value."""
        nv = self.grid.node(x, y)
        if nv is None:
            return self.obstacles.point_distance(x, y)
        return float(self.grid.bilinear(np.array([x]), np.array([y]))[0])

    def is_free_point(self, x: float, y: float, radius: float) -> bool:
        """True if no obstacle lies within ``radius`` [m] of (x, y) (exact)."""
        nv = self.grid.node(x, y)
        if nv is not None:
            d, dn = nv
            if d - dn - self.grid.error_bound > radius:
                return True
            if d + dn <= radius:
                return False
        return self.obstacles.point_distance(x, y) > radius

    # -- pymunk ------------------------------------------------------------------------------

    def _pymunk(self) -> tuple[pymunk.Space, pymunk.Body, pymunk.Poly]:
        # Built on first use and kept in a plain attribute, not functools.cached_property:
        # mypyc compiles that as a property that re-runs on every access (python/mypy PR
        # 21611), which gave every place_robot a new space.
        if self._pymunk_parts is None:
            space = build_space(self.obstacles)
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Poly(body, list(self.robot.footprint))
            shape.filter = pymunk.ShapeFilter(categories=ROBOT_CATEGORY)
            space.add(body, shape)
            self._pymunk_parts = (space, body, shape)
        return self._pymunk_parts

    @property
    def space(self) -> pymunk.Space:
        """The world in pymunk: static obstacles plus the robot's kinematic footprint body."""
        return self._pymunk()[0]

    @property
    def robot_body(self) -> pymunk.Body:
        """Kinematic body carrying the footprint (see :meth:`place_robot`)."""
        return self._pymunk()[1]

    @property
    def robot_shape(self) -> pymunk.Poly:
        """The footprint box (category :data:`ROBOT_CATEGORY`)."""
        return self._pymunk()[2]

    def place_robot(self, x: float, y: float, phi: float) -> None:
        """Move the pymunk footprint body to pose (x, y, phi)."""
        body = self.robot_body
        body.position = (x, y)
        body.angle = phi
        self.space.reindex_shapes_for_body(body)

    def collides_pymunk(self, x: float, y: float, phi: float) -> bool:
        """Reference for :meth:`collides` through pymunk's shape query (~150 µs; moves the body)."""
        self.place_robot(x, y, phi)
        hits = self.space.shape_query(self.robot_shape)
        return any(h.shape.filter.categories & WORLD_CATEGORY for h in hits)


class _BoxTest:
    """Separating-axis overlap tests of one oriented box (half sizes a, b) against many
    obstacles at once, written as two small matrix products per obstacle kind.

    Segment rows ``Mx My Hx Hy nx ny o 1`` (midpoint M, half vector H, unit normal n, o = n·M):
    with the box centre C and axes U, V, the matrix W gives G = |row @ W| =
    |(M-C)·U|, |(M-C)·V|, |H·U|, |H·V|, |n·U|, |n·V|, |n·C - o|, and they overlap iff
    G0 <= a + G2, G1 <= b + G3 and G6 <= a G4 + b G5. Square rows ``x y 1`` (half side h):
    Z = |row @ N| = |x - Cx|, |y - Cy|, |(q-C)·U|, |(q-C)·V|, and they overlap iff Z <= r.
    W, N and r are linear in (cos, sin, C, C·U, C·V, 1, |cos|, |sin|): one product of a
    constant tensor with that vector fills them all (views of one buffer).
    """

    def __init__(self, a: float, b: float, h: float) -> None:
        #  v = (c, s, Cx, Cy, Cu, Cv, 1, |c|, |s|)
        C, S, CX, CY, CU, CV, ONE, AC, AS = range(9)
        t = np.zeros((56 + 12 + 4, 9))

        def w(i: int, j: int, k: int, coef: float = 1.0) -> None:
            t[i * 7 + j, k] += coef

        for i, j in ((0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5)):
            w(i, j, C)
        for i, j in ((1, 0), (3, 2), (5, 4)):
            w(i, j, S)
        for i, j in ((0, 1), (2, 3), (4, 5)):
            w(i, j, S, -1.0)
        w(7, 0, CU, -1.0)
        w(7, 1, CV, -1.0)
        w(4, 6, CX)
        w(5, 6, CY)
        w(6, 6, ONE, -1.0)

        def n(i: int, j: int, k: int, coef: float = 1.0) -> None:
            t[56 + i * 4 + j, k] += coef

        n(0, 0, ONE)
        n(1, 1, ONE)
        n(2, 0, CX, -1.0)
        n(2, 1, CY, -1.0)
        n(0, 2, C)
        n(1, 2, S)
        n(2, 2, CU, -1.0)
        n(0, 3, S, -1.0)
        n(1, 3, C)
        n(2, 3, CV, -1.0)
        r = t[68:]
        r[0, [ONE, AC, AS]] = (h, a, b)
        r[1, [ONE, AS, AC]] = (h, a, b)
        r[2, [ONE, AC, AS]] = (a, h, h)
        r[3, [ONE, AC, AS]] = (b, h, h)
        self._t = t
        self._out = np.zeros(72)
        self._w = self._out[:56].reshape(8, 7)
        self._n = self._out[56:68].reshape(3, 4)
        self._r = self._out[68:]
        # Rows of the segment conditions as (G @ k >= k0); the 4th, always-true column pads
        # each row of booleans to one 4-byte word for _any_row_all.
        self._k = np.zeros((7, 4))
        self._k[[0, 1], [0, 1]] = -1.0
        self._k[[2, 3], [0, 1]] = 1.0
        self._k[[4, 5, 6], [2, 2, 2]] = (a, b, -1.0)
        self._k0 = np.array([-a, -b, 0.0, -1.0])

    def set_pose(self, cx: float, cy: float, c: float, s: float) -> None:
        """Place the box: centre (cx, cy) [m], axis U = (c, s) (world frame)."""
        cu, cv = cx * c + cy * s, cy * c - cx * s
        v = np.array((c, s, cx, cy, cu, cv, 1.0, abs(c), abs(s)))
        np.matmul(self._t, v, out=self._out)

    def hits_segments(self, rows: FloatArray) -> bool:
        return _any_row_all(np.abs(rows @ self._w) @ self._k >= self._k0)

    def hits_squares(self, rows: FloatArray) -> bool:
        return _any_row_all(np.abs(rows @ self._n) <= self._r)


def _any_row_all(b: NDArray[np.bool_]) -> bool:
    """``b.all(axis=1).any()`` for a C-contiguous (P, 4) boolean array, in two cheap numpy
    calls: each row is one 4-byte word, all true exactly when it equals 0x01010101."""
    return bool((b.view(np.uint32) == 0x01010101).any())


def _perimeter(x0: float, x1: float, y0: float, y1: float, step: float) -> FloatArray:
    """Points along the outline of box [x0, x1] × [y0, y1], corners included, spacing ≤ step."""
    corners = np.array([[x1, y0], [x1, y1], [x0, y1], [x0, y0], [x1, y0]])
    parts = []
    for a, b in itertools.pairwise(corners):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        t = np.arange(n)[:, None] / n
        parts.append(a + t * (b - a))
    return np.concatenate(parts)


def _fmt(pose: Pose) -> str:
    return f"({pose[0]:.3f} m, {pose[1]:.3f} m, {math.degrees(pose[2]):.1f}°)"


def start_pose(source: MapData | World, override: Pose | None = None) -> tuple[Pose, str]:
    """Where the robot starts, and a message saying why.

    In order: ``override``; else the map's first ``RobotHome``; else, like MobileSim, the centre
    of the map's bounding box (heading 0) if the footprint's bounding circle plus
    :data:`START_MARGIN` is free there; else the grid node nearest that centre with that much
    free space around it. Raises TeleopError if the map has no such place.
    """
    data = source.map if isinstance(source, World) else source
    if override is not None:
        return override, f"start pose {_fmt(override)} as requested"
    if data.home is not None:
        return data.home, f"start pose {_fmt(data.home)} from the RobotHome of {data.name}"
    world = source if isinstance(source, World) else World(data)
    x0, y0, x1, y1 = data.bounds
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    radius = world.robot.bounding_radius + START_MARGIN
    if world.is_free_point(cx, cy, radius):
        pose: Pose = (cx, cy, 0.0)
        return pose, f"no RobotHome in {data.name}: start pose {_fmt(pose)} at the map centre"
    found = world.grid.nearest_free_node(cx, cy, radius)
    if found is None:
        raise TeleopError(
            f"no RobotHome in {data.name} and no free place for the robot: give a start pose"
        )
    pose = (found[0], found[1], 0.0)
    return pose, (
        f"no RobotHome in {data.name}: start pose {_fmt(pose)}, the free point nearest the "
        f"map centre ({cx:.3f} m, {cy:.3f} m)"
    )
