"""Smooth vehicle trajectories: a path spline in arc length and a progress spline in time.

A :class:`Trajectory` keeps geometry and timing apart. The path ``p(sigma)`` maps a path
parameter ``sigma`` (about arc length, metres) to local planar coordinates (metres); the
progress ``sigma(t)`` maps time (seconds) to that parameter and never decreases. Heading and
curvature come from the path alone, so they stay defined where the vehicle stands still, the
case that eq. 25 of Hao et al. (2004) excludes for the time-parameterised flat output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from scipy import sparse
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.sparse.linalg import spsolve

PATH_DEGREE = 7
PROGRESS_DEGREE = 6
MAX_ORDER = 5
TIME_TOLERANCE = 1e-9
_HEADING_GRID_PER_SPAN = 16


class TrajectoryError(ValueError):
    """Invalid trajectory input or query; the message names the parameter and what is wrong."""


def _float_array(name: str, value) -> np.ndarray:
    """``value`` as a float array, or :class:`TrajectoryError` naming ``name``."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{name} must be numeric: {exc}") from None


def _check_finite(name: str, values: np.ndarray) -> None:
    """Raise :class:`TrajectoryError` naming the first non-finite row of ``values``."""
    bad = ~np.isfinite(values)
    if bad.any():
        index = int(np.argwhere(bad)[0][0])
        raise TrajectoryError(f"{name}[{index}] is not finite ({values[index]})")


