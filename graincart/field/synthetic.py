"""Deterministic synthetic harvest of a rectangular field, as a yield monitor would log it.

The combine first opens the field with ``headland_laps`` clockwise laps, outermost first, one
header width apart, then harvests the interior in passes one header width apart. The passes
follow the land ("racetrack") pattern 0, m, 1, m+1, ... with m = ceil(passes / 2), so every
headland turn is a right turn across at least m - 1 passes, never tighter than the turn
radius; the combine circles clockwise throughout and a grain cart on its left is outside
every turn. Turns are clothoid-arc-clothoid curves (curvature ramps over one radius of
travel, as steering takes time) and the combine slows to ``turn_speed`` in them with a limited
acceleration. Fixes are emitted at ``rate_hz`` with Gaussian GPS noise; at standstill the
receiver holds its last fix, so stops give repeated points.

Coordinates: the boundary is the rectangle [0, width] x [0, length] [m]; passes run along y.
Only rectangular fields are generated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from itertools import zip_longest

import numpy as np
from scipy.integrate import cumulative_simpson
from scipy.ndimage import uniform_filter1d

from graincart.field.trajectory import Trajectory

ACCEL = 0.2
"""Magnitude of the combine's speed changes [m/s^2]."""
TRANSITION_PER_RADIUS = 1.0
"""Length of a turn's clothoid entry and exit, per turn radius."""
MIN_TURN_RADIUS = 4.0
"""Smallest accepted turn radius [m]; combines turn at about 6-8 m or more."""
SPEED_SMOOTHING = 3.0
"""Time over which speed changes are averaged [s]."""
_STEP = 0.05
"""Resolution of the traced route [m]."""
_TIME_STEP = 0.01
"""Resolution of the driven timeline [s]."""
_STANDSTILL = 1e-3
"""Movement between fixes below which the receiver holds its fix [m]."""
_APPROACH = 30.0
"""Straight driving kept before and after a headland turn scenario [s]."""
_FINISHING_DURATION = 200.0
"""Target length of the finishing-pass scenario [s]."""
_SCENARIO_MARGIN = 30.0
"""Extra straight logged before and after a stand-alone scenario, then cut off [m]."""


class SyntheticFieldError(ValueError):
    """A synthetic-field parameter is invalid; the message names it."""


@dataclass(frozen=True)
class _Piece:
    """Route piece with curvature linear in arc length."""

    length: float  # [m]
    kappa_start: float  # [1/m], positive turning left
    kappa_end: float  # [1/m]
    segment: int  # index into the route's segment kinds


