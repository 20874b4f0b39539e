"""Top-down pygame drawing of the GrainCart world, north up, following the formation.

Drawn to scale from the vehicles' ``outline()``: the combine's path, the combine (body and
header), its auger from the tank to the spout, the tractor, the cart (bin and tongue) and
the bin's spout circle; bars for the tank and cart fill; the simulated time and grain
totals; a scale bar and a legend of the vehicles and the spout's states. Works
without a display (a ``pygame.Surface``); ``human`` mode opens a window, off-screen where
there is no display.

:class:`FleetRenderer` draws a whole field of the fleet world instead: the standing crop and
the harvested ground, holes, trucks, every combine, tractor and cart, and a side panel of
each machine's state.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import gymnasium
import numpy as np

from graincart.envs.world import TrackTable, WorldState
from graincart.vehicles import VehicleSet

FIELD = (196, 178, 122)
GRID = (181, 163, 108)
PATH = (150, 128, 80)
COMBINE = (54, 124, 43)
HEADER = (222, 184, 36)
TRACTOR = (176, 42, 32)
CART = (52, 84, 150)
GRAIN = (232, 196, 82)
AUGER = (90, 90, 90)
OUTLINE = (25, 25, 25)
TEXT = (20, 20, 20)
SPOUT = {"transfer": (40, 160, 40), "spill": (210, 30, 30), "idle": (25, 25, 25)}
STUBBLE = (232, 222, 184)
EDGE = (150, 168, 118)
WATER = (128, 176, 214)
TRUCK = (70, 70, 70)
AGENT = (214, 38, 196)
PANEL = (246, 246, 242)
_KEY = (255, 0, 255)  # colour key: the cells that are not standing crop
_HEADLESS_DRIVERS = ("dummy", "offscreen")
_warned_headless = False
VIEW_REACHES = 6.0
"""The view spans this many auger reaches (|combine.spout_y|), about 40 m full-scale."""


def _no_display() -> bool:
    """True on a Linux/BSD machine with neither an X11 nor a Wayland display."""
    unix = sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd"))
    return unix and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _open_window(pygame, size: tuple[int, int]):
    """The ``human`` window. Without a display it is off-screen (SDL's "dummy" video driver),
    as Gymnasium's classic-control envs do, and one warning per process says so."""
    global _warned_headless
    if _no_display():
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        pygame.display.init()
        window = pygame.display.set_mode(size)
    except pygame.error as exc:
        pygame.display.quit()
        raise RuntimeError(
            f"render_mode='human' cannot open a window ({exc}); use render_mode='rgb_array'"
        ) from exc
    driver = pygame.display.get_driver()
    if driver in _HEADLESS_DRIVERS and not _warned_headless:
        _warned_headless = True
        gymnasium.logger.warn(
            f"no display: render_mode='human' draws to an off-screen window (SDL video "
            f"driver {driver!r}); use render_mode='rgb_array' to get the frames"
        )
    return window


def _font_file() -> str:
    """DejaVu Sans, shipped with matplotlib: pygame's bundled default font is spaced badly at
    small sizes ("collision s")."""
    import matplotlib

    return str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf")


def _box(half_length: float, half_width: float) -> np.ndarray:
    """(4, 2) corners of a rectangle centred on the origin [m]."""
    return np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * (half_length, half_width)


class _Canvas:
    """What both renderers draw with: a pygame ``surface`` of ``size`` pixels showing the
    world around ``_centre`` [m] at ``px_per_m``, a font and a ``view_m`` wide view."""

    def rgb_array(self) -> np.ndarray:
        """The last frame as (height, width, 3) uint8."""
        return np.transpose(self._pg.surfarray.array3d(self.surface), (1, 0, 2)).copy()

    def close(self) -> None:
        if self.window is not None:
            self._pg.display.quit()
            self.window = None

    def _screen(self, xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) [m] to pixels (N, 2), y up."""
        w, h = self.size
        return np.c_[
            w / 2 + (xy[:, 0] - self._centre[0]) * self.px_per_m,
            h / 2 - (xy[:, 1] - self._centre[1]) * self.px_per_m,
        ]

    def _polygon(self, corners: np.ndarray, pose, fill, width: int = 0) -> None:
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        world = corners @ np.array([[c, s], [-s, c]]) + (x, y)
        points = self._screen(world).tolist()
        if width:
            self._pg.draw.lines(self.surface, fill, False, points, width)
        else:
            self._pg.draw.polygon(self.surface, fill, points)
            self._pg.draw.aalines(self.surface, OUTLINE, True, points)

    def _cart(self, pose, fill: float, tongue_px: int) -> None:
        """A grain cart at ``pose`` (axle x, y, theta) with ``fill`` of its capacity, heaped
        from the rear of the bin."""
        cart = self.vehicles.cart
        outline = cart.outline()
        self._polygon(outline["tongue"], pose, OUTLINE, width=tongue_px)
        self._polygon(outline["bin"], pose, CART)
        if fill > 0:
            rear, half = cart.bin_center_x - cart.bin_length / 2, 0.4 * cart.bin_width
            front = rear + min(fill, 1.0) * cart.bin_length
            grain = np.array([[front, half], [rear, half], [rear, -half], [front, -half]])
            self._polygon(grain, pose, GRAIN)

    def _text(self, text: str, at: tuple[float, float], right: bool = False) -> None:
        """``text`` with its top-left (or, ``right``, top-right) corner at ``at`` [px]."""
        image = self._font.render(text, True, TEXT)
        x = at[0] - image.get_width() if right else at[0]
        self.surface.blit(image, (x, at[1]))

    def _scale_length(self) -> float:
        """The scale bar's length [m]: 1, 2 or 5 times a power of ten, near a fifth of the view."""
        target = self.view_m / 5.0
        power = 10.0 ** math.floor(math.log10(target))
        return max(k * power for k in (1.0, 2.0, 5.0) if k * power <= target)

    def _scale_bar(self) -> None:
        """A bar of :attr:`_scale_m` metres in the bottom-left corner, labelled."""
        pg, surf = self._pg, self.surface
        length = self._scale_m * self.px_per_m
        x, y = 12, self.size[1] - 14
        pg.draw.line(surf, OUTLINE, (x, y), (x + length, y), 3)
        for tick in (x, x + length / 2, x + length):
            pg.draw.line(surf, OUTLINE, (tick, y - 5), (tick, y), 2)
        label = f"{self._scale_m:g} m" + (f" (grid {self.grid_m:g} m)" if self.grid_m else "")
        self._text(label, (x, y - 6 - self._line))


class Renderer(_Canvas):
    """Draws :class:`WorldState` frames of one vehicle set and combine track.

    Args:
        vehicles: the vehicle set drawn.
        track: the combine's sampled trajectory (its path is drawn).
        size: (width, height) of the frame [px].
        human: show every frame in a window (off-screen, with one warning, without a display).
        fps: frame rate of the window [1/s].
    """

    def __init__(
        self,
        vehicles: VehicleSet,
        track: TrackTable,
        size: tuple[int, int] = (600, 600),
        human: bool = False,
        fps: float = 10.0,
    ):
        import pygame

        self._pg = pygame
        self.vehicles = vehicles
        self.size = size
        self.fps = fps
        self.view_m = VIEW_REACHES * abs(vehicles.combine.spout_y)
        self.px_per_m = min(size) / self.view_m
        self.grid_m = 10.0 ** math.floor(math.log10(self.view_m / 3.0))
        step = max(1, round(0.5 * self.grid_m / track.h / max(vehicles.combine.max_speed, 1e-9)))
        self._path = np.c_[track.x[::step], track.y[::step]]
        self._outlines = {
            "combine": vehicles.combine.outline(),
            "tractor": vehicles.tractor.outline(),
        }
        tr = vehicles.tractor
        rear = _box(0.28 * tr.wheelbase, 0.1 * tr.track)
        front = _box(0.2 * tr.wheelbase, 0.08 * tr.track)
        half = 0.5 * tr.track
        steered = vehicles.tractor_model == "car"
        self._wheels = [(rear, (0.0, y), False) for y in (-half, half)]
        self._wheels += [(front, (tr.wheelbase, y), steered) for y in (-half, half)]
        pygame.font.init()
        self._font = pygame.font.Font(_font_file(), max(11, size[1] // 46))
        self._line = self._font.get_linesize()
        self._scale_m = self._scale_length()
        self.surface = pygame.Surface(size)
        self.window = None
        if human:
            self.window = _open_window(pygame, size)
            pygame.display.set_caption("GrainCart")
            self._clock = pygame.time.Clock()

    def _px(self, reaches: float, least: int = 2) -> int:
        """A stroke of ``reaches`` auger reaches in pixels, at least ``least``."""
        return max(least, round(reaches * abs(self.vehicles.combine.spout_y) * self.px_per_m))

    def draw(self, s: WorldState) -> None:
        """Draw the frame of state ``s`` on :attr:`surface` (and the window, if any)."""
        pg, v = self._pg, self.vehicles
        combine = (s.combine_x, s.combine_y, s.combine_theta)
        tractor = (s.tractor_x, s.tractor_y, s.tractor_theta)
        cart = (s.cart_x, s.cart_y, s.cart_theta)
        self._centre = (0.5 * (s.combine_x + s.bin_x), 0.5 * (s.combine_y + s.bin_y))
        surf = self.surface
        surf.fill(FIELD)
        self._grid()
        pg.draw.lines(surf, PATH, False, self._screen(self._path).tolist(), 2)

        o = self._outlines
        fill = s.cart_kg / v.cart.capacity_kg
        self._cart(cart, fill, self._px(0.02))
        bin_centre = self._screen(np.array([[s.bin_x, s.bin_y]]))[0]
        pg.draw.circle(surf, OUTLINE, bin_centre, v.cart.spout_radius * self.px_per_m, 1)
        self._polygon(o["tractor"]["body"], tractor, TRACTOR)
        for corners, centre, steered in self._wheels:
            c, sn = (math.cos(s.steer_rad), math.sin(s.steer_rad)) if steered else (1.0, 0.0)
            self._polygon(corners @ np.array([[c, sn], [-sn, c]]) + centre, tractor, OUTLINE)
        self._polygon(o["combine"]["header"], combine, HEADER)
        self._polygon(o["combine"]["body"], combine, COMBINE)

        c = v.combine
        auger = np.array([[c.auger_pivot_x, c.auger_pivot_y], [c.spout_x, c.spout_y]])
        self._polygon(auger, combine, AUGER, width=self._px(0.05))
        mode = "idle" if not s.unloading else "transfer" if s.spout_inside else "spill"
        spout = self._screen(np.array([[s.spout_x, s.spout_y]]))[0]
        pg.draw.circle(surf, SPOUT[mode], spout, self._px(0.06, 3))

        self._bar(0, "tank", s.tank_kg / c.tank_capacity_kg)
        self._bar(1, "cart", fill)
        self._table(
            (
                ("time", f"{s.time_s:.1f} s"),
                ("transferred", f"{s.transferred_kg:,.1f} kg"),
                ("spilled", f"{s.spilled_kg:,.1f} kg"),
                ("collisions", f"{s.collisions}"),
            )
        )
        self._scale_bar()
        self._legend()
        if self.window is not None:
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self._clock.tick(self.fps)

    def _grid(self) -> None:
        w, h = self.size
        g, k = self.grid_m, self.px_per_m
        cx, cy = self._centre
        x0 = math.floor((cx - w / 2 / k) / g) * g
        for x in np.arange(x0, cx + w / 2 / k + g, g):
            px = w / 2 + (x - cx) * k
            self._pg.draw.line(self.surface, GRID, (px, 0), (px, h))
        y0 = math.floor((cy - h / 2 / k) / g) * g
        for y in np.arange(y0, cy + h / 2 / k + g, g):
            py = h / 2 - (y - cy) * k
            self._pg.draw.line(self.surface, GRID, (0, py), (w, py))

    def _bar(self, row: int, label: str, fraction: float) -> None:
        pg = self._pg
        x, y, w, h = 52, 10 + round(1.5 * self._line) * row, 120, self._line - 2
        self._text(label, (8, y))
        pg.draw.rect(self.surface, (235, 235, 235), (x, y, w, h))
        pg.draw.rect(self.surface, GRAIN, (x, y, round(w * min(max(fraction, 0.0), 1.0)), h))
        pg.draw.rect(self.surface, OUTLINE, (x, y, w, h), 1)
        self._text(f"{100 * fraction:.0f} %", (x + w + 6, y))

    def _table(self, rows: tuple[tuple[str, str], ...]) -> None:
        """Labels and right-aligned values in the top-right corner."""
        right = self.size[0] - 10
        labels = right - 170  # room for "transferred" and "123,456.7 kg"
        for i, (label, value) in enumerate(rows):
            y = 10 + self._line * i
            self._text(label, (labels, y))
            self._text(value, (right, y), right=True)

    def _legend(self) -> None:
        """Colour keys of the vehicles and of the spout's state, bottom-right."""
        pg, surf = self._pg, self.surface
        entries = (
            ("combine", COMBINE, "box"),
            ("header", HEADER, "box"),
            ("tractor", TRACTOR, "box"),
            ("grain cart", CART, "box"),
            ("combine path", PATH, "line"),
            ("spout: transfer", SPOUT["transfer"], "dot"),
            ("spout: spill", SPOUT["spill"], "dot"),
            ("spout: idle", SPOUT["idle"], "dot"),
        )
        width = 24 + max(self._font.size(label)[0] for label, _, _ in entries)
        x = self.size[0] - width - 10
        y = self.size[1] - 10 - self._line * len(entries)
        box = pg.Surface((width + 8, self._line * len(entries) + 6), pg.SRCALPHA)
        box.fill((255, 255, 255, 150))
        surf.blit(box, (x - 4, y - 3))
        half = self._line // 2
        for i, (label, colour, mark) in enumerate(entries):
            top, mid = y + self._line * i, y + self._line * i + half
            if mark == "box":
                pg.draw.rect(surf, colour, (x, top + 2, 16, self._line - 4))
                pg.draw.rect(surf, OUTLINE, (x, top + 2, 16, self._line - 4), 1)
            elif mark == "line":
                pg.draw.line(surf, colour, (x, mid), (x + 16, mid), 2)
            else:
                pg.draw.circle(surf, colour, (x + 8, mid), max(3, half - 3))
            self._text(label, (x + 22, top))


class FleetRenderer(_Canvas):
    """Draws the whole fleet world (a :class:`~graincart.envs.world.World` with a crop grid)
    top-down, north up: the ground round the field, the standing crop and the harvested
    ground, holes, the trucks (dark when there, grey while swapped), the combines (auger and
    spout while they discharge), the tractors and the carts with their grain, the agent's
    tractor ringed; beside it a panel with the time, the grain and each machine's state.

    Args:
        world: the fleet world; polygon: its field (shapely Polygon or MultiPolygon) [m].
        size: (width, height) of the frame [px]; the panel takes ``PANEL_PX`` of the width.
        human: show every frame in a window (off-screen, with one warning, without a display).
        fps: frame rate of the window [1/s]; agent: index of the cart ringed, or None.
        view: (width, height) [m] of a window the map shows, centred on :meth:`draw`'s
            ``centre`` (to follow a machine on a large field); default the whole crop grid.
    """

    PANEL_PX = 230

    def __init__(
        self,
        world,
        polygon,
        size: tuple[int, int] = (960, 600),
        human: bool = False,
        fps: float = 10.0,
        agent: int | None = None,
        view: tuple[float, float] | None = None,
    ):
        if not human and _no_display():
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        import pygame

        self._pg, self.world, self.vehicles = pygame, world, world.vehicles
        self.size, self.fps, self.agent = size, fps, agent
        crop = world.crop
        ny, nx = crop.shape
        width_m, height_m = nx * crop.cell_m, ny * crop.cell_m
        map_w = size[0] - self.PANEL_PX
        view_w, view_h = (width_m, height_m) if view is None else view
        self.px_per_m = min(map_w / view_w, size[1] / view_h)
        self.view_m, self.grid_m = view_w, None
        self._scale_m = self._scale_length()
        self._field_parts = list(getattr(polygon, "geoms", [polygon]))
        self._look_at((crop.x0 + width_m / 2, crop.y0 + height_m / 2))
        self._outlines = {
            "combine": self.vehicles.combine.outline(),
            "tractor": self.vehicles.tractor.outline(),
        }
        pygame.font.init()
        self._font = pygame.font.Font(_font_file(), max(11, size[1] // 46))
        self._line = self._font.get_linesize()
        self.surface = pygame.Surface(size)
        self.window = None
        if human:
            self.window = _open_window(pygame, size)
            pygame.display.set_caption("GrainCart field")
            self._clock = pygame.time.Clock()

    def _look_at(self, centre) -> None:
        """Centre the map (left of the panel) on ``centre`` (x, y) [m]: the field's outline
        in pixels and the crop cells in sight (``_cells``: row and column slices)."""
        crop, k = self.world.crop, self.px_per_m
        half_w, half_h = (self.size[0] - self.PANEL_PX) / 2 / k, self.size[1] / 2 / k
        # the map's centre lands at (map_w / 2, size[1] / 2): shift the view's centre
        self._centre = (centre[0] + self.PANEL_PX / 2 / k, centre[1])
        ny, nx = crop.shape
        cell = crop.cell_m
        ix0, ix1 = np.clip(
            np.floor((centre[0] - crop.x0 + np.array((-half_w, half_w))) / cell), 0, nx
        )
        iy0, iy1 = np.clip(
            np.floor((centre[1] - crop.y0 + np.array((-half_h, half_h))) / cell), 0, ny
        )
        ix0, iy0 = int(ix0), int(iy0)
        ix1, iy1 = int(ix1) + (ix1 < nx), int(iy1) + (iy1 < ny)  # the cell half in sight
        self._cells = (slice(iy0, iy1), slice(ix0, ix1))
        self._cells_px = (round((ix1 - ix0) * cell * k), round((iy1 - iy0) * cell * k))
        top_left = (crop.x0 + ix0 * cell, crop.y0 + iy1 * cell)
        self._corner = self._screen(np.array([top_left]))[0]
        self._parts = [
            (
                self._screen(np.asarray(part.exterior.coords)).tolist(),
                [self._screen(np.asarray(h.coords)).tolist() for h in part.interiors],
            )
            for part in self._field_parts
        ]

    def draw(self, centre=None) -> None:
        """Draw the world as it is now on :attr:`surface` (and the window, if any), the map
        centred on ``centre`` (x, y) [m] when given (else where it was)."""
        pg, w, surf = self._pg, self.world, self.surface
        if centre is not None:
            self._look_at(centre)
        surf.fill(EDGE)
        for exterior, holes in self._parts:
            pg.draw.polygon(surf, STUBBLE, exterior)
            for hole in holes:
                pg.draw.polygon(surf, WATER, hole)
        standing = w.crop.standing()[self._cells][::-1].T  # (nx, ny), x right, y down
        if standing.size:
            cells = np.empty((*standing.shape, 3), np.uint8)
            cells[:] = _KEY
            cells[standing] = FIELD
            crop = pg.transform.scale(pg.surfarray.make_surface(cells), self._cells_px)
            crop.set_colorkey(_KEY)
            surf.blit(crop, self._corner)
        for k, truck in enumerate(w.trucks):
            half = max(4.0, 6.0 * self.px_per_m)
            x, y = self._screen(np.array([[truck.x, truck.y]]))[0]
            colour = TRUCK if w.truck_ready(k) else GRID
            pg.draw.rect(surf, colour, (x - half, y - half / 2, 2 * half, half))
        c, o = self.vehicles.combine, self._outlines
        auger = np.array([[c.auger_pivot_x, c.auger_pivot_y], [c.spout_x, c.spout_y]])
        for unit in (u for u in w.combines if not u.gone):  # gone: left the field
            self._polygon(o["combine"]["header"], unit.pose, HEADER)
            self._polygon(o["combine"]["body"], unit.pose, COMBINE)
            if unit.flowing:
                self._polygon(auger, unit.pose, AUGER, width=2)
        cap = self.vehicles.cart.capacity_kg
        for j, unit in enumerate(w.carts):
            self._cart(unit.ka[:3], unit.cart_kg / cap, 1)
            self._polygon(o["tractor"]["body"], unit.tr[:3], TRACTOR)
            if j == self.agent:
                centre = self._screen(np.array([unit.tr[:2]]))[0]
                pg.draw.circle(surf, AGENT, centre, max(8.0, 9.0 * self.px_per_m), 2)
        self._scale_bar()
        self._panel()
        if self.window is not None:
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self._clock.tick(self.fps)

    def _panel(self) -> None:
        """The side panel: time, areas, grain, collisions, each machine's state, a legend."""
        pg, w = self._pg, self.world
        x0 = self.size[0] - self.PANEL_PX
        pg.draw.rect(self.surface, PANEL, (x0, 0, self.PANEL_PX, self.size[1]))
        led, crop = w.ledger(), w.crop
        tank, cap = self.vehicles.combine.tank_capacity_kg, self.vehicles.cart.capacity_kg
        lines = [
            f"time {w.time_s / 60:.1f} min",
            f"harvested {crop.harvested_area_m2 / 1e4:.2f} of {crop.field_area_m2 / 1e4:.2f} ha",
            f"delivered {led['delivered_kg'] / 1000:,.1f} t",
            f"spilled {led['spilled_kg']:,.0f} kg",
            f"collisions {w.state().collisions}",
            f"crop run over {crop.crop_run_over_m2:,.0f} m²",
            "",
        ]
        lines += [
            f"combine {i}: {u.state} {100 * u.tank_kg / tank:.0f} %"
            for i, u in enumerate(w.combines)
        ]
        lines += [
            f"cart {j}{'*' if j == self.agent else ''}: {u.state} {100 * u.cart_kg / cap:.0f} %"
            for j, u in enumerate(w.carts)
        ]
        for k, text in enumerate(lines):
            self._text(text, (x0 + 8, 8 + self._line * k))
        entries = [
            ("standing crop", FIELD),
            ("harvested", STUBBLE),
            ("combine", COMBINE),
            ("tractor", TRACTOR),
            ("grain cart", CART),
            ("truck", TRUCK),
        ]
        if self.agent is not None:
            entries.append((f"agent (cart {self.agent}*)", AGENT))
        y = self.size[1] - 10 - self._line * len(entries)
        for k, (label, colour) in enumerate(entries):
            top = y + self._line * k
            pg.draw.rect(self.surface, colour, (x0 + 8, top + 2, 16, self._line - 4))
            pg.draw.rect(self.surface, OUTLINE, (x0 + 8, top + 2, 16, self._line - 4), 1)
            self._text(label, (x0 + 30, top))
