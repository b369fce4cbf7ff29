"""The known map as a certainty grid with its obstacles, precomputed once (docs/algorithms.md §2).

Sources: J. Borenstein, Y. Koren, "Real-time obstacle avoidance for fast mobile robots", IEEE
Trans. SMC 19(5), 1989 (certainty grid); the dissertation this project reproduces (§II.C,
§III.A; see docs/fidelity.md): the lab as a binary grid whose obstacles have centres of mass.

Rasterization. The grid covers the free-space bounds and every shape (so the outer walls, 0.2 m
thick in ``lab``), snapped to the cell size, plus one ring of cells outside that is occupied:
everything outside the map counts as an obstacle. A cell is occupied when its centre lies inside
a shape; a shape thinner than two cells (a convex polygon whose width is < 2 cells, a circle of
radius < 1 cell) also marks every cell its boundary touches, so it cannot slip between centres.

Precomputed once per map (scipy.ndimage):
- the Euclidean distance transform with indices: for every cell, its nearest occupied cell;
  for every occupied cell, its nearest free cell (the way out, see ``escape``);
- obstacles = 8-connected components of occupied cells (``ndimage.label``), each with its cell
  centres, unit-weight centre of mass, its own nearest-cell index field and a ``border`` flag
  (the component touches the grid border: the outer walls, with whatever is attached to them).

Border components and the centre-of-mass force (our decision): the wall ring's centre of mass is
the middle of the room, so a force away from it would push the robot towards the walls, not away
from an obstacle. Planners therefore skip ``border`` components in the centre-of-mass force and in
the choice of "the obstacle in the way"; the walls still repel through their nearest cells.
(In ``lab`` the gutters touch the top wall and belong to the wall ring; the cell and its
protuberance form the one non-border obstacle.)

Lookups are nearest-cell, not bilinear: the cell containing p gives (from the precomputed index)
the occupied cell nearest to that cell's centre, and the distance is then exact from p to that
cell's square, so it is continuous in p within a cell and matches the true distance to
grid-aligned shapes; the error elsewhere is below one cell. A point in an occupied cell, or
outside the grid, is at distance 0 and is its own nearest occupied point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

_EPS = 1e-6  # [m] slack for snapping bounds to cells and for nudging boundary samples inside


@dataclass(frozen=True, eq=False)
class Component:
    """One obstacle: an 8-connected set of occupied cells."""

    index: int  # position in KnownMap.components
    xy: np.ndarray  # (2, K) cell centres, x row then y row [m]
    rim: np.ndarray  # (2, R) centres of the cells with a 4-neighbour outside the component [m]
    center: tuple[float, float]  # unit-weight centre of mass [m]
    border: bool  # touches the grid border (outer walls): no centre-of-mass force
    nearest_flat: np.ndarray  # (rows * cols,) flat index of this component's cell nearest each cell

    @property
    def xs(self) -> np.ndarray:
        return self.xy[0]

    @property
    def ys(self) -> np.ndarray:
        return self.xy[1]

    @property
    def size(self) -> int:
        return int(self.xy.shape[1])

    def weighted_center(self, p: tuple[float, float], u: tuple[float, float]) -> tuple[float, float]:
        """Centre of mass with variable weights w = 1 + distance [m] of the cell from the line
        through p along the unit vector u (the line of the attraction force) [paper; weight form
        our choice]: cells far from that line weigh more. Vectorized over the component's cells:
        with a_i = |distance|, Σ w x = Σ x + a @ x, so two mat-vec products do it.
        """
        px, py = p
        ux, uy = u
        a = np.array((uy, -ux)) @ self.xy  # signed distance from the line, plus a constant [m]
        a -= px * uy - py * ux
        np.abs(a, out=a)
        sx, sy = self.xy @ a
        n = self.xy.shape[1]
        total = n + float(a.sum())
        return (self._sum[0] + float(sx)) / total, (self._sum[1] + float(sy)) / total

    @property
    def _sum(self) -> tuple[float, float]:
        cached = self.__dict__.get("_s")
        if cached is None:
            cached = (float(self.xy[0].sum()), float(self.xy[1].sum()))
            self.__dict__["_s"] = cached  # frozen: a derived cache, written once
        return cached


@dataclass(frozen=True, eq=False)
class KnownMap:
    """A certainty grid: ``occupancy[i, j]`` is the cell of row i (y) and column j (x)."""

    origin: tuple[float, float]  # lower-left corner of cell (0, 0) [m]
    cell: float  # cell side [m]
    bounds: tuple[float, float, float, float]  # free-space bounds as given (xmin, ymin, xmax, ymax) [m]
    occupancy: np.ndarray  # (rows, cols) bool
    labels: np.ndarray  # (rows, cols) int: 0 free, k + 1 for components[k]
    distance: np.ndarray  # (rows, cols) centre-to-centre distance to the nearest occupied cell [m]
    components: tuple[Component, ...]
    nearest_flat: np.ndarray  # (rows * cols,) flat index of the nearest occupied cell
    free_flat: np.ndarray  # (rows * cols,) flat index of the nearest free cell
    # (x0 [m], y0 [m], cell [m], rows, cols, nearest_flat as a list): set in __post_init__
    _lut: tuple[float, float, float, int, int, list[int]] = field(init=False, repr=False)

    @classmethod
    def from_dict(cls, d: Mapping[str, object], cell: float = 0.1) -> KnownMap:
        """Rasterize the known map as sent over the network (see ``MapGeometry.known``):
        ``{"bounds": [xmin, ymin, xmax, ymax], "polygons": [[[x, y], ...], ...] (convex, ccw),
        "circles": [[x, y, r], ...]}`` [m], with cells of ``cell`` [m].
        """
        if not cell > 0:
            raise ValueError(f"cell size must be > 0, got {cell!r}")
        bounds = tuple(float(v) for v in d["bounds"])  # type: ignore[attr-defined]
        if len(bounds) != 4 or not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
            raise ValueError(f"known map bounds must be [xmin, ymin, xmax, ymax], got {d['bounds']!r}")
        polys = [np.asarray(p, dtype=float).reshape(-1, 2) for p in d.get("polygons", [])]  # type: ignore[attr-defined]
        circles = [tuple(float(v) for v in c) for c in d.get("circles", [])]  # type: ignore[attr-defined]
        xs = [bounds[0], bounds[2], *(v for p in polys for v in p[:, 0])]
        ys = [bounds[1], bounds[3], *(v for p in polys for v in p[:, 1])]
        for x, y, r in circles:
            xs += [x - r, x + r]
            ys += [y - r, y + r]
        j0 = math.floor(min(xs) / cell + _EPS) - 1  # one occupied ring outside
        i0 = math.floor(min(ys) / cell + _EPS) - 1
        cols = math.ceil(max(xs) / cell - _EPS) + 1 - j0
        rows = math.ceil(max(ys) / cell - _EPS) + 1 - i0
        origin = (round(j0 * cell, 12), round(i0 * cell, 12))
        occ = _rasterize(polys, circles, origin, cell, rows, cols)
        return cls.from_occupancy(occ, origin, cell, bounds)

    @classmethod
    def from_occupancy(
        cls,
        occupancy: np.ndarray,
        origin: tuple[float, float],
        cell: float,
        bounds: tuple[float, float, float, float] | None = None,
    ) -> KnownMap:
        """Precompute every field from a boolean grid (rows = y, cols = x)."""
        from scipy import ndimage  # here: agents load the fields from agents.fieldcache instead

        occ = np.asarray(occupancy, dtype=bool).copy()
        rows, cols = occ.shape
        if bounds is None:
            bounds = (origin[0], origin[1], origin[0] + cols * cell, origin[1] + rows * cell)
        if occ.all():
            raise ValueError("the known map has no free cell")
        flat = lambda idx: (idx[0] * cols + idx[1]).ravel().astype(np.int32)  # noqa: E731
        if occ.any():
            dist, idx = ndimage.distance_transform_edt(~occ, return_indices=True)
            nearest = flat(idx)
        else:  # nothing occupied: every cell is its own "nearest", never used (distance is inf)
            dist, nearest = np.full(occ.shape, np.inf), np.arange(occ.size, dtype=np.int32)
        _, fidx = ndimage.distance_transform_edt(occ, return_indices=True)
        labels, n = ndimage.label(occ, structure=np.ones((3, 3), dtype=int))
        edge = np.zeros_like(occ)
        edge[[0, -1], :] = True
        edge[:, [0, -1]] = True
        comps = []
        for k in range(n):
            mask = labels == k + 1
            ii, jj = np.nonzero(mask)
            cx = origin[0] + (jj + 0.5) * cell
            cy = origin[1] + (ii + 0.5) * cell
            _, kidx = ndimage.distance_transform_edt(~mask, return_indices=True)
            rim = mask & ~ndimage.binary_erosion(mask, border_value=0)
            ri, rj = np.nonzero(rim)
            comps.append(
                Component(
                    index=k,
                    xy=np.ascontiguousarray(np.vstack([cx, cy]), dtype=float),
                    rim=np.vstack([origin[0] + (rj + 0.5) * cell, origin[1] + (ri + 0.5) * cell]),
                    center=(float(cx.mean()), float(cy.mean())),
                    border=bool((mask & edge).any()),
                    nearest_flat=flat(kidx),
                )
            )
        for a in (occ, labels, dist):
            a.setflags(write=False)
        return cls(
            origin=(float(origin[0]), float(origin[1])),
            cell=float(cell),
            bounds=tuple(float(b) for b in bounds),  # type: ignore[arg-type]
            occupancy=occ,
            labels=labels,
            distance=dist * cell,
            components=tuple(comps),
            nearest_flat=nearest,
            free_flat=flat(fidx),
        )

    # --- lookups (plain floats: a lookup is a few list/array reads) ---------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupancy.shape

    def __post_init__(self) -> None:
        rows, cols = self.occupancy.shape
        # Plain-Python copies for the scalar lookups (a list read is ~4x cheaper than ndarray.item).
        near = self.nearest_flat.tolist()
        self.__dict__["_lut"] = (self.origin[0], self.origin[1], self.cell, rows, cols, near)

    def index(self, p: Sequence[float]) -> int | None:
        """Flat index of the cell containing p, or None outside the grid."""
        x0, y0, cell, rows, cols, _ = self._lut
        j = math.floor((p[0] - x0) / cell)
        i = math.floor((p[1] - y0) / cell)
        if 0 <= i < rows and 0 <= j < cols:
            return i * cols + j
        return None

    def cell_center(self, k: int) -> tuple[float, float]:
        i, j = divmod(k, self.occupancy.shape[1])
        return self.origin[0] + (j + 0.5) * self.cell, self.origin[1] + (i + 0.5) * self.cell

    def occupied(self, p: Sequence[float]) -> bool:
        """True in an occupied cell or outside the grid."""
        k = self.index(p)
        return k is None or self._lut[5][k] == k  # an occupied cell is its own nearest

    def nearest(self, p: Sequence[float]) -> tuple[float, tuple[float, float]]:
        """(distance [m], nearest occupied point (x, y) [m]) from p; (0, p) if p is occupied."""
        x, y = float(p[0]), float(p[1])
        x0, y0, cell, rows, cols, near = self._lut
        j = math.floor((x - x0) / cell)
        i = math.floor((y - y0) / cell)
        if 0 <= i < rows and 0 <= j < cols:
            k = i * cols + j
            n = near[k]
            if n != k:
                return _box(x, y, n, x0, y0, cell, cols)
        return 0.0, (x, y)

    def component_nearest(self, p: Sequence[float], c: int) -> tuple[float, tuple[float, float]]:
        """As ``nearest`` but towards component ``c`` only."""
        k = self.index(p)
        if k is None:
            return 0.0, (float(p[0]), float(p[1]))
        x0, y0, cell, _, cols, _ = self._lut
        return _box(float(p[0]), float(p[1]), self.components[c].nearest_flat.item(k), x0, y0, cell, cols)

    def distances(self, points: np.ndarray) -> np.ndarray:
        """(N,) distance [m] from each of the (N, 2) points to the nearest occupied cell (vectorized
        ``nearest``: 0 in an occupied cell or outside the grid)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        rows, cols = self.occupancy.shape
        j = np.floor((pts[:, 0] - self.origin[0]) / self.cell).astype(np.int64)
        i = np.floor((pts[:, 1] - self.origin[1]) / self.cell).astype(np.int64)
        inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        k = np.where(inside, i * cols + j, 0)
        ni, nj = np.divmod(self.nearest_flat[k], cols)
        x0 = self.origin[0] + nj * self.cell
        y0 = self.origin[1] + ni * self.cell
        # np.clip is this (min of max) for finite values, at several times the call overhead
        dx = pts[:, 0] - np.minimum(np.maximum(pts[:, 0], x0), x0 + self.cell)
        dy = pts[:, 1] - np.minimum(np.maximum(pts[:, 1], y0), y0 + self.cell)
        free = inside & ~self.occupancy.ravel()[k]
        return np.where(free, np.hypot(dx, dy), 0.0)

    def component_distances(self, p: Sequence[float]) -> np.ndarray:
        """(len(components),) distance from p to each component [m]."""
        return np.array([self.component_nearest(p, c)[0] for c in range(len(self.components))])

    def escape(self, p: Sequence[float]) -> tuple[float, float]:
        """Unit vector from p towards the nearest free cell (out of an obstacle); outside the grid,
        towards the grid centre. (0, 0) if p is in a free cell."""
        k = self.index(p)
        if k is None:
            rows, cols = self.occupancy.shape
            tx = self.origin[0] + cols * self.cell / 2
            ty = self.origin[1] + rows * self.cell / 2
        elif self._lut[5][k] != k:
            return 0.0, 0.0
        else:
            tx, ty = self.cell_center(self.free_flat.item(k))
        dx, dy = tx - p[0], ty - p[1]
        n = math.hypot(dx, dy)
        return (dx / n, dy / n) if n > 0 else (0.0, 1.0)

    def window(self, p: Sequence[float], half: int) -> np.ndarray:
        """(2 half + 1, 2 half + 1) float occupancy centred on p's cell; outside the grid is 1."""
        rows, cols = self.occupancy.shape
        jc = math.floor((p[0] - self.origin[0]) / self.cell)
        ic = math.floor((p[1] - self.origin[1]) / self.cell)
        i0, i1, j0, j1 = ic - half, ic + half + 1, jc - half, jc + half + 1
        occ = self._occ_float
        if i0 >= 0 and j0 >= 0 and i1 <= rows and j1 <= cols:
            return occ[i0:i1, j0:j1]
        out = np.ones((2 * half + 1, 2 * half + 1))
        a0, a1, b0, b1 = max(i0, 0), min(i1, rows), max(j0, 0), min(j1, cols)
        if a0 < a1 and b0 < b1:
            out[a0 - i0 : a1 - i0, b0 - j0 : b1 - j0] = occ[a0:a1, b0:b1]
        return out

    @property
    def _occ_float(self) -> np.ndarray:
        cached = self.__dict__.get("_occf")
        if cached is None:
            cached = self.occupancy.astype(float)
            self.__dict__["_occf"] = cached  # frozen: a derived cache, written once
        return cached


