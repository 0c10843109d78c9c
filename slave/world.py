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

import itertools
import math

import numpy as np
import pymunk
from numpy.typing import NDArray

from common.errors import TeleopError
from common.world.grid import DistanceGrid, IntArray
from common.world.grid_cache import distance_grid
from common.world.mapfile import FloatArray, MapData, Pose
from common.world.obstacles import (
    RUN_MAX,
    Obstacles,
    merge_squares,
    point_segment_distance,
)
from common.world.robot import RobotParams

WORLD_CATEGORY = 0b01
"""pymunk collision category of the map's shapes."""
ROBOT_CATEGORY = 0b10
"""pymunk collision category of the robot footprint (rays must not hit it)."""
NEAR_BAND = 0.03
"""Below this grid clearance [m], :meth:`World.clearance` computes the distance exactly."""
START_MARGIN = 0.1
"""Extra free space around the footprint's bounding circle for a fallback start pose [m]."""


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
        near = point_segment_distance(centre[:, 0], centre[:, 1], seg[owner])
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
        self.grid = distance_grid(self.obstacles, grid_spacing, pad)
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
            d = point_segment_distance(corners[:, 0:1], corners[:, 1:2], seg[None])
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