def _check_positive(name: str, value: float) -> float:
    """``value`` if it is a positive finite number, else :class:`TrajectoryError`."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise TrajectoryError(f"{name} must be a positive number, got {value!r}")
    if not math.isfinite(value):
        raise TrajectoryError(f"{name} must be finite, got {value!r}")
    return float(value)


def _check_order(order: int) -> int:
    """``order`` if it is an integer derivative order in [0, MAX_ORDER]."""
    if isinstance(order, bool) or not isinstance(order, int | np.integer):
        raise TrajectoryError(f"order must be an integer, got {order!r}")
    if not 0 <= order <= MAX_ORDER:
        raise TrajectoryError(f"order must be in [0, {MAX_ORDER}], got {order}")
    return int(order)


def _check_in_range(name: str, values, lo: float, hi: float, unit: str) -> np.ndarray:
    """1-D float copy of ``values`` clipped to [lo, hi]; outside by more than 1e-9 raises."""
    scalar = np.ndim(values) == 0
    array = np.atleast_1d(_float_array(name, values))
    if array.ndim != 1:
        raise TrajectoryError(f"{name} must be a scalar or 1-D array, got shape {array.shape}")
    finite = np.isfinite(array)
    bad = ~finite | (array < lo - TIME_TOLERANCE) | (array > hi + TIME_TOLERANCE)
    if bad.any():
        index = int(np.argmax(bad))
        label = name if scalar else f"{name}[{index}]"
        problem = (
            f"outside the valid range [{lo!r}, {hi!r}] {unit}" if finite[index] else "not finite"
        )
        raise TrajectoryError(f"{label}={float(array[index])!r} {unit} is {problem}")
    return np.clip(array, lo, hi)


def _domain(spline: BSpline) -> tuple[float, float]:
    """Base interval [t_k, t_{n}] of a B-spline."""
    return float(spline.t[spline.k]), float(spline.t[-spline.k - 1])


def _bell_polynomials(x: np.ndarray, order: int) -> list[list[np.ndarray]]:
    """Partial Bell polynomials ``B[n][k](x[1], ..., x[n-k+1])`` for 0 <= k <= n <= order.

    ``x[i]`` is the i-th derivative of the inner function (``x[0]`` is unused); the n-th
    derivative of ``f(g(t))`` is ``sum_k f^(k)(g) B[n][k]`` (Faa di Bruno).
    """
    zeros = np.zeros_like(x[0])
    bell = [[np.ones_like(x[0])]]
    for n in range(1, order + 1):
        row = [zeros]
        for k in range(1, n + 1):
            row.append(
                sum(
                    math.comb(n - 1, i - 1) * x[i] * bell[n - i][k - 1] for i in range(1, n - k + 2)
                )
            )
        bell.append(row)
    return bell


def _basis_layout(n_data: int, max_degree: int, extent: float, spacing: float) -> tuple[int, int]:
    """Degree and interior-knot count for a least-squares fit to ``n_data`` values.

    About one coefficient per ``spacing`` of ``extent``, but at most ``max(3, n_data // 2)``
    (never more than ``n_data``), so that the fit averages noise instead of interpolating it:
    with few data the degree drops below ``max_degree`` first, then the number of knots.
    """
    n_coef = min(n_data, max(3, n_data // 2))
    degree = min(max_degree, n_coef - 1)
    wanted = round(extent / spacing) - degree - 1
    return degree, int(np.clip(wanted, 0, n_coef - degree - 1))


def _clamped_knots(data: np.ndarray, degree: int, n_interior: int) -> np.ndarray:
    """Clamped knots on [data[0], data[-1]] with up to ``n_interior`` interior knots.

    ``data`` is sorted. The knots are the middle ones of about ``n_interior + degree + 1``
    equally spaced points: each end span, which carries about half of the degree's extra
    coefficients, is ``(degree + 1) // 2 + 1`` spacings long, so it holds about as many data
    per coefficient as the rest (as not-a-knot end conditions do; this tames the ends). A knot
    is kept only if the span it closes holds a datum, so that every span holds one; with at
    least as many data as coefficients this meets the Schoenberg-Whitney conditions (gaps in
    the data merge spans instead of failing).
    """
    lo, hi = float(data[0]), float(data[-1])
    end_drop = (degree + 1) // 2
    candidates = np.linspace(lo, hi, n_interior + 2 * end_drop + 2)[1 + end_drop : -1 - end_drop]
    kept: list[float] = []
    for knot in candidates:
        first = np.searchsorted(data, kept[-1], side="right") if kept else 0
        if np.searchsorted(data, knot, side="left") > first:
            kept.append(float(knot))
    return np.r_[[lo] * (degree + 1), kept, [hi] * (degree + 1)]


def _validated_samples(t, xy) -> tuple[np.ndarray, np.ndarray]:
    """``t`` (N,) and ``xy`` (N, 2) as float arrays, or :class:`TrajectoryError`."""
    t = _float_array("t", t)
    xy = _float_array("xy", xy)
    if t.ndim != 1:
        raise TrajectoryError(f"t must have shape (N,), got {t.shape}")
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise TrajectoryError(f"xy must have shape (N, 2), got {xy.shape}")
    if len(xy) != len(t):
        raise TrajectoryError(f"t has {len(t)} samples but xy has {len(xy)} rows")
    if len(t) < 2:
        raise TrajectoryError(f"t and xy need at least 2 samples, got {len(t)}")
    _check_finite("t", t)
    _check_finite("xy", xy)
    steps = np.diff(t)
    if np.any(steps <= 0):
        index = int(np.argmax(steps <= 0)) + 1
        raise TrajectoryError(
            f"t must be strictly increasing: t[{index}]={float(t[index])!r} s follows "
            f"t[{index - 1}]={float(t[index - 1])!r} s"
        )
    return t, xy


def _fit_path(chord: np.ndarray, xy: np.ndarray, knot_spacing: float) -> BSpline:
    """Least-squares B-spline (degree up to 7) of distinct fixes ``xy`` against chord length."""
    degree, n_interior = _basis_layout(len(chord), PATH_DEGREE, chord[-1], knot_spacing)
    return make_lsq_spline(chord, xy, _clamped_knots(chord, degree, n_interior), k=degree)


def _solve_tied(gram: sparse.csc_array, rhs: np.ndarray, tied: np.ndarray) -> np.ndarray:
    """Least-squares coefficients from the normal equations with ``d[j + 1] = d[j]`` where
    ``tied[j]`` (tied coefficients are merged into one unknown)."""
    group = np.r_[0, np.cumsum(~tied)]
    merge = sparse.csc_array((np.ones(len(group)), (np.arange(len(group)), group)))
    return np.atleast_1d(spsolve(merge.T @ gram @ merge, merge.T @ rhs))[group]


def _monotone_lsq(design: sparse.csr_array, values: np.ndarray) -> np.ndarray:
    """Coefficients d minimising ``|design @ d - values|`` subject to d non-decreasing.

    Primal active-set method on the (banded) normal equations; its working set ties
    neighbouring coefficients. Where the unconstrained fit is already monotone, that fit is
    returned after one solve.
    """
    gram, rhs = (design.T @ design).tocsc(), design.T @ values
    tied = np.zeros(design.shape[1] - 1, dtype=bool)
    target = _solve_tied(gram, rhs, tied)
    coefficients = np.maximum.accumulate(target)
    tolerance = 1e-12 * max(1.0, float(np.abs(rhs).max()))
    for _ in range(4 * len(rhs) + 8):  # finite in exact arithmetic; this bounds rounding
        rate, slack = np.diff(target - coefficients), np.diff(coefficients)
        blocking = ~tied & (rate < 0)
        ratio = np.full(len(rate), np.inf)
        ratio[blocking] = np.maximum(slack[blocking], 0.0) / -rate[blocking]
        first = int(np.argmin(ratio))
        if ratio[first] < 1.0:
            coefficients = coefficients + ratio[first] * (target - coefficients)
            tied[first] = True
        else:
            coefficients = target
            gradient_sum = np.cumsum(gram @ coefficients - rhs)
            group_start = np.maximum.accumulate(
                np.where(np.r_[True, ~tied], np.arange(len(rhs)), 0)
            )
            before_group = np.where(group_start > 0, gradient_sum[group_start - 1], 0.0)
            multiplier = np.where(tied, before_group[:-1] - gradient_sum[:-1], np.inf)
            release = int(np.argmin(multiplier))
            if multiplier[release] >= -tolerance:
                return np.maximum.accumulate(coefficients)  # removes rounding
            tied[release] = False
        target = _solve_tied(gram, rhs, tied)
    raise TrajectoryError("the monotone progress fit did not converge; check the times")


def _fit_progress(t: np.ndarray, chord: np.ndarray, knot_spacing: float) -> BSpline:
    """Non-decreasing least-squares B-spline (degree up to 6) of chord length against time.

    Monotone coefficients make the derivative, the speed spline (degree up to 5), a
    non-negative combination of B-splines, so the speed is never negative.
    """
    degree, n_interior = _basis_layout(len(t), PROGRESS_DEGREE, t[-1] - t[0], knot_spacing)
    knots = _clamped_knots(t, degree, n_interior)
    design = BSpline.design_matrix(t, knots, degree).tocsr()
    return BSpline(knots, _monotone_lsq(design, chord), degree)


@dataclass(frozen=True, repr=False)
class Trajectory:
    """Smooth planar trajectory of a vehicle reference point, in local metres.

    Geometry and timing are separate, so that standstill is harmless (eq. 25): the path
    ``p(sigma)`` is a degree-7 least-squares B-spline in a path parameter ``sigma`` ~ arc
    length [m] (C^6), and the progress ``sigma(t)`` is the antiderivative of a non-negative
    speed B-spline (so ``sigma`` is monotone and C^5). Heading and curvature come from the
    path, and are defined when the speed is zero.

    Attributes:
        path: ``sigma`` [m] -> (x, y) [m], vector valued (coefficients of shape (n, 2)).
        progress: t [s] -> ``sigma`` [m], non-decreasing.
        name: label for plots and reports.
        t_bounds: (t_start, t_end) [s]; ``None`` means the whole progress spline. Windows
            (:meth:`window`) share the splines and the time base and narrow these bounds.
    """

    path: BSpline
    progress: BSpline
    name: str = ""
    t_bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.path, BSpline) or self.path.c.ndim != 2:
            raise TrajectoryError("path must be a BSpline with coefficients of shape (n, 2)")
        if self.path.c.shape[1] != 2:
            raise TrajectoryError(f"path must be planar, got {self.path.c.shape[1]} outputs")
        if not isinstance(self.progress, BSpline) or self.progress.c.ndim != 1:
            raise TrajectoryError("progress must be a scalar-valued BSpline")
        lo, hi = _domain(self.progress)
        try:
            t0, t1 = (lo, hi) if self.t_bounds is None else map(float, self.t_bounds)
        except (TypeError, ValueError):
            raise TrajectoryError(f"t_bounds must be (t0, t1) [s], got {self.t_bounds!r}") from None
        if not (lo - TIME_TOLERANCE <= t0 < t1 <= hi + TIME_TOLERANCE):
            raise TrajectoryError(
                f"t_bounds=({t0!r}, {t1!r}) s must be increasing and inside the progress "
                f"domain [{lo!r}, {hi!r}] s"
            )
        object.__setattr__(self, "t_bounds", (max(t0, lo), min(t1, hi)))
        s_lo, s_hi = _domain(self.path)
        sigma = self.progress(np.array(self.t_bounds))
        tolerance = TIME_TOLERANCE * max(1.0, s_hi - s_lo)
        if sigma[0] < s_lo - tolerance or sigma[1] > s_hi + tolerance:
            raise TrajectoryError(
                f"progress reaches sigma in [{sigma[0]!r}, {sigma[1]!r}] m, outside the path "
                f"domain [{s_lo!r}, {s_hi!r}] m"
            )

    def __repr__(self) -> str:
        return (
            f"Trajectory(name={self.name!r}, t=[{self.t_start:.3f}, {self.t_end:.3f}] s, "
            f"length={self.length:.3f} m)"
        )

    @property
    def t_start(self) -> float:
        """First valid time [s]."""
        return self.t_bounds[0]

    @property
    def t_end(self) -> float:
        """Last valid time [s]."""
        return self.t_bounds[1]

    @property
    def duration(self) -> float:
        """t_end - t_start [s]."""
        return self.t_end - self.t_start

    @property
    def length(self) -> float:
        """Path parameter covered between t_start and t_end, sigma(t_end) - sigma(t_start) [m]."""
        sigma = self.progress(np.array(self.t_bounds))
        return float(sigma[1] - sigma[0])

    def _times(self, t) -> np.ndarray:
        """Checked 1-D times [s] clipped to [t_start, t_end]."""
        return _check_in_range("t", t, self.t_start, self.t_end, "s")

    def _path_at(self, sigma: np.ndarray, order: int) -> np.ndarray:
        """(order+1, N, 2) derivatives d^k p / d sigma^k at ``sigma`` clipped to the domain."""
        sigma = np.clip(sigma, *_domain(self.path))
        return np.stack([self.path(sigma, nu=k) for k in range(order + 1)])

    def sigma(self, t) -> np.ndarray:
        """Path parameter sigma(t) [m], shape (N,)."""
        return self.progress(self._times(t))

    def sigma_derivatives(self, t, order: int = 3) -> np.ndarray:
        """(order+1, N): sigma [m], sigma_dot [m/s], sigma_ddot [m/s^2], ... at times ``t``."""
        order = _check_order(order)
        t = self._times(t)
        result = np.zeros((order + 1, len(t)))
        for k, spline in enumerate(self._progress_derivatives[: order + 1]):
            result[k] = spline(t)
        return result

    def path_derivatives(self, sigma, order: int = 3) -> np.ndarray:
        """(order+1, N, 2): d^k p / d sigma^k at path parameters ``sigma`` [m]."""
        order = _check_order(order)
        return self._path_at(_check_in_range("sigma", sigma, *_domain(self.path), "m"), order)

    def derivatives(self, t, order: int = 3) -> np.ndarray:
        """(order+1, N, 2) time derivatives: position [m], velocity [m/s], acceleration, ...

        Exact chain rule (Faa di Bruno) of ``p(sigma(t))``, order <= 5.
        """
        sigma = self.sigma_derivatives(t, order)
        path = self._path_at(sigma[0], order)
        bell = _bell_polynomials(sigma, order)
        result = np.empty_like(path)
        result[0] = path[0]
        for n in range(1, order + 1):
            result[n] = sum(path[k] * bell[n][k][:, None] for k in range(1, n + 1))
        return result

    def position(self, t) -> np.ndarray:
        """(N, 2) position [m]."""
        return self._path_at(self.sigma(t), 0)[0]

    def velocity(self, t) -> np.ndarray:
        """(N, 2) velocity [m/s]."""
        return self.derivatives(t, 1)[1]

    def speed(self, t) -> np.ndarray:
        """(N,) speed [m/s], never negative."""
        return np.linalg.norm(self.velocity(t), axis=1)

    @cached_property
    def _progress_derivatives(self) -> list[BSpline]:
        """sigma(t) and its non-zero derivative splines, up to :data:`MAX_ORDER`.

        Evaluating the derivative splines, whose coefficients are differences of the
        progress coefficients, keeps the speed exactly non-negative where those are.
        """
        splines = [self.progress]
        for _ in range(min(MAX_ORDER, self.progress.k)):
            splines.append(splines[-1].derivative())
        return splines

    @cached_property
    def _heading_reference(self) -> tuple[np.ndarray, np.ndarray]:
        """Unwrapped tangent angle [rad] on a fine grid of sigma [m], fixing the 2 pi branch."""
        spans = len(np.unique(self.path.t)) - 1
        sigma = np.linspace(*_domain(self.path), _HEADING_GRID_PER_SPAN * spans + 1)
        tangent = self.path(sigma, nu=1)
        return sigma, np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))

    def heading(self, t) -> np.ndarray:
        """(N,) heading of the path tangent [rad], continuous in t (unwrapped).

        The branch is the one continuous along the whole path, so it does not depend on which
        times are asked for, and windows agree with the trajectory they come from.
        """
        sigma = self.sigma(t)
        tangent = self.path(np.clip(sigma, *_domain(self.path)), nu=1)
        angle = np.arctan2(tangent[:, 1], tangent[:, 0])
        reference = np.interp(sigma, *self._heading_reference)
        return angle + 2.0 * np.pi * np.round((reference - angle) / (2.0 * np.pi))

    def curvature(self, t) -> np.ndarray:
        """(N,) signed path curvature [1/m], positive turning left."""
        _, first, second = self._path_at(self.sigma(t), 2)
        cross = first[:, 0] * second[:, 1] - first[:, 1] * second[:, 0]
        return cross / np.linalg.norm(first, axis=1) ** 3

    def window(self, t0: float, t1: float) -> Trajectory:
        """The same trajectory restricted to [t0, t1] [s] (same splines and time base)."""
        t0 = _check_in_range("t0", t0, self.t_start, self.t_end, "s")[0]
        t1 = _check_in_range("t1", t1, self.t_start, self.t_end, "s")[0]
        if not t0 < t1:
            raise TrajectoryError(f"window needs t0 < t1, got t0={t0!r} s, t1={t1!r} s")
        return replace(self, t_bounds=(float(t0), float(t1)))

    def sample_times(self, n: int) -> np.ndarray:
        """``n`` equally spaced times from t_start to t_end [s]."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise TrajectoryError(f"n must be a positive integer, got {n!r}")
        return np.linspace(self.t_start, self.t_end, n)

    @classmethod
    def from_samples(
        cls,
        t,
        xy,
        *,
        name: str = "",
        path_knot_spacing: float = 5.0,
        speed_knot_spacing: float = 3.0,
    ) -> Trajectory:
        """Fit a trajectory to GPS fixes of a moving vehicle.

        Args:
            t: (N,) strictly increasing times [s].
            xy: (N, 2) positions [m], e.g. cleaned yield-monitor fixes at about 1 Hz; repeated
                fixes (standstill) are allowed.
            name: label of the result.
            path_knot_spacing: interior path knots about this far apart [m].
            speed_knot_spacing: interior speed knots about this far apart [s].

        The path is a least-squares B-spline of degree 7 of the distinct fixes against their
        cumulative chord length. The progress is a least-squares B-spline of degree 6 of the
        chord length against time with non-decreasing coefficients, so that its derivative,
        the speed (degree 5), has non-negative coefficients and is never negative; fitting
        positions rather than speeds keeps the along-track error from accumulating. It is
        then shifted and scaled to run from 0 to the path length. Each fit uses at most
        ``max(3, points // 2)`` coefficients: with fewer than 16 distinct fixes the path
        degree drops (to 1 for two fixes), with fewer than 14 samples the progress degree
        drops (to 1 for two), and knots are dropped where the spacing asks for more
        coefficients than that or where a knot span would hold no sample.

        Raises:
            TrajectoryError: wrong shapes, fewer than 2 samples, non-finite values, times not
                strictly increasing, zero path length, or a non-positive knot spacing.
        """
        t, xy = _validated_samples(t, xy)
        path_knot_spacing = _check_positive("path_knot_spacing", path_knot_spacing)
        speed_knot_spacing = _check_positive("speed_knot_spacing", speed_knot_spacing)
        steps = np.hypot(*np.diff(xy, axis=0).T)
        chord = np.r_[0.0, np.cumsum(steps)]
        if chord[-1] == 0.0:
            raise TrajectoryError("xy has zero path length: all fixes coincide")
        distinct = np.r_[True, steps > 0.0]
        path = _fit_path(chord[distinct], xy[distinct], path_knot_spacing)
        fitted = _fit_progress(t, chord, speed_knot_spacing)
        start, end = fitted.c[0], fitted.c[-1]
        progress = BSpline(fitted.t, (fitted.c - start) * (chord[-1] / (end - start)), fitted.k)
        return cls(path, progress, name)