def _check_positive(name: str, value: float) -> float:
    """``value`` as float if it is a positive finite number, else :class:`SyntheticFieldError`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SyntheticFieldError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise SyntheticFieldError(f"{name} must be positive and finite, got {value!r}")
    return float(value)


def _check_sampling(speed: float, gps_noise: float, seed: int, rate_hz: float) -> None:
    """Validate the parameters shared by every generator."""
    _check_positive("speed", speed)
    _check_positive("rate_hz", rate_hz)
    if isinstance(gps_noise, bool) or not isinstance(gps_noise, int | float):
        raise SyntheticFieldError(f"gps_noise must be a number, got {gps_noise!r}")
    if not (math.isfinite(gps_noise) and gps_noise >= 0):
        raise SyntheticFieldError(f"gps_noise must be >= 0 and finite, got {gps_noise!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SyntheticFieldError(f"seed must be a non-negative integer, got {seed!r}")


def _corner_pieces(angle: float, radius: float, segment: int) -> list[_Piece]:
    """Clothoid-arc-clothoid turn by ``angle`` [rad] (left positive), tightest at ``radius``."""
    kappa = math.copysign(1.0 / radius, angle)
    transition = min(TRANSITION_PER_RADIUS * radius, abs(angle) * radius)
    arc = abs(angle) * radius - transition
    pieces = [_Piece(transition, 0.0, kappa, segment)]
    if arc > 0:
        pieces.append(_Piece(arc, kappa, kappa, segment))
    return [*pieces, _Piece(transition, kappa, 0.0, segment)]


def _trace(
    start: np.ndarray, heading: float, pieces: list[_Piece]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length s (M,) [m], points (M, 2) [m] and each point's piece index (M,) of a route.

    A point on a boundary between two pieces belongs to the later one.
    """
    s_parts, xy_parts, piece_parts = [np.zeros(1)], [np.asarray(start, float)[None]], [[0]]
    for index, piece in enumerate(pieces):
        n = max(2, math.ceil(piece.length / _STEP))
        s = np.linspace(0.0, piece.length, n + 1)
        change = (piece.kappa_end - piece.kappa_start) / (2.0 * piece.length)
        theta = heading + piece.kappa_start * s + change * s**2
        along = np.c_[np.cos(theta), np.sin(theta)]
        xy = xy_parts[-1][-1] + cumulative_simpson(along, x=s, axis=0, initial=0.0)
        s_parts.append(s_parts[-1][-1] + s[1:])
        xy_parts.append(xy[1:])
        piece_parts.append(np.full(n, index))
        piece_parts[-2][-1] = index
        heading = float(theta[-1])
    return np.concatenate(s_parts), np.concatenate(xy_parts), np.concatenate(piece_parts)


def _setback(angle: float, radius: float) -> float:
    """Distance from a polyline corner at which a turn by ``angle`` [rad] starts and ends [m]."""
    _, xy, _ = _trace(np.zeros(2), 0.0, _corner_pieces(angle, radius, 0))
    return float(xy[-1, 1] / math.sin(angle))


def _polyline_pieces(
    points: np.ndarray, leg_segments: list[int], corner_segments: list[int], radius: float
) -> list[_Piece]:
    """Pieces following a polyline, each corner rounded by a turn of ``radius``.

    ``leg_segments[i]`` labels the leg from ``points[i]`` to ``points[i + 1]``,
    ``corner_segments[i]`` the turn at ``points[i + 1]``. Corners turn by less than pi.
    """
    legs = np.diff(points, axis=0)
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    turn = np.angle(np.exp(1j * np.diff(heading)))
    setbacks = [_setback(angle, radius) for angle in turn]
    pieces: list[_Piece] = []
    for i, leg in enumerate(legs):
        before = setbacks[i - 1] if i > 0 else 0.0
        after = setbacks[i] if i < len(turn) else 0.0
        straight = float(np.hypot(*leg)) - before - after
        if straight > 0:
            pieces.append(_Piece(straight, 0.0, 0.0, leg_segments[i]))
        if i < len(turn):
            pieces.extend(_corner_pieces(float(turn[i]), radius, corner_segments[i]))
    return pieces