def _box(
    x: float, y: float, k: int, x0: float, y0: float, cell: float, cols: int
) -> tuple[float, tuple[float, float]]:
    """Distance [m] from (x, y) to the square of cell k, and the nearest point of that square."""
    i, j = divmod(k, cols)
    ax = x0 + j * cell
    ay = y0 + i * cell
    qx = ax if x < ax else (ax + cell if x > ax + cell else x)
    qy = ay if y < ay else (ay + cell if y > ay + cell else y)
    return math.hypot(x - qx, y - qy), (qx, qy)


def _rasterize(
    polys: list[np.ndarray],
    circles: list[tuple[float, ...]],
    origin: tuple[float, float],
    cell: float,
    rows: int,
    cols: int,
) -> np.ndarray:
    occ = np.zeros((rows, cols), dtype=bool)
    occ[[0, -1], :] = True  # the ring outside the map
    occ[:, [0, -1]] = True
    xc = origin[0] + (np.arange(cols) + 0.5) * cell
    yc = origin[1] + (np.arange(rows) + 0.5) * cell

    def span(lo: float, hi: float, o: float, n: int) -> slice:
        return slice(max(math.floor((lo - o) / cell) - 1, 0), min(math.ceil((hi - o) / cell) + 1, n))

    def mark(points: np.ndarray) -> None:
        j = np.floor((points[:, 0] - origin[0]) / cell).astype(int)
        i = np.floor((points[:, 1] - origin[1]) / cell).astype(int)
        ok = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        occ[i[ok], j[ok]] = True

    for poly in polys:
        if len(poly) < 3:
            raise ValueError(f"a polygon needs at least 3 points, got {poly.tolist()!r}")
        sj = span(poly[:, 0].min(), poly[:, 0].max(), origin[0], cols)
        si = span(poly[:, 1].min(), poly[:, 1].max(), origin[1], rows)
        X, Y = np.meshgrid(xc[sj], yc[si])
        inside = np.ones(X.shape, dtype=bool)
        nxt = np.roll(poly, -1, axis=0)
        for (x0, y0), (x1, y1) in zip(poly, nxt, strict=True):
            inside &= (x1 - x0) * (Y - y0) - (y1 - y0) * (X - x0) >= 0  # left of every ccw edge
        occ[si, sj] |= inside
        if _width(poly) < 2 * cell:
            mark(_boundary_samples(poly, cell))
    for x, y, r in circles:
        sj = span(x - r, x + r, origin[0], cols)
        si = span(y - r, y + r, origin[1], rows)
        X, Y = np.meshgrid(xc[sj], yc[si])
        occ[si, sj] |= (X - x) ** 2 + (Y - y) ** 2 <= r * r
        if r < cell:
            a = np.linspace(0, 2 * math.pi, max(8, math.ceil(8 * r / cell)), endpoint=False)
            rr = max(r - _EPS, 0.0)
            mark(np.column_stack([x + rr * np.cos(a), y + rr * np.sin(a)]))
            mark(np.array([[x, y]]))
    return occ


def _width(poly: np.ndarray) -> float:
    """Minimum width of a convex polygon [m] (over its edge normals)."""
    best = math.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        n = math.hypot(*e)
        if n > 0:
            best = min(best, float(np.max(np.abs((poly - a) @ np.array([-e[1], e[0]]) / n))))
    return best


def _boundary_samples(poly: np.ndarray, cell: float) -> np.ndarray:
    """Points along the edges every cell / 4, nudged towards the centroid so that an edge lying on a
    cell boundary marks the cell inside the shape."""
    c = poly.mean(axis=0)
    out = [c[None, :]]
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        n = max(2, math.ceil(4 * math.hypot(*(b - a)) / cell) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = a + t * (b - a)
        v = c - pts
        norm = np.hypot(v[:, 0], v[:, 1])[:, None]
        out.append(pts + _EPS * np.divide(v, norm, out=np.zeros_like(v), where=norm > 0))
    return np.concatenate(out)
