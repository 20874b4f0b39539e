"""The standing crop of a field on a square grid: what the headers cut and the wheels run over.

A cell is standing crop until a header's cutter bar passes over it; its grain (yield times
cell area) then goes into that combine's tank, so the harvested mass is exactly the sum
over cut cells. Wheels moving over a standing cell run over crop (their track length times
the tyre width, in m^2); every cell a wheel touches is trafficked (compaction).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import shapely


class CropGrid:
    """Standing crop on cells of ``cell_m`` metres from ``origin`` (the lower-left corner).

    Args:
        origin: (x0, y0) of cell (0, 0)'s lower-left corner [m].
        cell_m: cell side [m].
        inside: (ny, nx) bool, the cells in the field (standing at reset).
        yield_kg_m2: (ny, nx) grain yield of each cell [kg/m^2].
        blocked: (ny, nx) bool, cells no vehicle may enter (holes: ponds, poles, wet
            spots; off the grid is blocked too); default none.
    """

    def __init__(
        self,
        origin,
        cell_m: float,
        inside: np.ndarray,
        yield_kg_m2: np.ndarray,
        blocked: np.ndarray | None = None,
    ):
        inside = np.asarray(inside, bool)
        yields = np.asarray(yield_kg_m2, float)
        if inside.ndim != 2 or yields.shape != inside.shape:
            raise ValueError(
                f"inside and yield_kg_m2 must be 2-D of one shape, got {inside.shape} and "
                f"{yields.shape}"
            )
        if not (math.isfinite(cell_m) and cell_m > 0.0):
            raise ValueError(f"cell_m must be a positive number [m], got {cell_m!r}")
        if not np.isfinite(yields[inside]).all() or (yields[inside] < 0.0).any():
            raise ValueError("yield_kg_m2 must be finite and >= 0 in every field cell")
        self.x0, self.y0 = (float(v) for v in origin)
        self.cell_m = float(cell_m)
        self.cell_area_m2 = self.cell_m**2
        self.shape = inside.shape
        self._inside = inside.ravel()
        self._cell_kg = np.where(inside, yields, 0.0).ravel() * self.cell_area_m2
        self.field_area_m2 = float(self._inside.sum()) * self.cell_area_m2
        self.total_kg = float(self._cell_kg.sum())
        self.blocked = np.zeros(inside.shape, bool) if blocked is None else np.asarray(blocked)
        self._open = np.append(~self.blocked.ravel(), False)  # open_points'; last: off grid
        self._bars: dict[tuple[float, float], list[float]] = {}
        self.reset()

    @classmethod
    def from_polygon(
        cls,
        polygon: shapely.Polygon | shapely.MultiPolygon,
        yield_kg_m2: float | Callable[[np.ndarray, np.ndarray], np.ndarray],
        cell_m: float = 1.0,
        margin_m: float = 0.0,
    ) -> CropGrid:
        """The grid of a field polygon and ``margin_m`` round it (the field edge, where
        vehicles may drive): crop in the cells whose centre is inside the polygon; its
        holes blocked; ``yield_kg_m2`` a constant or a function of cell-centre coordinates
        (x, y) [m] (arrays)."""
        x0, y0, x1, y1 = polygon.bounds
        x0, y0, x1, y1 = x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m
        nx, ny = math.ceil((x1 - x0) / cell_m), math.ceil((y1 - y0) / cell_m)
        xs = x0 + cell_m * (np.arange(nx) + 0.5)
        ys = y0 + cell_m * (np.arange(ny) + 0.5)
        gx, gy = np.meshgrid(xs, ys)
        inside = shapely.contains_xy(polygon, gx, gy)
        parts = getattr(polygon, "geoms", [polygon])
        filled = shapely.unary_union([shapely.Polygon(p.exterior) for p in parts])
        blocked = shapely.contains_xy(filled, gx, gy) & ~inside
        if callable(yield_kg_m2):
            yields = np.asarray(yield_kg_m2(gx, gy), float)
        else:
            yields = np.full(inside.shape, float(yield_kg_m2))
        return cls((x0, y0), cell_m, inside, yields, blocked)

    def reset(self) -> None:
        """Every field cell standing again; the tallies at zero."""
        self._standing = self._inside.copy()
        # free_points' cells, cut updates it; one more, never free, for the cells off the grid
        self._free = np.append(~self._standing & ~self.blocked.ravel(), False)
        self._trafficked = np.zeros_like(self._inside)
        self.cut_cells = 0
        self.harvested_kg = 0.0
        self.crop_run_over_m2 = 0.0

    @property
    def harvested_area_m2(self) -> float:
        """Area of the cut cells [m^2]."""
        return self.cut_cells * self.cell_area_m2

    @property
    def trafficked_area_m2(self) -> float:
        """Area of the field cells a wheel has touched [m^2] (at the grid's resolution)."""
        return float((self._trafficked & self._inside).sum()) * self.cell_area_m2

    def standing(self) -> np.ndarray:
        """(ny, nx) bool: the cells still standing."""
        return self._standing.reshape(self.shape)

    def free_points(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool: whether each point (k, 2) [m] is on the grid, off standing crop and
        off holes."""
        xy = np.asarray(points, float)
        return self._free[self.cells(xy[:, 0], xy[:, 1])]

    def open_points(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool: whether each point (k, 2) [m] is on the grid and off holes (standing
        crop or not)."""
        xy = np.asarray(points, float)
        return self._open[self.cells(xy[:, 0], xy[:, 1])]

    def free_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`free_points` of the points of coordinates ``x``, ``y`` (arrays of one
        shape) [m], in that shape."""
        return self._free[self.cells(x, y)]

    def cells(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat index of the cell under each point of coordinates ``x``, ``y`` (arrays of one
        shape) [m], -1 off the grid: what :meth:`free_cells` reads (points that stay put
        need locating once)."""
        fx, fy = x - self.x0, y - self.y0
        if self.cell_m != 1.0:  # (a division by 1 changes nothing)
            fx /= self.cell_m
            fy /= self.cell_m
        ix = np.floor(fx, out=fx).astype(np.int64)
        cells = np.floor(fy, out=fy).astype(np.int64)
        ny, nx = self.shape
        # as unsigned, a negative index is huge: one comparison per axis
        off = ix.view(np.uint64) >= nx
        off |= cells.view(np.uint64) >= ny
        cells *= nx
        cells += ix
        cells[off] = -1
        return cells

    def free_cells(self, cells: np.ndarray) -> np.ndarray:
        """Whether each of :meth:`cells` is on the grid, off standing crop and off holes
        now."""
        return self._free[cells]

    def cut(self, pose0, pose1, front: float, half_width: float) -> float:
        """Cut the cells under a cutter bar ``front`` metres ahead of a combine pose, ``2 *
        half_width`` wide, as it moves from ``pose0`` to ``pose1`` (x, y, theta); returns
        their grain [kg]. The bar is sampled every half cell across and along the move."""
        step = 0.5 * self.cell_m
        across = self._bars.get((half_width, step))
        if across is None:
            n = math.ceil(2.0 * half_width / step) + 1
            across = np.linspace(-half_width, half_width, n).tolist()
            self._bars[half_width, step] = across
        moved = math.hypot(pose1[0] - pose0[0], pose1[1] - pose0[1])
        # The bar's samples x + c front - s a, y + s front + c a, in plain floats (a few
        # dozen points a call, most often one row: faster than numpy on arrays this small).
        n = math.ceil(moved / step)
        xa, ya, ta = (float(v) for v in pose0)
        dx, dy, dt = float(pose1[0]) - xa, float(pose1[1]) - ya, float(pose1[2]) - ta
        x0, y0, cell = self.x0, self.y0, self.cell_m
        ny, nx = self.shape
        standing, new = self._standing, set()
        for k in range(1, n + 1):
            f = k / n
            x, y, th = xa + f * dx, ya + f * dy, ta + f * dt
            c, s = math.cos(th), math.sin(th)
            bx, by, ux, uy = x + c * front, y + s * front, -s, c
            for a in across:
                ix = math.floor((bx + ux * a - x0) / cell)
                iy = math.floor((by + uy * a - y0) / cell)
                if 0 <= ix < nx and 0 <= iy < ny and standing[iy * nx + ix]:
                    new.add(iy * nx + ix)
        if not new:
            return 0.0
        cells = np.array(sorted(new))  # np.unique's order: the grain sums as before
        self._standing[cells] = False
        self._free[cells] = ~self.blocked.ravel()[cells]
        self.cut_cells += cells.size
        kg = float(self._cell_kg[cells].sum())
        self.harvested_kg += kg
        return kg

    def first_cuts(
        self, poses: np.ndarray, front: float, half_width: float, chunk: int = 20000
    ) -> tuple[np.ndarray, np.ndarray]:
        """The cells a cutter bar (as :meth:`cut`) covers along ``poses`` (n, 3), each once:
        (cells, index of the first pose that covers it), in pose order; poses closer than
        half a cell apart miss no cell. Cuts nothing (``chunk`` poses at a time)."""
        step = 0.5 * self.cell_m
        across = np.linspace(-half_width, half_width, math.ceil(2.0 * half_width / step) + 1)
        parts_cells, parts_pose = [], []
        for k0 in range(0, len(poses), chunk):
            x, y, th = (np.asarray(poses[k0 : k0 + chunk], float)[:, d : d + 1] for d in range(3))
            c, s = np.cos(th), np.sin(th)
            cells = self.cells(x + c * front - s * across, y + s * front + c * across).ravel()
            pose_of = k0 + np.repeat(np.arange(len(x)), across.size)
            on = cells >= 0
            cells, first = np.unique(cells[on], return_index=True)
            parts_cells.append(cells)
            parts_pose.append(pose_of[on][first])
        cells, pose = np.concatenate(parts_cells), np.concatenate(parts_pose)
        order = np.argsort(pose, kind="stable")  # chunks in pose order: the first wins below
        cells, pose = cells[order], pose[order]
        _, first = np.unique(cells, return_index=True)
        first.sort()
        return cells[first], pose[first]

    def standing_kg(self, cells: np.ndarray) -> np.ndarray:
        """Grain [kg] standing in each of ``cells`` (flat indices) now; 0 where cut."""
        return np.where(self._standing[cells], self._cell_kg[cells], 0.0)

    def traffic(self, before, after, tyre_width_m: float) -> None:
        """Wheels moved from ``before`` to ``after`` (k (x, y) pairs each) [m]: the cells
        under their track midpoints are trafficked, and where those cells stand, the track
        length times the tyre width is crop run over. (A handful of wheels: plain floats
        beat numpy here.)"""
        x0, y0, cell = self.x0, self.y0, self.cell_m
        ny, nx = self.shape
        standing, trafficked = self._standing, self._trafficked
        dx, dy = [], []
        for (xa, ya), (xb, yb) in zip(before, after, strict=True):
            ix = math.floor((0.5 * (xa + xb) - x0) / cell)
            iy = math.floor((0.5 * (ya + yb) - y0) / cell)
            if 0 <= ix < nx and 0 <= iy < ny:
                k = iy * nx + ix
                trafficked[k] = True
                if standing[k]:
                    dx.append(xb - xa)
                    dy.append(yb - ya)
        if dx:
            length = np.hypot(dx, dy)  # numpy's hypot, as the totals have always used
            self.crop_run_over_m2 += float(length.sum()) * tyre_width_m