def _drive(
    s: np.ndarray, speed_limit: np.ndarray, stops: list[tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Times (K,) [s], every :data:`_TIME_STEP`, and arc length (K,) [m] driven along a route.

    The speed follows the limits at the route points ``s`` [m], changing at :data:`ACCEL`;
    each stop ``(s_stop, duration)`` brings it to zero at the first point at or after s_stop
    for ``duration`` seconds. The speed is then averaged over :data:`SPEED_SMOOTHING`
    seconds, so that the acceleration changes continuously, as a hydrostatic drive ramps.
    """
    speed = speed_limit.astype(float)
    dwell = np.zeros_like(s)
    for s_stop, duration in stops:
        node = int(np.searchsorted(s, s_stop))
        speed[node], dwell[node] = 0.0, duration
    reach = 2.0 * ACCEL * np.diff(s)
    for i in range(1, len(s)):
        speed[i] = min(speed[i], math.sqrt(speed[i - 1] ** 2 + reach[i - 1]))
    for i in range(len(s) - 2, -1, -1):
        speed[i] = min(speed[i], math.sqrt(speed[i + 1] ** 2 + reach[i]))
    step_time = 2.0 * np.diff(s) / (speed[:-1] + speed[1:])
    arrival = np.r_[0.0, np.cumsum(step_time + dwell[:-1])]
    stopped = dwell > 0
    timeline = np.r_[arrival, arrival[stopped] + dwell[stopped]]
    order = np.argsort(timeline, kind="stable")
    t = np.arange(0.0, timeline[order[-1]] + _TIME_STEP, _TIME_STEP)
    driven = np.interp(t, timeline[order], np.r_[s, s[stopped]][order])
    window = round(SPEED_SMOOTHING / _TIME_STEP)
    smooth_speed = uniform_filter1d(np.diff(driven) / _TIME_STEP, window, mode="nearest")
    return t, np.r_[0.0, np.cumsum(smooth_speed * _TIME_STEP)]


def _simulate(
    start: np.ndarray,
    heading: float,
    pieces: list[_Piece],
    piece_speed: list[float],
    *,
    gps_noise: float,
    seed: int,
    rate_hz: float,
    stops: list[tuple[float, float]] = (),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive a route from ``start`` [m] at ``heading`` [rad] and log it.

    Returns the fix times (N,) [s], the noisy fixes (N, 2) [m] and the time [s] at which the
    route enters each segment (segments are numbered in driving order). The receiver holds
    its fix while the combine moves less than :data:`_STANDSTILL` between fixes.
    """
    s, xy, piece = _trace(start, heading, pieces)
    speed_of_piece = np.asarray(piece_speed)
    limit = speed_of_piece[piece]
    limit[1:] = np.minimum(limit[1:], speed_of_piece[piece[:-1]])
    t_drive, s_drive = _drive(s, limit, list(stops))
    t = np.arange(math.floor(t_drive[-1] * rate_hz) + 1) / rate_hz
    s_fix = np.interp(t, t_drive, s_drive)
    true_xy = np.c_[np.interp(s_fix, s, xy[:, 0]), np.interp(s_fix, s, xy[:, 1])]
    fixes = true_xy + np.random.default_rng(seed).normal(0.0, gps_noise, true_xy.shape)
    moved = np.r_[True, np.diff(s_fix) >= _STANDSTILL]
    fixes = fixes[np.maximum.accumulate(np.where(moved, np.arange(len(t)), 0))]
    segment = np.array([p.segment for p in pieces])[piece]
    entry = s[np.searchsorted(segment, np.arange(segment[-1] + 1))]
    return t, fixes, t_drive[np.minimum(np.searchsorted(s_drive, entry), len(t_drive) - 1)]


@dataclass(frozen=True, eq=False)
class SyntheticField:
    """A synthetic harvest: field boundary, logged GPS fixes and their fitted trajectory.

    Attributes:
        boundary: (4, 2) field corners [m], counter-clockwise.
        t: (N,) fix times [s].
        xy: (N, 2) noisy fixes [m].
        segments: (kind, t0, t1) [s] in driving order; kind is "headland" (a straight side of
            a headland lap), "pass" (an interior pass) or "turn" (a headland corner, or a turn
            between passes with its drive along the headland).
        trajectory: fitted :class:`Trajectory` of the whole harvest.
    """

    boundary: np.ndarray
    t: np.ndarray
    xy: np.ndarray
    segments: tuple[tuple[str, float, float], ...]
    trajectory: Trajectory

    def __post_init__(self) -> None:
        for array in (self.boundary, self.t, self.xy):
            array.flags.writeable = False

    def _segment(self, kind: str, index: int) -> tuple[int, tuple[str, float, float]]:
        """Position in :attr:`segments` and value of the ``index``-th segment of ``kind``."""
        found = [(i, s) for i, s in enumerate(self.segments) if s[0] == kind]
        if isinstance(index, bool) or not isinstance(index, int):
            raise SyntheticFieldError(f"index must be an integer, got {index!r}")
        if not 0 <= index < len(found):
            raise SyntheticFieldError(
                f"index={index} is out of range: this field has {len(found)} {kind} segments"
            )
        return found[index]

    def finishing_pass(self) -> Trajectory:
        """About 200 s of the last headland lap, around its turns at the far headland.

        The paper's fig. 6b: one finishing pass with more turning than typical; a long
        straight, a right corner, the far side, another right corner and some straight.
        """
        sides = [s for s in self.segments if s[0] == "headland"]
        up, _, down, _ = sides[-4:]
        margin = max(0.0, (_FINISHING_DURATION - (down[1] - up[2])) / 2.0)
        window = self.trajectory.window(max(up[1], up[2] - margin), min(down[2], down[1] + margin))
        return replace(window, name="finishing pass")

    def straight_pass(self, index: int = 0) -> Trajectory:
        """The ``index``-th interior pass in driving order, from turn to turn."""
        _, (_, t0, t1) = self._segment("pass", index)
        return replace(self.trajectory.window(t0, t1), name=f"straight pass {index}")

    def headland_turn(self, index: int = 0) -> Trajectory:
        """The right U-turn after the ``index``-th pass, with 30 s of approach and exit."""
        position, (_, t0, _) = self._segment("pass", index)
        if position + 2 >= len(self.segments):
            raise SyntheticFieldError(f"index={index}: the last pass has no turn after it")
        _, turn_start, turn_end = self.segments[position + 1]
        exit_end = self.segments[position + 2][2]
        window = self.trajectory.window(
            max(t0, turn_start - _APPROACH), min(exit_end, turn_end + _APPROACH)
        )
        return replace(window, name=f"headland turn {index}")


def _land_order(n_passes: int) -> list[int]:
    """Pass order 0, m, 1, m+1, ... with m = ceil(n_passes / 2) (the land pattern)."""
    m = (n_passes + 1) // 2
    pairs = zip_longest(range(m), range(m, n_passes))
    return [p for pair in pairs for p in pair if p is not None]


def _field_route(
    width: float,
    length: float,
    header_width: float,
    headland_laps: int,
    order: list[int],
    setback: float,
) -> tuple[list[tuple[float, float]], list[int], list[int], list[str]]:
    """Polyline of the whole harvest with segment labels (see :func:`_polyline_pieces`).

    Clockwise headland laps spiral inwards from the boundary and lead into pass 0; the passes
    follow ``order``, alternately north and south, each turn running along the headland
    ``setback`` beyond the crop edge. Returns the points [m], the segment of each leg and of
    each corner, and each segment's kind.
    """
    d = header_width
    headland = d * headland_laps
    offsets = (np.arange(headland_laps + 1) + 0.5) * d
    points, legs, corners, kinds = [(offsets[0], offsets[0])], [], [], []

    def add(kind: str) -> int:
        kinds.append(kind)
        return len(kinds) - 1

    for lap in range(headland_laps):
        o, o_next = offsets[lap], offsets[lap + 1]
        points += [(o, length - o), (width - o, length - o), (width - o, o), (o_next, o)]
        for _ in range(4):
            legs.append(add("headland"))
            corners.append(add("turn"))
    top, bottom = length - headland + setback, headland - setback
    x = offsets[-1] + d * np.asarray(order)
    for k, pass_x in enumerate(x):
        north = k % 2 == 0
        legs.append(add("pass"))
        if k + 1 < len(x):
            y = top if north else bottom
            points += [(pass_x, y), (x[k + 1], y)]
            turn = add("turn")
            legs.append(turn)
            corners += [turn, turn]
        else:
            points.append((pass_x, length - headland if north else headland))
    return points, legs, corners, kinds


def synthetic_field(
    *,
    width: float = 150.0,
    length: float = 300.0,
    header_width: float = 9.14,
    turn_radius: float = 8.0,
    headland_laps: int = 2,
    speed: float = 2.0,
    turn_speed: float = 1.2,
    gps_noise: float = 0.02,
    seed: int = 0,
    rate_hz: float = 1.0,
) -> SyntheticField:
    """Harvest a ``width`` x ``length`` [m] rectangle with a combine of header ``header_width``.

    Args:
        width, length: field size across and along the passes [m].
        header_width: cutting width; laps and passes are this far apart [m].
        turn_radius: tightest turn radius of the combine [m].
        headland_laps: number of clockwise headland laps harvested first.
        speed: harvesting speed on straights [m/s].
        turn_speed: speed in turns [m/s], at most ``speed``.
        gps_noise: standard deviation of the GPS error per axis [m].
        seed: seed of the noise; equal seeds give identical fields.
        rate_hz: logging rate [1/s].

    Raises:
        SyntheticFieldError: a parameter is invalid or the field cannot hold the pattern.
    """
    width = _check_positive("width", width)
    length = _check_positive("length", length)
    d = _check_positive("header_width", header_width)
    radius = _check_positive("turn_radius", turn_radius)
    turn_speed = _check_positive("turn_speed", turn_speed)
    _check_sampling(speed, gps_noise, seed, rate_hz)
    if isinstance(headland_laps, bool) or not isinstance(headland_laps, int) or headland_laps < 1:
        raise SyntheticFieldError(f"headland_laps must be an integer >= 1, got {headland_laps!r}")
    if radius < MIN_TURN_RADIUS:
        raise SyntheticFieldError(
            f"turn_radius={radius} m is unrealistic for a combine (minimum {MIN_TURN_RADIUS} m)"
        )
    if turn_speed > speed:
        raise SyntheticFieldError(f"turn_speed={turn_speed} m/s must not exceed speed={speed}")
    headland = headland_laps * d
    setback = _setback(-math.pi / 2, radius)
    if setback > headland - d / 2:
        raise SyntheticFieldError(
            f"turn_radius={radius} m needs {setback + d / 2:.2f} m of headland to turn in, "
            f"but headland_laps * header_width = {headland:.2f} m"
        )
    if length - 2 * headland < 2 * setback:
        raise SyntheticFieldError(
            f"length={length} m leaves {length - 2 * headland:.2f} m for passes between the "
            f"headlands, but turn_radius={radius} m needs {2 * setback:.2f} m"
        )
    n_passes = math.ceil((width - 2 * headland) / d)
    if n_passes < 2:
        raise SyntheticFieldError(
            f"width={width} m leaves room for {max(n_passes, 0)} passes between the headlands, "
            "at least 2 are needed"
        )
    order = _land_order(n_passes)
    narrowest = min(np.abs(np.diff(order))) * d
    if narrowest < 2 * setback:
        raise SyntheticFieldError(
            f"width={width} m is too narrow: turns between passes would span {narrowest:.2f} m "
            f"but turn_radius={radius} m needs {2 * setback:.2f} m"
        )

    points, legs, corners, kinds = _field_route(width, length, d, headland_laps, order, setback)
    pieces = _polyline_pieces(np.array(points), legs, corners, radius)
    speed_of = {"headland": speed, "pass": speed, "turn": turn_speed}
    t, xy, starts = _simulate(
        np.array(points[0]),
        math.pi / 2,
        pieces,
        [speed_of[kinds[p.segment]] for p in pieces],
        gps_noise=gps_noise,
        seed=seed,
        rate_hz=rate_hz,
    )
    ends = np.r_[starts[1:], t[-1]]
    segments = tuple(zip(kinds, starts.tolist(), ends.tolist(), strict=True))
    boundary = np.array([(0.0, 0.0), (width, 0.0), (width, length), (0.0, length)])
    trajectory = Trajectory.from_samples(t, xy, name="synthetic field")
    return SyntheticField(boundary, t, xy, segments, trajectory)


def _scenario(
    name: str,
    points: list[tuple[float, float]],
    radius: float,
    speed: float,
    gps_noise: float,
    seed: int,
    rate_hz: float,
    stops: list[tuple[float, float]] = (),
) -> Trajectory:
    """Trajectory of driving a polyline [m] with corners rounded at ``radius`` [m].

    The log starts and ends :data:`_SCENARIO_MARGIN` metres beyond the polyline, straight on,
    and the fit is cut back to the polyline, keeping the fit's end effects out of the
    scenario. ``stops`` are (arc length along the polyline [m], duration [s]).
    """
    points = np.asarray(points, float)
    n_legs = len(points) - 1
    lead = points[1] - points[0]
    heading = math.atan2(lead[1], lead[0])
    pieces = [
        _Piece(_SCENARIO_MARGIN, 0.0, 0.0, 0),
        *_polyline_pieces(points, [1] * n_legs, [1] * (n_legs - 1), radius),
        _Piece(_SCENARIO_MARGIN, 0.0, 0.0, 2),
    ]
    t, xy, starts = _simulate(
        points[0] - _SCENARIO_MARGIN * lead / np.hypot(*lead),
        heading,
        pieces,
        [speed] * len(pieces),
        gps_noise=gps_noise,
        seed=seed,
        rate_hz=rate_hz,
        stops=[(_SCENARIO_MARGIN + s_stop, duration) for s_stop, duration in stops],
    )
    return Trajectory.from_samples(t, xy, name=name).window(starts[1], starts[2])


def s_curve(
    *,
    radius: float = 50.0,
    bend: float = 0.5,
    speed: float = 2.0,
    gps_noise: float = 0.02,
    seed: int = 0,
    rate_hz: float = 1.0,
) -> Trajectory:
    """A gentle S: 60 m straight, a left bend then a right bend of ``bend`` [rad] each,
    tightest at ``radius`` [m], and 60 m straight, at ``speed`` [m/s] (about 90 s)."""
    radius = _check_positive("radius", radius)
    bend = _check_positive("bend", bend)
    _check_sampling(speed, gps_noise, seed, rate_hz)
    if bend >= math.pi / 2:
        raise SyntheticFieldError(f"bend={bend} rad must be below pi/2 for an S-curve")
    setback = _setback(bend, radius)
    middle = 2 * setback + 20.0
    corner = np.array([60.0, 0.0])
    second = corner + middle * np.array([math.cos(bend), math.sin(bend)])
    points = [(0.0, 0.0), tuple(corner), tuple(second), (second[0] + 60.0, second[1])]
    return _scenario("s-curve", points, radius, speed, gps_noise, seed, rate_hz)


def speed_changes(
    *,
    distance: float = 200.0,
    stop_duration: float = 10.0,
    speed: float = 2.0,
    gps_noise: float = 0.02,
    seed: int = 0,
    rate_hz: float = 1.0,
) -> Trajectory:
    """A straight ``distance`` [m] at ``speed`` [m/s] with a stop of ``stop_duration`` [s]
    halfway (slowing and speeding up at :data:`ACCEL`), about 120 s; the receiver holds its
    fix while stopped."""
    distance = _check_positive("distance", distance)
    stop_duration = _check_positive("stop_duration", stop_duration)
    _check_sampling(speed, gps_noise, seed, rate_hz)
    points = [(0.0, 0.0), (distance, 0.0)]
    stops = [(distance / 2.0, stop_duration)]
    radius = MIN_TURN_RADIUS  # unused: a single leg has no corner
    return _scenario("speed changes", points, radius, speed, gps_noise, seed, rate_hz, stops)


@lru_cache(maxsize=1)
def default_field() -> SyntheticField:
    """:func:`synthetic_field` with default arguments (cached; it is deterministic)."""
    return synthetic_field()


@lru_cache(maxsize=1)
def default_trajectory() -> Trajectory:
    """The finishing pass of :func:`default_field`, the embedded default combine path."""
    return default_field().finishing_pass()
