"""Formation planner: the minimax problem of eq. 13, solved with CasADi (or scipy SLSQP).

The cart's nominal path is the combine path offset by (dx, dy) in the combine frame
(eqs 6-7); a polynomial deviation (Delta_x, Delta_y) within radius R (eqs 8-9) is chosen
to minimise the largest deviation subject to every constraint eq. 13 lists, at every
sample of the window:

* ``deviation``: Delta_x^2 + Delta_y^2 <= R^2;
* ``steer``: |psi| <= max_steer, with psi = atan(l kappa_tractor) (eq. 21 / eq. 29);
* ``hitch``: |beta| <= max_hitch, as cos(beta) >= cos(max_hitch);
* ``collision``: |c_i - c_j| >= d_ij = r_i + r_j + margin for tractor/cart circles i and
  combine circles j (fig. 3a);
* ``spout``: the spout within ``cart.spout_radius`` of the bin centre (auger over cart);
* ``progress``: the cart moves forward along the combine (no cusp, keeps eq. 25 regular).

**Parameterisation.** Everything is a function of the combine's arc length sigma, so the
plan is purely geometric and a stopping combine is harmless (see
:mod:`graincart.planners.flatness`); the polynomials run in tau = (sigma - sigma_0) / W on
[0, 1], W the window length. Time enters only when a plan is evaluated.

**Solvers.** ``"casadi"``: the problem is built once per shape (sample slots, order, fixed
coefficients) as a CasADi SX graph and solved with ``sqpmethod`` + qpOASES, warm-started.
Its parameters are, per sample, the cart jet and the deviation as affine maps of the free
coefficients (numeric, :func:`_affine_columns`), so the graph holds only the nonlinear rest
of the chain, and its Jacobian and Lagrangian Hessian go through those maps sample by sample
(:func:`_structured_derivatives`). It holds ``sample_slots`` samples,
not all: a window starts from a screened subset (samples spread over it, and where each
constraint is largest at the start); after each solve every constraint is checked at every
sample, the violated local maxima are added and the NLP is solved again, until none is
left. The optimum of that relaxation is feasible for the whole window, hence its optimum.
``"slsqp"``: the full problem evaluated with numpy (the same jet code) and scipy's SLSQP with
finite-difference Jacobians, the nearest Python analogue of the paper's CFSQP. Collision
pairs enter through ``slots``: the ``collision_slots`` closest pairs at each sample are
constraints; after a solve every pair is checked and violated ones are added, so no pair is
missed.

**Off-axle hitch** (``vehicles.mount == "off_axle"``): the tractor follows the hitch point
h = t + l e_t, its heading solving the hitch ODE on the window's samples
(:func:`~graincart.planners.flatness.off_axle_headings`); the tractor axle is h + b e_p. The
CasADi NLP sees the headings as a first-order model in the coefficients and is re-solved
until the model agrees with the ODE at the solution (see :class:`CasadiSolver`); SLSQP
evaluates the ODE rule directly. Between samples the plan's heading is a quintic Hermite
interpolant (:meth:`FormationPlan.tractor_heading`).

**Field-length tracks** are planned in receding windows of ``window_m`` metres that
advance by ``commit_m``; each new window's first ``continuity + 1`` coefficients per axis
are fixed to continue the previous deviation (value and ``continuity`` derivatives).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from functools import cached_property
from math import comb
from typing import Literal

import numpy as np

from graincart.field.trajectory import Trajectory
from graincart.planners import flatness as F
from graincart.planners import jets as J
from graincart.vehicles import VehicleSet, check_offset

SolverName = Literal["casadi", "slsqp"]


class PlannerError(ValueError):
    """Bad planner input; the message names the parameter."""


@dataclass(frozen=True)
class PlannerConfig:
    """Formation-optimisation settings.

    Attributes:
        order: polynomial degree of Delta_x and Delta_y (the paper: 4).
        fixed_start: leading coefficients per axis fixed to 0 in the first window
            (the paper's 8-parameter problem has a0 = b0 = 0: ``fixed_start=1``).
        n_points: samples per window (the paper: 100).
        window_m: window length along the combine path [m]; None plans one window.
        commit_m: how far a window advances [m] (default: half the window).
        continuity: derivatives of the deviation kept continuous across windows.
        relax_continuity: when a window is infeasible with ``continuity`` derivatives
            inherited from the previous one, retry it with fewer (down to the position
            alone) before giving up; the window records what it kept.
        collision_slots: closest circle pairs constrained per sample (more are added when
            a solution violates a pair).
        solver: ``"casadi"`` or ``"slsqp"``.
        sample_slots: CasADi only: most samples the NLP holds (built for each count up to
            16 and in steps of 8 above, as needed); a window's ``n_points`` are screened
            into them by constraint generation (solve, check every sample, add the violated
            ones, re-solve warm), and a window that needs more solves every sample. None solves
            every sample, as SLSQP (the reference) always does.
        min_progress: lower bound on d(cart)/d(sigma) along the combine heading.
        max_iter: SQP iteration limit.
        tol: feasibility tolerance of the final check, in constraint units.
        codegen: CasADi only: compile the NLPs' constraints, Hessian and Jacobian and the
            window's affine maps and screening checks to C, cached on disk
            (:mod:`graincart.planners.codegen`; the first use of a problem shape compiles
            for a few seconds, later runs load it); a machine without a compiler stays
            interpreted.
        warm_start: start each receding window after the first from the previous window's
            solution shifted to it (:func:`warm_start`), falling back to the zero start
            when that solve fails; False starts every window from zero.
    """

    order: int = 4
    fixed_start: int = 0
    n_points: int = 100
    window_m: float | None = None
    commit_m: float | None = None
    continuity: int = 2
    relax_continuity: bool = True
    collision_slots: int = 6
    solver: SolverName = "casadi"
    sample_slots: int | None = 32
    min_progress: float = 0.2
    max_iter: int = 50
    tol: float = 1e-6
    codegen: bool = False
    warm_start: bool = True

    def __post_init__(self) -> None:
        if self.order < 1:
            raise PlannerError(f"PlannerConfig.order={self.order} must be >= 1")
        if not 0 <= self.fixed_start <= self.order:
            raise PlannerError(f"PlannerConfig.fixed_start={self.fixed_start} not in [0, order]")
        if not 0 <= self.continuity < self.order:
            raise PlannerError(f"PlannerConfig.continuity={self.continuity} not in [0, order)")
        if self.n_points < 5:
            raise PlannerError(f"PlannerConfig.n_points={self.n_points} must be >= 5")
        if self.collision_slots < 1:
            raise PlannerError("PlannerConfig.collision_slots must be >= 1")
        if self.sample_slots is not None and self.sample_slots < 5:
            raise PlannerError(f"PlannerConfig.sample_slots={self.sample_slots} must be >= 5")
        if self.solver not in ("casadi", "slsqp"):
            raise PlannerError(f"PlannerConfig.solver={self.solver!r}: 'casadi' or 'slsqp'")
        for name in ("window_m", "commit_m"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise PlannerError(f"PlannerConfig.{name}={value} must be positive")

    @property
    def n_coeffs(self) -> int:
        return self.order + 1


# --------------------------------------------------------------------------------------
# The formulation, written once for numpy and CasADi
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WindowSamples:
    """Combine samples of one window: sigma grid [m], tau in [0, 1], path jets (order 4)."""

    sigma: np.ndarray
    tau: np.ndarray
    length: float
    combine: tuple  # planar jet, arrays (N,)

    @classmethod
    def from_trajectory(cls, traj: Trajectory, s0: float, s1: float, n: int) -> WindowSamples:
        sigma = np.linspace(s0, s1, n)
        jet = J.from_stack(traj.path_derivatives(sigma, order=4))
        return cls(sigma=sigma, tau=(sigma - s0) / (s1 - s0), length=s1 - s0, combine=jet)


def _circle_groups(vehicles: VehicleSet):
    movers = [("tractor", c) for c in vehicles.tractor.collision_circles()]
    movers += [("cart", c) for c in vehicles.cart.collision_circles()]
    return movers, list(vehicles.combine.collision_circles())


def formation_terms(
    coeffs,
    samples: WindowSamples,
    vehicles: VehicleSet,
    offset,
    min_progress: float,
    slots=None,
    theta=None,
):
    """Constraint terms of eq. 13 for deviation coefficients ``coeffs`` (a0..an, b0..bn).

    Works with floats (numpy) or CasADi symbols. ``slots`` is a dict of (N, K) arrays
    ``mover`` (0 tractor, 1 cart), ``ox, oy`` (mover circle centre, body frame), ``cx, cy``
    (combine circle centre) and ``d`` (required distance); None skips collisions. ``theta``:
    the tractor headings at the samples for an off-axle hitch (numpy: None computes them,
    :func:`graincart.planners.flatness.off_axle_headings`). Returns a dict of per-sample
    terms, each feasible when <= 0, plus ``dev_sq``.
    """
    chain = _formation_jets(coeffs, samples, vehicles, offset, theta)
    return _terms(chain, samples, vehicles, min_progress, slots)


def _cart_jets(coeffs, samples: WindowSamples, offset) -> dict:
    """The part of the chain that is affine in ``coeffs``: the deviation ``dev`` (values,
    [m]), ``dev_sq`` and the cart jet (order 3), with ``e_c`` the combine's unit tangent."""
    n1 = len(coeffs) // 2
    dx, dy = offset
    qx = J.polynomial(coeffs[:n1], samples.tau, samples.length, n=3)
    qy = J.polynomial(coeffs[n1:], samples.tau, samples.length, n=3)
    dev = (qx[0], qy[0])
    qx[0] = qx[0] + dx
    qy[0] = qy[0] + dy
    cart, e_c = F.cart_from_leader(samples.combine, qx, qy)  # order 3
    return {"dev": dev, "dev_sq": dev[0] ** 2 + dev[1] ** 2, "cart": cart, "e_c": e_c}


def _with_hitch(chain: dict, vehicles: VehicleSet) -> dict:
    """``chain`` and the hitch point (order 2, the tractor axle of a kingpin) with the
    cart's unit tangent ``e_t``: the hitch point does not depend on the mount."""
    hitch, e_t = F.kingpin_tractor(chain["cart"], vehicles.cart.hitch_length)  # order 2
    return {**chain, "hitch": hitch, "e_t": e_t}


def _hitch_jets(coeffs, samples: WindowSamples, vehicles: VehicleSet, offset) -> dict:
    """dev^2 and the jets for ``coeffs`` up to the hitch point: cart (order 3), hitch
    (order 2), the unit tangents of combine ``e_c`` and cart ``e_t``."""
    return _with_hitch(_cart_jets(coeffs, samples, offset), vehicles)


def _formation_jets(coeffs, samples: WindowSamples, vehicles: VehicleSet, offset, theta=None):
    """:func:`_hitch_jets` and the tractor: its jet (order 2), unit tangent ``e_p``
    (order 1) and ``theta``, the off-axle headings (None for a kingpin)."""
    chain = _hitch_jets(coeffs, samples, vehicles, offset)
    if vehicles.mount == "off_axle" and theta is None:
        theta = F.off_axle_headings(chain["hitch"], _sample_step(samples), vehicles.hitch_offset)
    return _with_tractor(chain, vehicles, theta)


def _with_tractor(chain: dict, vehicles: VehicleSet, theta) -> dict:
    """``chain`` and the tractor jet (order 2), its unit tangent ``e_p`` and the off-axle
    headings ``theta`` (None for a kingpin)."""
    tractor = chain["hitch"]
    if vehicles.mount == "off_axle":
        tractor = F.off_axle_tractor(tractor, theta, vehicles.hitch_offset)  # order 2
    return {**chain, "tractor": tractor, "e_p": J.unit_tangent(tractor), "theta": theta}


def _sample_step(samples: WindowSamples) -> float:
    """Spacing of a window's (evenly spaced) samples [m]."""
    return samples.length / (len(samples.tau) - 1)


def _terms(chain: dict, samples: WindowSamples, vehicles: VehicleSet, min_progress, slots):
    """``formation_terms`` from ``_formation_jets``."""
    dev_sq, cart, e_c = chain["dev_sq"], chain["cart"], chain["e_c"]
    tractor, e_t, e_p = chain["tractor"], chain["e_t"], chain["e_p"]
    c = samples.combine
    v = J.pderivative(tractor)
    speed_sq = v[0][0] ** 2 + v[1][0] ** 2
    cross = v[0][0] * v[1][1] - v[1][0] * v[0][1]
    tan_max = math.tan(vehicles.tractor.max_steer)
    curv_term = vehicles.tractor.wheelbase * cross / (speed_sq * J.sqrt(speed_sq))
    cos_hitch = e_p[0][0] * e_t[0][0] + e_p[1][0] * e_t[1][0]
    ex, ey = e_c[0][0], e_c[1][0]
    (spx, spy), (bcx, bcy) = spout_and_bin(vehicles, c, e_c, cart, e_t)
    terms = {
        "dev_sq": dev_sq,
        "deviation": dev_sq - vehicles.deviation_radius**2,
        "steer_hi": curv_term - tan_max,
        "steer_lo": -curv_term - tan_max,
        "hitch": math.cos(vehicles.max_hitch) - cos_hitch,
        "spout": (spx - bcx) ** 2 + (spy - bcy) ** 2 - vehicles.cart.spout_radius**2,
        "progress": min_progress - (cart[0][1] * ex + cart[1][1] * ey),
    }
    if slots is not None:
        terms["collision"] = _slot_terms(slots, tractor, e_p, cart, e_t, c, e_c)
    return terms


def spout_and_bin(vehicles: VehicleSet, combine, e_c, cart, e_t):
    """World (x, y) of the combine's spout and of the cart's bin centre (values only)."""
    ex, ey = e_c[0][0], e_c[1][0]
    sx, sy = vehicles.combine.spout_x, vehicles.combine.spout_y
    spout = (combine[0][0] + sx * ex - sy * ey, combine[1][0] + sx * ey + sy * ex)
    b = vehicles.cart.bin_center_x
    return spout, (cart[0][0] + b * e_t[0][0], cart[1][0] + b * e_t[1][0])


def _slot_terms(slots, tractor, e_p, cart, e_t, c, e_c):
    """d^2 - |c_i - c_j|^2 for each (sample, slot); columns are slots."""
    out = []
    for k in range(slots["d"].shape[1]):
        m = slots["mover"][:, k]
        ox, oy = slots["ox"][:, k], slots["oy"][:, k]
        px = (1 - m) * tractor[0][0] + m * cart[0][0]
        py = (1 - m) * tractor[1][0] + m * cart[1][0]
        hx = (1 - m) * e_p[0][0] + m * e_t[0][0]
        hy = (1 - m) * e_p[1][0] + m * e_t[1][0]
        ax, ay = px + ox * hx - oy * hy, py + ox * hy + oy * hx
        cx, cy = slots["cx"][:, k], slots["cy"][:, k]
        bx = c[0][0] + cx * e_c[0][0] - cy * e_c[1][0]
        by = c[1][0] + cx * e_c[1][0] + cy * e_c[0][0]
        out.append(slots["d"][:, k] ** 2 - ((ax - bx) ** 2 + (ay - by) ** 2))
    return out


# --------------------------------------------------------------------------------------
# Numeric evaluation of a deviation (numpy): positions, headings, all circle pairs
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Poses:
    """Numeric formation poses at samples: (N, 2) points and (N,) headings."""

    combine: np.ndarray
    combine_heading: np.ndarray
    cart: np.ndarray
    cart_heading: np.ndarray
    tractor: np.ndarray
    tractor_heading: np.ndarray


def formation_poses(coeffs, samples: WindowSamples, vehicles: VehicleSet, offset) -> Poses:
    """Poses of the three vehicles for deviation ``coeffs`` (numpy)."""
    return _poses(_formation_jets(coeffs, samples, vehicles, offset), samples)


def _poses(chain: dict, samples: WindowSamples) -> Poses:
    """``formation_poses`` from ``_formation_jets``."""
    cart, e_t, tractor = chain["cart"], chain["e_t"], chain["tractor"]
    return Poses(
        combine=np.stack([samples.combine[0][0], samples.combine[1][0]], axis=1),
        combine_heading=np.asarray(J.heading(samples.combine)),
        cart=np.stack([cart[0][0], cart[1][0]], axis=1),
        cart_heading=np.arctan2(e_t[1][0], e_t[0][0]),
        tractor=np.stack([tractor[0][0], tractor[1][0]], axis=1),
        tractor_heading=np.asarray(J.heading(tractor)),
    )


def _world_circles(points, headings, off):
    """(N, M) centres, as complex x + iy, of body-frame circle centres ``off`` (M,) (complex)
    on poses: ``points`` (N, 2) [m], ``headings`` (N,) [rad]."""
    centre = points[:, 0] + 1j * points[:, 1]
    return centre[:, None] + np.exp(1j * np.asarray(headings))[:, None] * off[None, :]


@functools.lru_cache(maxsize=16)
def _circle_table(vehicles: VehicleSet):
    """The circle pairs of ``vehicles`` [(mover name, mover circle, combine circle)], each
    group's (tractor, cart, combine) body-frame centres (M,) as complex x + iy and radii
    (M,), and the pairs as rows (mover: 0 tractor, 1 cart; ox, oy, cx, cy; r_i + r_j) [m]."""
    movers, combine = _circle_groups(vehicles)
    groups = {"tractor": [c for n, c in movers if n == "tractor"]}
    groups["cart"] = [c for n, c in movers if n == "cart"]
    groups["combine"] = combine
    arrays = {
        name: (np.array([c.x + 1j * c.y for c in group]), np.array([c.r for c in group]))
        for name, group in groups.items()
    }
    pairs = [(name, a, b) for name in ("tractor", "cart") for a in groups[name] for b in combine]
    rows = [(0.0 if n == "tractor" else 1.0, a.x, a.y, b.x, b.y, a.r + b.r) for n, a, b in pairs]
    return pairs, arrays, np.array(rows)


def pair_gaps(poses: Poses, vehicles: VehicleSet, margin: float = 0.0) -> tuple[np.ndarray, list]:
    """Clearance minus ``margin`` for every (mover circle, combine circle) pair: (N, P) [m].

    Negative (with margin 0) means the circles overlap: a collision. Also returns the pair list
    [(mover name, mover circle, combine circle)].
    """
    pairs, arrays, _ = _circle_table(vehicles)
    off, cr = arrays["combine"]
    cc = _world_circles(poses.combine, poses.combine_heading, off)
    gaps = []
    for group, heading, name in (
        (poses.tractor, poses.tractor_heading, "tractor"),
        (poses.cart, poses.cart_heading, "cart"),
    ):
        off, mr = arrays[name]
        mc = _world_circles(group, heading, off)
        gap = np.abs(mc[:, :, None] - cc[:, None, :]) - (mr[:, None] + cr[None, :] + margin)
        gaps.append(gap.reshape(len(group), -1))
    return np.concatenate(gaps, axis=1), list(pairs)


def slots_from_gaps(gaps: np.ndarray, vehicles: VehicleSet, k: int, margin: float) -> dict:
    """Slot arrays (N, k) holding the ``k`` smallest-gap circle pairs of ``vehicles`` (the
    columns of :func:`pair_gaps`) at each sample; ``d`` = r_i + r_j + ``margin``."""
    pick = np.argsort(gaps, axis=1)[:, :k]  # (not kind="stable": 2.5 times slower)
    sel = _circle_table(vehicles)[2][pick]
    out = {key: sel[..., i] for i, key in enumerate(SLOT_KEYS)}
    out["d"] = out["d"] + margin
    return out


SLOT_KEYS = ("mover", "ox", "oy", "cx", "cy", "d")


# --------------------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------------------


def _stack_terms(terms: dict, backend) -> object:
    """All inequality terms (<= 0) in a fixed order, for one backend."""
    parts = [terms[k] for k in _G_ORDER] + list(terms.get("collision", []))
    return backend(parts)


_G_ORDER = ("deviation", "steer_hi", "steer_lo", "hitch", "spout", "progress")


@dataclass
class _Problem:
    """One window's numeric data for a solver call."""

    samples: WindowSamples  # the samples the NLP holds (a screened subset, or the window)
    fixed: np.ndarray  # (2, n_fixed) leading coefficients of a and b
    slots: dict
    x0: np.ndarray  # free coefficients, a then b
    z0: float | None = None  # CasADi: start of the epigraph variable [m^2] (default R^2)
    lam_g0: np.ndarray | None = None  # CasADi: (rows, n') multipliers of the first n' samples
    lam_g: np.ndarray | None = None  # CasADi: (rows, n) multipliers of the solution (by solve)
    window: WindowSamples | None = None  # off-axle: every sample (its heading ODE needs all)
    subset: np.ndarray | None = None  # CasADi: indices of ``samples`` in ``window``
    theta0: np.ndarray | None = None  # off-axle: the headings at x0, every sample [rad]
    theta_gradient: np.ndarray | None = None  # CasADi, off-axle: d theta0 / d x0 (by solve)
    affine: np.ndarray | None = None  # CasADi: ``_affine_columns`` of ``window``


def _split(x_free, fixed, n_coeffs):
    nf = fixed.shape[1]
    nfree = n_coeffs - nf
    a = [fixed[0, i] for i in range(nf)] + [x_free[i] for i in range(nfree)]
    b = [fixed[1, i] for i in range(nf)] + [x_free[nfree + i] for i in range(nfree)]
    return a + b


@contextlib.contextmanager
def _quiet_stdout():
    """Silence stdout, C level and Python level (qpOASES prints a licence banner on first
    use, which CasADi's bindings route through ``sys.stdout``)."""
    sys.stdout.flush()
    saved = os.dup(1)
    with contextlib.redirect_stdout(_Discard()):
        os.dup2(_devnull_fd(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


@functools.cache
def _devnull_fd() -> int:
    """A descriptor of the null device, opened once for :func:`_quiet_stdout`."""
    return os.open(os.devnull, os.O_WRONLY)


class _Discard:
    """A text stream that drops what is written to it."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


SOLVED = "Solve_Succeeded"  # sqpmethod's status of a converged solve (its only success)
SOLVER_ERROR = "Solver_Error"  # a failed solve whose stats name no failure
SQP_TOL = 1e-8  # sqpmethod's primal and dual tolerance; also the screening threshold
SIZE_STEP = 8  # screened NLPs above EXACT_SIZES samples are built in steps of this
EXACT_SIZES = 16  # screened NLPs up to this many samples are built for their exact count


class CasadiSolver:
    """Eq. 13 as a CasADi NLP over a number of sample slots, built once per (slots, fixed
    coefficients) and reused. The sample positions tau are parameters, so one NLP serves any
    subset of a window's samples up to its size; unused slots are rows without a bound.

    Off-axle hitch: the tractor headings come from the hitch ODE on every sample of the
    window (:func:`~graincart.planners.flatness.off_axle_headings`, outside the NLP) and
    enter it as their first-order model theta(x) ~ theta(x0) + G (x - x0) at the start x0,
    G = d theta / d x by the implicit function theorem on the ODE's residuals
    (:meth:`heading_gradient`); ``_solve_window`` re-solves from the solution until the
    model's headings there are the ODE's, where the NLP's values and gradients are exact.
    """

    def __init__(self, vehicles: VehicleSet, offset, config: PlannerConfig):
        self.vehicles, self.offset, self.config = vehicles, offset, config
        self._solvers: dict[tuple[int, int], object] = {}
        self._residuals: dict[int, object] = {}
        self.last = None  # the NLP of the last solve (for its stats())

    def _size(self, n: int) -> int:
        """Sample slots of the NLP that solves a problem of ``n`` samples: ``n`` up to
        ``EXACT_SIZES``, above that ``n`` rounded up to a multiple of ``SIZE_STEP`` within
        ``sample_slots``; ``n`` without screening. Unused slots cost QP time (a first
        solve's, of most SQP iterations, 20 % more in 1-7 padded slots of 16), so the
        first screened subsets (8-16 samples) get an NLP of their own size."""
        k = self.config.sample_slots
        if k is None or k >= self.config.n_points or n > k or n <= EXACT_SIZES:
            return n
        return min(-(-n // SIZE_STEP) * SIZE_STEP, k)

    def _build(self, n_fixed: int, n: int):
        import casadi as ca

        cfg, v = self.config, self.vehicles
        k, nc = cfg.collision_slots, cfg.n_coeffs
        nfree = 2 * (nc - n_fixed)
        x = ca.SX.sym("x", nfree + 1)
        affine = ca.SX.sym("affine", n, _affine_width(nfree))
        slot = ca.SX.sym("slots", n, len(SLOT_KEYS) * k)
        slots = {key: slot[:, i * k : (i + 1) * k] for i, key in enumerate(SLOT_KEYS)}
        chain, combine = _affine_chain(affine, x[:nfree])
        params = [affine]
        theta = None
        if v.mount == "off_axle":  # the headings' first-order model at x_at
            theta_at = ca.SX.sym("theta_at", n)
            gradient = ca.SX.sym("theta_grad", n, nfree)
            x_at = ca.SX.sym("x_at", nfree)
            theta = theta_at + ca.mtimes(gradient, x[:nfree] - x_at)
            params += [theta_at, gradient, x_at]
        chain = _with_tractor(_with_hitch(chain, v), v, theta)
        terms = _terms(chain, combine, v, cfg.min_progress, slots)
        z = x[-1]
        g = ca.vertcat(terms["dev_sq"] - z, _stack_terms(terms, lambda p: ca.vertcat(*p)))
        params += [slot]
        opts = {
            "qpsol": "qpoases",
            "qpsol_options": {"printLevel": "none", "error_on_fail": False},
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": cfg.max_iter,
            "tol_pr": SQP_TOL,
            "tol_du": SQP_TOL,
            "error_on_fail": True,  # (see solve)
            "calc_lam_p": False,  # (unused) and so no derivatives of the constraints in p,
            "no_nlp_grad": True,  # which a compiled oracle (below) does not have
        }
        nlp = {"x": x, "p": ca.vertcat(*[ca.vec(q) for q in params]), "f": z, "g": g}
        jac, hess = _structured_derivatives(ca, nlp, v, cfg, n, nfree)
        if cfg.codegen:
            from graincart.planners.codegen import compiled

            hess_c = compiled(hess)
            jac_c = hess_c and compiled(jac)
            fg = ca.Function("nlp_fg", [x, nlp["p"]], [z, g], ["x", "p"], ["f", "g"])
            fg_c = jac_c and compiled(fg)
            if fg_c is not None:  # the line search's constraints too (an SX VM: 20-60 us)
                jac, hess, nlp = jac_c, hess_c, _oracle(ca, fg_c)
        opts = {**opts, "hess_lag": hess, "jac_fg": jac}
        return _BufferedNlp(ca.nlpsol(f"formation{n_fixed}_{n}", "sqpmethod", nlp, opts))

    def heading_gradient(self, window: WindowSamples, fixed, x_free, theta) -> np.ndarray:
        """G = d theta / d x_free (N, len(x_free)) of the off-axle headings ``theta`` (N,)
        that solve the hitch ODE on ``window`` for the free coefficients ``x_free``."""
        import casadi as ca

        n_fixed, n = fixed.shape[1], len(window.tau)
        if n_fixed not in self._residuals:
            nfree = 2 * (self.config.n_coeffs - n_fixed)
            x = ca.SX.sym("x", nfree)
            th = ca.SX.sym("theta", n)
            fix = ca.SX.sym("fixed", 2, max(n_fixed, 1))
            length = ca.SX.sym("L")
            samples, params = _symbolic_samples(ca, n, length)
            coeffs = _split(
                x, fix[:, :n_fixed] if n_fixed else np.zeros((2, 0)), self.config.n_coeffs
            )
            hitch = _hitch_jets(coeffs, samples, self.vehicles, self.offset)["hitch"]
            b = self.vehicles.hitch_offset
            end = tuple([d[n - 1] for d in axis] for axis in hitch)
            r = ca.vertcat(
                F.off_axle_collocation(th, hitch, b, length / (n - 1)),
                F.off_axle_terminal(th[n - 1], end, b),
            )
            inputs = [x, th, *params, fix, length]
            self._residuals[n_fixed] = ca.Function(
                "heading_residuals", inputs, [ca.jacobian(r, th), ca.jacobian(r, x)]
            )
        fix = fixed if n_fixed else np.zeros((2, 1))
        d_theta, d_x = self._residuals[n_fixed](
            x_free, theta, window.tau, _jet_columns(window), fix, window.length
        )
        return -np.linalg.solve(np.asarray(d_theta), np.asarray(d_x))

    def solve(self, prob: _Problem) -> tuple[np.ndarray, float, str]:
        """Free coefficients, objective (max dev^2) and solver status."""
        n_fixed, n = prob.fixed.shape[1], len(prob.samples.tau)
        size = self._size(n)
        if (n_fixed, size) not in self._solvers:
            with _quiet_stdout():
                self._solvers[n_fixed, size] = self._build(n_fixed, size)
        solver = self.last = self._solvers[n_fixed, size]
        pad = np.minimum(np.arange(size), n - 1)  # unused slots repeat the last sample
        rows = prob.subset[pad]  # the window's samples in the slots
        p = solver.inputs["p"]  # written in place, column-major as the NLP lays it out
        at = _put(p, 0, prob.affine[rows])
        if self.vehicles.mount == "off_axle":
            gradient = self.heading_gradient(prob.window, prob.fixed, prob.x0, prob.theta0)
            for block in (prob.theta0[rows, None], gradient[rows], prob.x0[:, None]):
                at = _put(p, at, block)
            prob.theta_gradient = gradient
        k = self.config.collision_slots
        slot = p[at:].reshape(len(SLOT_KEYS), k, size)
        for i, key in enumerate(SLOT_KEYS):
            slot[i] = prob.slots[key][pad].T
        rows = 1 + len(_G_ORDER) + k
        x0 = solver.inputs["x0"]
        x0[:-1] = prob.x0
        x0[-1] = self.vehicles.deviation_radius**2 if prob.z0 is None else prob.z0
        lam = solver.inputs["lam_g0"].reshape(rows, size)
        lam[:] = 0.0
        if prob.lam_g0 is not None:  # collision rows start from 0: their pairs are re-picked
            m = 1 + len(_G_ORDER)
            lam[:m, : prob.lam_g0.shape[1]] = prob.lam_g0[:m]
        ubg = solver.inputs["ubg"].reshape(rows, size)
        ubg[:, :n], ubg[:, n:] = 0.0, np.inf
        try:  # error_on_fail: a solve raises unless it converged (success), its output set
            solver()
            status = SOLVED
        except RuntimeError:  # (stats() takes 50 us a call: read on failures only)
            status = solver.stats().get("return_status", SOLVER_ERROR)
            status = SOLVER_ERROR if status == SOLVED else status  # raised in a QP, say
        out = solver.outputs
        xs = out["x"].copy()
        prob.lam_g = out["lam_g"].reshape(rows, size)[:, :n].copy()
        if status != SOLVED:  # its qpOASES would hot-start the next solves from
            solver.fresh_memory()  # the failed one, and fail them
        return xs[:-1], float(xs[-1]), status


def _oracle(ca, fg):
    """An nlpsol oracle (x, p) -> (f, g) that calls ``fg``, a Function of that signature
    (compiled: sqpmethod then evaluates the constraints without its SX virtual machine;
    its derivatives come from ``jac_fg`` and ``hess_lag``)."""
    x, p = ca.MX.sym("x", fg.size1_in(0)), ca.MX.sym("p", fg.size1_in(1))
    return ca.Function("nlp", [x, p], fg(x, p), ["x", "p"], ["f", "g"])


def _put(buffer: np.ndarray, at: int, block: np.ndarray) -> int:
    """Write ``block`` (2-D) column-major into ``buffer`` from ``at``; the end."""
    end = at + block.size
    buffer[at:end].reshape(block.shape[1], block.shape[0])[:] = block.T
    return end


class _Buffered:
    """A CasADi Function called through its buffers (``Function.buffer``): inputs and
    outputs are numpy arrays it reads and writes in place, so a call does not convert its
    thousands of parameters to and from DM (about 0.2 ms a call)."""

    def __init__(self, function):
        self.function = function
        f = function
        self.inputs = {f.name_in(i): np.zeros(f.nnz_in(i)) for i in range(f.n_in())}
        self.outputs = {f.name_out(i): np.zeros(f.nnz_out(i)) for i in range(f.n_out())}
        self._retired: list = []  # buffers whose memories must not be handed out again
        self._stale = False
        self._bind()

    def _bind(self) -> None:
        """A buffer (and a memory of the function's) that reads and writes the arrays."""
        self._buffer, self._eval = self.function.buffer()
        for i, array in enumerate(self.inputs.values()):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs.values()):
            self._buffer.set_res(i, memoryview(array))

    def fresh_memory(self) -> None:
        """Evaluate from a new memory of the function from the next call on (the old one
        stays checked out, so that no later buffer is handed its state; :meth:`stats`
        still reports its last evaluation until then)."""
        self._stale = True

    def __call__(self, **inputs) -> dict:
        """Evaluate with ``inputs`` (arrays, raveled column-major as CasADi's) changed from
        the last call; the outputs are this object's arrays, overwritten by the next call."""
        for name, value in inputs.items():
            self.inputs[name][:] = np.ravel(value)
        if self._stale:
            self._retired.append(self._buffer)
            self._bind()
            self._stale = False
        self._eval()
        return self.outputs

    def stats(self) -> dict:
        return self._buffer.stats()


class _BufferedNlp(_Buffered):
    """An nlpsol Function called through its buffers (:class:`_Buffered`)."""

    def __init__(self, function):
        super().__init__(function)
        self.inputs["lbx"][:], self.inputs["ubx"][:] = -np.inf, np.inf  # nlpsol's defaults
        self.inputs["lbg"][:] = -np.inf

    def _bind(self) -> None:
        """:meth:`_Buffered._bind` with stdout silenced: qpOASES prints its banner when a
        memory of the NLP is made (its solves print nothing at ``printLevel`` none)."""
        with _quiet_stdout():
            super()._bind()


def _symbolic_samples(ca, n: int, length) -> tuple[WindowSamples, list]:
    """Window samples as CasADi symbols, and the symbols: tau (n,) and the combine jet
    (n, 10), columns as :func:`_jet_columns`."""
    tau = ca.SX.sym("tau", n)
    jet = ca.SX.sym("jet", n, 10)
    combine = ([jet[:, i] for i in range(5)], [jet[:, 5 + i] for i in range(5)])
    return WindowSamples(None, tau, length, combine), [tau, jet]


def _jet_columns(samples: WindowSamples) -> np.ndarray:
    """(n, 10) combine jet columns: x derivatives 0-4, then y."""
    return np.column_stack(samples.combine[0] + samples.combine[1])


AFFINE_ROWS = 10  # the cart jet (x then y, orders 0-3) and the deviation (x, y)


def _affine_width(nfree: int) -> int:
    """Columns of :func:`_affine_columns` for ``nfree`` free coefficients."""
    return AFFINE_ROWS * (nfree + 1) + 4


def _affine_columns(
    samples: WindowSamples, fixed: np.ndarray, n_coeffs: int, offset, codegen: bool = False
):
    """(N, :func:`_affine_width`) numeric data of the NLP at each sample: the cart jet and
    the deviation are affine in the free coefficients x (:func:`_cart_jets`), each entry
    as its gradient (nfree columns) then its value at x = 0; then the combine's position
    and unit tangent (4 columns). Evaluated by :func:`_cart_jets` at x = 0 and at each
    unit vector, so the NLP holds only the nonlinear rest of the chain; with ``codegen``,
    by the same code compiled (:func:`_compiled_affine`), where a compiler is found."""
    n, n_fixed = len(samples.tau), fixed.shape[1]
    function = _compiled_affine(n, n_fixed, n_coeffs, tuple(offset)) if codegen else None
    if function is not None:
        out = function(
            tau=samples.tau,
            jet=_jet_columns(samples),
            fixed=fixed if n_fixed else 0.0,
            length=samples.length,
        )
        return out["columns"].reshape(n, -1).copy()
    nfree = 2 * (n_coeffs - n_fixed)
    basis = np.vstack([np.zeros(nfree), np.eye(nfree)])[:, :, None]  # (nfree + 1, nfree, 1)
    chain = _cart_jets(_split(basis.transpose(1, 0, 2), fixed, n_coeffs), samples, offset)
    entries = [*chain["cart"][0], *chain["cart"][1], *chain["dev"]]
    shape = (nfree + 1, len(samples.tau))
    cols = []
    for entry in entries:
        at = np.broadcast_to(entry, shape)
        cols += [(at[1:] - at[0]).T, at[0][:, None]]
    e_c = chain["e_c"]
    cols.append(np.column_stack([samples.combine[0][0], samples.combine[1][0]]))
    cols.append(np.column_stack([e_c[0][0], e_c[1][0]]))
    return np.hstack(cols)


@functools.lru_cache(maxsize=32)
def _compiled_affine(n: int, n_fixed: int, n_coeffs: int, offset: tuple) -> _Buffered | None:
    """:func:`_affine_columns` of ``n`` samples compiled (:mod:`graincart.planners.codegen`):
    :func:`_cart_jets` of one sample in CasADi, its exact gradient and value at x = 0, mapped
    over the samples; None where it does not compile. Inputs ``tau`` (n,), ``jet`` (n, 10)
    (:func:`_jet_columns`), ``fixed`` (n_fixed, 2) (a then b) and ``length`` [m]."""
    import casadi as ca

    nfree = 2 * (n_coeffs - n_fixed)
    x = ca.SX.sym("x", nfree)
    fixed = ca.SX.sym("fixed", max(n_fixed, 1), 2)
    length = ca.SX.sym("length")
    samples, (tau, jet) = _symbolic_samples(ca, 1, length)
    chain = _cart_jets(_split(x, fixed.T[:, :n_fixed], n_coeffs), samples, offset)
    cols = []
    for entry in [*chain["cart"][0], *chain["cart"][1], *chain["dev"]]:
        cols += [ca.jacobian(entry, x).T, ca.substitute(entry, x, ca.DM.zeros(nfree))]
    e_c = chain["e_c"]
    cols += [samples.combine[0][0], samples.combine[1][0], e_c[0][0], e_c[1][0]]
    one = ca.Function(
        "affine_columns",
        [tau, jet, fixed, length],
        [ca.densify(ca.vertcat(*cols))],
        ["tau", "jet", "fixed", "length"],
        ["columns"],
    )
    return _compiled_map(one, n, [2, 3])


def _affine_chain(affine, x) -> tuple[dict, WindowSamples]:
    """The chain of :func:`_cart_jets` for the free coefficients ``x`` from the
    :func:`_affine_columns` ``affine`` (numpy, or CasADi symbols in the NLP), and the
    combine as window samples (:func:`_chain_of`)."""
    nfree = x.shape[0]
    width = nfree + 1
    entries = [
        affine[:, i * width : i * width + nfree] @ x + affine[:, i * width + nfree]
        for i in range(AFFINE_ROWS)
    ]
    rest = AFFINE_ROWS * width
    return _chain_of(entries, [affine[:, rest + i] for i in range(4)])


def _chain_of(entries, combine) -> tuple[dict, WindowSamples]:
    """The chain of :func:`_cart_jets` from its ``AFFINE_ROWS`` entries (cart jet x then y,
    orders 0-3, deviation x, y) and the combine's position and unit tangent (4), and the
    combine as window samples: its position, with the unit tangent as first derivative (all
    that the terms, poses and headings read of it)."""
    dev = (entries[8], entries[9])
    e_c = ([combine[2]], [combine[3]])
    chain = {
        "dev": dev,
        "dev_sq": dev[0] ** 2 + dev[1] ** 2,
        "cart": (list(entries[0:4]), list(entries[4:8])),
        "e_c": e_c,
    }
    position = ([combine[0], combine[2]], [combine[1], combine[3]])
    return chain, WindowSamples(None, None, None, position)


def _structured_derivatives(ca, nlp, vehicles, config, n: int, nfree: int):
    """The NLP's constraint Jacobian and Lagrangian Hessian (sqpmethod's ``jac_fg`` and
    ``hess_lag``, signatures as its own ``nlp_jac_fg`` and ``nlp_hess_l``) for ``nlp`` of
    ``n`` sample slots, its parameters as :meth:`CasadiSolver._build` lays them out.

    The constraints at sample i depend on the free coefficients x only through
    u_i = M_i x + m_i (the cart jet, the deviation and, off-axle, the heading model; M_i, m_i
    numeric, from the parameters), so the Hessian is sum_i M_i' H_u,i M_i with H_u,i the
    small Hessian of one sample's rows in u, and the Jacobian J_u,i M_i: 35 % (Hessian) and
    18 % (Jacobian) fewer SX instructions than CasADi's own derivatives of the NLP. One
    sample's derivatives are one function, mapped over the slots (a loop, not the slots
    unrolled): compiled (:mod:`graincart.planners.codegen`), its code stays in the CPU's
    caches between sqpmethod's calls, where unrolled code of 16-24 slots ran 4-5 times
    slower than in a tight loop (fetched from memory each call), and it compiles in
    seconds, not minutes.
    """
    k = config.collision_slots
    off_axle = vehicles.mount == "off_axle"
    width, base = nfree + 1, AFFINE_ROWS * (nfree + 1)
    u, rest = ca.SX.sym("u", AFFINE_ROWS + off_axle), ca.SX.sym("combine", 4)
    slot_row = ca.SX.sym("slot", 1, len(SLOT_KEYS) * k)
    chain, combine = _chain_of([u[i] for i in range(AFFINE_ROWS)], [rest[i] for i in range(4)])
    chain = _with_tractor(_with_hitch(chain, vehicles), vehicles, u[-1] if off_axle else None)
    slots = {key: slot_row[:, i * k : (i + 1) * k] for i, key in enumerate(SLOT_KEYS)}
    terms = _terms(chain, combine, vehicles, config.min_progress, slots)
    rows = ca.vertcat(chain["dev_sq"], _stack_terms(terms, lambda p: ca.vertcat(*p)))
    n_rows = rows.shape[0]
    lam_row = ca.SX.sym("lam", n_rows)
    one_g = ca.Function("rows", [u, rest, slot_row], [rows])
    one_j = ca.Function("rows_jac", [u, rest, slot_row], [ca.jacobian(rows, u)])
    one_h = ca.Function(
        "rows_hess", [u, rest, slot_row, lam_row], [ca.hessian(ca.dot(lam_row, rows), u)[0]]
    )
    # One sample's part of the NLP: x, the sample's data (its affine row; off-axle also
    # theta_at and d theta / d x), its slot row, multipliers; off-axle x_at.
    x = ca.SX.sym("x", nfree)
    data = ca.SX.sym("data", base + 4 + off_axle * (1 + nfree))
    slot_col = ca.SX.sym("slot", len(SLOT_KEYS) * k)
    m = ca.vertcat(*[data[j * width : j * width + nfree].T for j in range(AFFINE_ROWS)])
    c = ca.vertcat(*[data[j * width + nfree] for j in range(AFFINE_ROWS)])
    inputs, reduce = [x, data, slot_col], [0]
    if off_axle:  # the heading model theta_at + G (x - x_at)
        x_at, gradient = ca.SX.sym("x_at", nfree), data[base + 5 :].T
        m = ca.vertcat(m, gradient)
        c = ca.vertcat(c, data[base + 4] - ca.mtimes(gradient, x_at))
        inputs, reduce = [*inputs, x_at], [0, 3]
    args = [ca.mtimes(m, x) + c, data[base : base + 4], slot_col.T]
    sample_jac = ca.Function("sample_jac", inputs, [one_g(*args), ca.mtimes(one_j(*args), m)])
    hess_i = ca.mtimes([m.T, one_h(*args, lam_row), m])
    sample_hess = ca.Function("sample_hess", [*inputs[:3], lam_row, *inputs[3:]], [hess_i])
    jac_map = sample_jac.map("sample_jac_map", "serial", n, reduce, [])
    hess_map = sample_hess.map("sample_hess_map", "serial", n, [i + (i >= 3) for i in reduce], [0])
    # The whole NLP, parameters as CasadiSolver._build lays them out (p column-major).
    xs, p = ca.MX.sym("x", nfree + 1), ca.MX.sym("p", nlp["p"].shape[0])
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n * n_rows)
    at = 0

    def take(rows_, cols):
        nonlocal at
        block = ca.reshape(p[at : at + rows_ * cols], rows_, cols)
        at += rows_ * cols
        return block

    per_sample = [take(n, base + 4).T]
    extra = []
    if off_axle:
        theta_at, grad = take(n, 1).T, take(n, nfree).T
        per_sample += [theta_at, grad]
        extra = [take(nfree, 1)]
    slot = take(n, len(SLOT_KEYS) * k).T
    data_all = ca.vertcat(*per_sample)
    g_all, j_all = jac_map(xs[:nfree], data_all, slot, *extra)
    z_col = ca.vertcat(-ca.MX.ones(n), ca.MX.zeros((n_rows - 1) * n))
    g = ca.vec(g_all.T) + xs[-1] * z_col  # row r of sample i at r * n + i
    jac_x = ca.reshape(j_all.T, nfree, n * n_rows).T
    jac_g = ca.project(ca.horzcat(jac_x, z_col), ca.jacobian_sparsity(nlp["g"], nlp["x"]))
    grad_f = ca.vertcat(ca.MX.zeros(nfree), 1.0)
    jac = ca.Function(
        "nlp_jac_fg",
        [xs, p],
        [xs[-1], grad_f, g, jac_g],
        ["x", "p"],
        ["f", "grad_f_x", "g", "jac_g_x"],
    )
    lam = ca.reshape(lam_g, n, n_rows).T
    hess = hess_map(xs[:nfree], data_all, slot, lam, *extra)
    return jac, ca.Function(
        "nlp_hess_l",
        [xs, p, lam_f, lam_g],
        [ca.diagcat(ca.densify(hess), ca.MX(1, 1))],
        ["x", "p", "lam_f", "lam_g"],
        ["hess_gamma_x_x"],
    )


class SlsqpSolver:
    """Eq. 13 evaluated with numpy and solved by scipy SLSQP (finite-difference Jacobians).
    An off-axle hitch's headings are eliminated: computed from the coefficients by
    :func:`~graincart.planners.flatness.off_axle_headings`."""

    def __init__(self, vehicles: VehicleSet, offset, config: PlannerConfig):
        self.vehicles, self.offset, self.config = vehicles, offset, config

    def solve(self, prob: _Problem) -> tuple[np.ndarray, float, str]:
        from scipy.optimize import minimize

        cfg, nc = self.config, self.config.n_coeffs

        def ineq(x):  # SLSQP wants >= 0
            coeffs = _split(x[:-1], prob.fixed, nc)
            t = formation_terms(
                coeffs, prob.samples, self.vehicles, self.offset, cfg.min_progress, prob.slots
            )
            return -np.concatenate([t["dev_sq"] - x[-1], _stack_terms(t, np.concatenate)])

        x0 = np.append(prob.x0, self.vehicles.deviation_radius**2)
        res = minimize(
            lambda x: x[-1],
            x0,
            jac=lambda x: np.eye(len(x))[-1],
            constraints=[{"type": "ineq", "fun": ineq}],
            method="SLSQP",
            options={"maxiter": 200, "ftol": 1e-10},
        )
        return res.x[:-1], float(res.x[-1]), "Solve_Succeeded" if res.success else res.message


SOLVERS = {"casadi": CasadiSolver, "slsqp": SlsqpSolver}


# --------------------------------------------------------------------------------------
# Windows, verification and the plan
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Violation:
    """One failed constraint: which, where (time [s], sigma [m]), the value and the bound;
    ``solver_status`` when the solve failed (the values are then its last iterate's)."""

    constraint: str
    time_s: float
    sigma_m: float
    value: float
    bound: float
    solver_status: str | None = None
    nominal: bool = False
    """The values are the nominal formation's (zero deviation): no solve converged."""

    def __str__(self) -> str:
        failed = ""
        if self.solver_status:
            where = "nominal formation" if self.nominal else "last iterate"
            failed = f" (solver: {self.solver_status}; values of the {where})"
        if not math.isfinite(self.value):
            return (
                f"{self.constraint} at t={self.time_s:.2f} s (sigma={self.sigma_m:.1f} m){failed}"
            )
        return (
            f"{self.constraint} at t={self.time_s:.2f} s (sigma={self.sigma_m:.1f} m): "
            f"{self.value:.4g} vs bound {self.bound:.4g}{failed}"
        )


@dataclass(frozen=True)
class Window:
    """One solved window: sigma range [m] and deviation coefficients (a0..an, b0..bn)."""

    sigma0: float
    sigma1: float
    coeffs: np.ndarray
    objective: float
    status: str
    solve_time_s: float
    continuity: int | None = None
    """Derivatives of the deviation continuous with the previous window (None: the first)."""
    tractor_heading: np.ndarray | None = None
    """Off-axle hitch: the tractor heading [rad] at the window's evenly spaced samples."""
    n_points: int | None = None
    """Samples the window was solved on (None: ``PlannerConfig.n_points``)."""
    attempt: str = "cold"
    """Which of :func:`_window_attempts` gave it ("warm", "cold", "reseeded", ...)."""
    feasible: bool = True
    """The solver converged and the independent check (:func:`check_window`) passed."""
    violations: tuple = ()
    """What failed, worst first (an infeasible window's coefficients are zero)."""
    followable: bool = True
    """False for a placeholder over an unfollowable span (zero deviation, not planned)."""
    reason: str | None = None
    """A placeholder's reason (:data:`graincart.planners.followability.REASONS`)."""


def shift_polynomial(coeffs, start: float, ratio: float) -> np.ndarray:
    """Coefficients of q(u) = p(start + ratio * u) for p with ``coeffs`` (a0..an)."""
    c = np.asarray(coeffs, dtype=float)
    out = np.zeros_like(c)
    for k, ck in enumerate(c):
        for j in range(k + 1):
            out[j] += ck * comb(k, j) * start ** (k - j) * ratio**j
    return out


def warm_start(shifted, n_fixed: int, overlap: float, n_grid: int = 50) -> np.ndarray:
    """Free coefficients (a, then b) that start a receding window from the previous one.

    ``shifted`` (2, n_coeffs) is the previous deviation in the new window's tau (power
    basis, :func:`shift_polynomial`), which it covers up to tau = ``overlap``. The start
    follows it there and holds its value at ``overlap`` beyond (the raw shifted polynomial
    extrapolates far outside R there), least squares on ``n_grid`` taus, with the first
    ``n_fixed`` coefficients of ``shifted`` kept.
    """
    shifted = np.asarray(shifted, dtype=float)
    tau = np.linspace(0.0, 1.0, n_grid)
    powers = tau[:, None] ** np.arange(shifted.shape[1])
    held = np.minimum(tau, overlap)[:, None] ** np.arange(shifted.shape[1])
    rhs = held @ shifted.T - powers[:, :n_fixed] @ shifted[:, :n_fixed].T
    free, *_ = np.linalg.lstsq(powers[:, n_fixed:], rhs, rcond=None)
    return free.T.ravel()


def _evaluate(coeffs, samples, vehicles, offset, cfg, compiled: bool = False):
    """Terms of eq. 13 (no slots) and every circle pair's clearance (N, P) [m] at every
    sample, for numeric ``coeffs`` (the whole chain from the polynomials); the off-axle
    tractor headings (None for a kingpin). ``compiled``: for a kingpin hitch, the same chain
    compiled (:func:`_compiled_check`), where a compiler is found (the terms then hold
    ``dev_sq`` and those of ``_G_ORDER``)."""
    if compiled and vehicles.mount == "kingpin":
        n, nc = len(samples.tau), len(coeffs) // 2
        function = _compiled_check(vehicles, cfg.min_progress, nc, tuple(offset), n)
        if function is not None:
            out = function(
                tau=samples.tau, jet=_jet_columns(samples), coeffs=coeffs, length=samples.length
            )
            return _unpack_checks(out["checks"], n)
    return _checks(_formation_jets(coeffs, samples, vehicles, offset), samples, vehicles, cfg)


def _evaluate_affine(affine, x, samples, vehicles, cfg):
    """:func:`_evaluate` for the free coefficients ``x`` from the window's
    :func:`_affine_columns` (the same values, to rounding, at a fraction of the cost: the
    screening rounds use it, the final check :func:`_evaluate`); with ``cfg.codegen``
    and a kingpin hitch compiled (:func:`_compiled_screening`), where a compiler is found
    (the terms then hold ``dev_sq`` and those of ``_G_ORDER``)."""
    n = len(samples.tau)
    if cfg.codegen and vehicles.mount == "kingpin":
        function = _compiled_screening(vehicles, cfg.min_progress, affine.shape[1], n)
        if function is not None:
            return _unpack_checks(function(affine=affine, x=x)["checks"], n)
    chain, combine = _affine_chain(affine, np.asarray(x, dtype=float))
    chain = _with_hitch(chain, vehicles)
    theta = None
    if vehicles.mount == "off_axle":
        b = vehicles.hitch_offset
        theta = F.off_axle_headings(chain["hitch"], _sample_step(samples), b)
    return _checks(_with_tractor(chain, vehicles, theta), combine, vehicles, cfg)


@functools.lru_cache(maxsize=32)
def _compiled_screening(vehicles: VehicleSet, min_progress: float, width: int, n: int):
    """:func:`_evaluate_affine` of ``n`` samples for a kingpin hitch, compiled
    (:mod:`graincart.planners.codegen`): :func:`_check_rows` of one sample from its row of
    the :func:`_affine_columns` (``width`` entries), mapped over the samples; None where it
    does not compile."""
    import casadi as ca

    nfree = (width - 4) // AFFINE_ROWS - 1
    row, x = ca.SX.sym("affine", 1, width), ca.SX.sym("x", nfree)
    chain, combine = _affine_chain(row, x)
    out = _check_rows(ca, chain, combine, vehicles, min_progress)
    one = ca.Function("screening", [row, x], [out], ["affine", "x"], ["checks"])
    return _compiled_map(one, n, [1])


@functools.lru_cache(maxsize=32)
def _compiled_check(vehicles: VehicleSet, min_progress: float, n_coeffs: int, offset, n: int):
    """:func:`_evaluate` of ``n`` samples for a kingpin hitch, compiled
    (:mod:`graincart.planners.codegen`): :func:`_check_rows` of one sample through the
    whole chain from the coefficients (a0..an, b0..bn) (:func:`_cart_jets` on), mapped
    over the samples; None where it does not compile. Inputs ``tau`` (n,), ``jet`` (n, 10)
    (:func:`_jet_columns`), ``coeffs`` and ``length`` [m]."""
    import casadi as ca

    coeffs, length = ca.SX.sym("coeffs", 2 * n_coeffs), ca.SX.sym("length")
    samples, (tau, jet) = _symbolic_samples(ca, 1, length)
    chain = _cart_jets([coeffs[i] for i in range(2 * n_coeffs)], samples, offset)
    out = _check_rows(ca, chain, samples, vehicles, min_progress)
    inputs = [tau, jet, coeffs, length]
    one = ca.Function("check", inputs, [out], ["tau", "jet", "coeffs", "length"], ["checks"])
    return _compiled_map(one, n, [2, 3])


def _check_rows(ca, chain: dict, samples, vehicles: VehicleSet, min_progress: float):
    """One sample's checks from its chain up to the cart (:func:`_cart_jets`, CasADi):
    ``dev_sq``, the terms of ``_G_ORDER``, then every circle pair's clearance [m] as
    :func:`pair_gaps` (:func:`_slot_terms` with every pair a slot and no margin)."""
    chain = _with_tractor(_with_hitch(chain, vehicles), vehicles, None)
    table = _circle_table(vehicles)[2]
    slots = {key: ca.DM(table[:, i]).T for i, key in enumerate(SLOT_KEYS)}
    terms = _terms(chain, samples, vehicles, min_progress, slots)
    d = table[:, -1]  # d^2 - |c_i - c_j|^2 -> |c_i - c_j| - d
    gaps = [ca.sqrt(d[k] ** 2 - t) - d[k] for k, t in enumerate(terms["collision"])]
    return ca.densify(ca.vertcat(terms["dev_sq"], *[terms[key] for key in _G_ORDER], *gaps))


def _compiled_map(one, n: int, broadcast: list[int]) -> _Buffered | None:
    """``one`` mapped over ``n`` samples (inputs ``broadcast`` shared), compiled; None where
    it does not compile."""
    from graincart.planners.codegen import compiled

    function = compiled(one.map(f"{one.name()}_{n}", "serial", n, broadcast, []))
    return None if function is None else _Buffered(function)


def _unpack_checks(out: np.ndarray, n: int):
    """(terms, gaps, None) of :func:`_evaluate` from a compiled ``checks`` output."""
    out = out.reshape(n, -1).copy()
    names = ("dev_sq", *_G_ORDER)
    return {key: out[:, i] for i, key in enumerate(names)}, out[:, len(names) :], None


def _checks(chain, samples, vehicles, cfg):
    """``_evaluate``'s output from a chain of ``_formation_jets``."""
    gaps, _ = pair_gaps(_poses(chain, samples), vehicles)
    terms = _terms(chain, samples, vehicles, cfg.min_progress, None)
    return terms, gaps, chain["theta"]


def _violations(t, gaps, samples, vehicles, cfg, times) -> list[Violation]:
    """Every constraint of eq. 13, all circle pairs, checked at every sample, from the
    output of ``_evaluate``."""
    clearance = gaps.min(axis=1) - vehicles.clearance_margin  # the closest pair's [m]
    steer = np.arctan(
        np.maximum(t["steer_hi"], t["steer_lo"]) + math.tan(vehicles.tractor.max_steer)
    )
    cos_hitch = np.clip(math.cos(vehicles.max_hitch) - t["hitch"], -1.0, 1.0)
    spout = np.sqrt(np.maximum(t["spout"] + vehicles.cart.spout_radius**2, 0.0))
    # (value, bound, sign): violated where sign * (value - bound) > tol.
    checks = {
        "deviation": (np.sqrt(t["dev_sq"]), vehicles.deviation_radius, 1),
        "steer": (steer, vehicles.tractor.max_steer, 1),
        "hitch": (np.arccos(cos_hitch), vehicles.max_hitch, 1),
        "spout": (spout, vehicles.cart.spout_radius, 1),
        "progress": (cfg.min_progress - t["progress"], cfg.min_progress, -1),
        "collision": (clearance, 0.0, -1),
    }
    out = []
    for name, (value, bound, sign) in checks.items():
        for i in np.flatnonzero(sign * (value - bound) > cfg.tol):
            out.append(
                Violation(name, float(times[i]), float(samples.sigma[i]), float(value[i]), bound)
            )
    return out


@dataclass(frozen=True)
class FormationPlan:
    """A formation plan: the combine trajectory, the offset and the solved windows.

    ``feasible`` is False when any window failed; then ``violations`` says which
    constraint fails where, and the plan must not be driven.
    """

    trajectory: Trajectory
    vehicles: VehicleSet
    offset: tuple[float, float]
    config: PlannerConfig
    windows: tuple[Window, ...]
    feasible: bool
    violations: tuple[Violation, ...] = field(default=())
    solve_time_s: float = 0.0
    spans: tuple | None = None
    """The followability spans planned on (None: the whole trajectory was followable)."""

    def span_report(self) -> list[dict]:
        """The trajectory as contiguous spans [s]: ``{t0_s, t1_s, followable, reason,
        feasible, status}``; a followable span is split where its windows' feasibility
        changes; ``status`` is "planned", "unfollowable" or the blocking violation."""
        out: list[dict] = []
        ends = [w.sigma0 for w in self.windows[1:]] + [self.windows[-1].sigma1]
        times = _first_time_at(self.trajectory, np.array([self.windows[0].sigma0, *ends]))
        times[0], times[-1] = self.trajectory.t_start, self.trajectory.t_end
        for i, w in enumerate(self.windows):
            if not w.followable:
                status = "unfollowable"
            elif w.feasible:
                status = "planned"
            else:
                status = str(w.violations[0]) if w.violations else w.status
            entry = {
                "t0_s": float(times[i]),
                "t1_s": float(times[i + 1]),
                "followable": w.followable,
                "reason": w.reason,
                "feasible": w.followable and w.feasible,
                "status": status,
            }
            last = out[-1] if out else None
            same = ("followable", "reason", "feasible")
            if last and all(last[k] == entry[k] for k in same) and entry["feasible"]:
                last["t1_s"] = entry["t1_s"]
            else:
                out.append(entry)
        return out

    @property
    def followable_s(self) -> float:
        """Time [s] in followable spans."""
        return sum(s["t1_s"] - s["t0_s"] for s in self.span_report() if s["followable"])

    @property
    def planned_s(self) -> float:
        """Time [s] planned feasibly."""
        return sum(s["t1_s"] - s["t0_s"] for s in self.span_report() if s["feasible"])

    @property
    def n_params(self) -> int:
        """Free parameters of the first window."""
        return 2 * (self.config.n_coeffs - self.config.fixed_start)

    def deviation_jets(self, sigma, order: int = 4):
        """Jets in sigma of (Delta_x, Delta_y), piecewise over windows."""
        sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
        idx = np.searchsorted([w.sigma0 for w in self.windows[1:]], sigma, side="right")
        qx = [np.zeros_like(sigma) for _ in range(order + 1)]
        qy = [np.zeros_like(sigma) for _ in range(order + 1)]
        n1 = self.config.n_coeffs
        for i, w in enumerate(self.windows):
            m = idx == i
            if not m.any():
                continue
            length = w.sigma1 - w.sigma0
            tau = (sigma[m] - w.sigma0) / length
            for d, (ax, ay) in enumerate(
                zip(
                    J.polynomial(list(w.coeffs[:n1]), tau, length, order),
                    J.polynomial(list(w.coeffs[n1:]), tau, length, order),
                    strict=True,
                )
            ):
                qx[d][m], qy[d][m] = ax, ay
        return qx, qy

    def states(self, t, *, nominal: bool = False) -> F.FormationStates:
        """Every vehicle's states and inputs at times ``t`` [s] (eqs 5-12, 18-29)."""
        traj = self.trajectory
        t = np.atleast_1d(np.asarray(t, dtype=float))
        sigma = traj.sigma(t)
        rate = traj.sigma_derivatives(t, order=1)[1]
        c = J.from_stack(traj.path_derivatives(sigma, order=5))
        if nominal:
            zero = [np.zeros_like(sigma)] * 5
            qx, qy = list(zero), list(zero)
        else:
            qx, qy = self.deviation_jets(sigma, order=4)
        qx = [qx[0] + self.offset[0], *qx[1:]]
        qy = [qy[0] + self.offset[1], *qy[1:]]
        cart, e_c = F.cart_from_leader(c, qx, qy)
        v = self.vehicles
        tractor, e_t = F.kingpin_tractor(cart, v.cart.hitch_length)
        if v.mount == "off_axle":
            theta = self._nominal_heading(sigma) if nominal else self.tractor_heading(sigma)
            tractor = F.off_axle_tractor(tractor, theta, v.hitch_offset)
        spout, bin_center = spout_and_bin(v, c, e_c, cart, e_t)
        e_p = J.unit_tangent(tractor)
        return F.FormationStates(
            combine=F.vehicle_states(c, v.combine.wheelbase, rate),
            cart=F.vehicle_states(cart, v.cart.hitch_length, rate),
            tractor=F.vehicle_states(tractor, v.tractor.wheelbase, rate),
            hitch=np.asarray(F.hitch_angle(e_p, e_t)),
            spout=np.stack(spout, axis=1),
            bin_center=np.stack(bin_center, axis=1),
        )

    def tractor_heading(self, sigma) -> np.ndarray:
        """Off-axle hitch: the planned tractor heading [rad] at combine arc length ``sigma``."""
        sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
        idx = np.searchsorted([w.sigma0 for w in self.windows[1:]], sigma, side="right")
        out = np.empty_like(sigma)
        for i, nodes in enumerate(self._heading_nodes):
            m = idx == i
            if m.any():
                out[m] = F.hermite_heading(*nodes, sigma[m])
        return out

    @cached_property
    def _heading_nodes(self) -> list[tuple]:
        """Off-axle: per window, its sample sigmas [m], headings [rad] and their first two
        derivatives along the hitch ODE (what :meth:`tractor_heading` interpolates)."""
        out, b = [], self.vehicles.hitch_offset
        for w in self.windows:
            n = w.n_points or self.config.n_points
            if w.tractor_heading is None:  # a placeholder: its samples at most 2 b apart
                n = max(n, math.ceil((w.sigma1 - w.sigma0) / (2 * b)) + 1)
            samples = WindowSamples.from_trajectory(self.trajectory, w.sigma0, w.sigma1, n)
            chain = _formation_jets(w.coeffs, samples, self.vehicles, self.offset)
            theta = chain["theta"] if w.tractor_heading is None else w.tractor_heading
            rates = F.off_axle_rates(theta, chain["hitch"], b)
            out.append((samples.sigma, theta, *rates[:2]))
        return out

    def _nominal_heading(self, sigma) -> np.ndarray:
        """Off-axle tractor heading [rad] on the nominal formation (zero deviation): the
        planner's rule for the hitch ODE at steps of b, backward from the path's end."""
        traj, b = self.trajectory, self.vehicles.hitch_offset
        s_end = float(traj.sigma(traj.t_end)[0])
        lo = min(float(np.min(sigma)), s_end - b)
        nodes = np.linspace(lo, s_end, int(math.ceil((s_end - lo) / b)) + 1)
        hitch = _nominal_hitch(self, nodes)
        theta = F.off_axle_headings(hitch, nodes[1] - nodes[0], b)
        w1, w2 = F.off_axle_rates(theta, hitch, b)[:2]
        return F.hermite_heading(nodes, theta, w1, w2, sigma)

    def poses(self, t, *, nominal: bool = False) -> Poses:
        s = self.states(t, nominal=nominal)
        return Poses(
            combine=np.stack([s.combine.x, s.combine.y], axis=1),
            combine_heading=np.asarray(s.combine.theta),
            cart=np.stack([s.cart.x, s.cart.y], axis=1),
            cart_heading=np.asarray(s.cart.theta),
            tractor=np.stack([s.tractor.x, s.tractor.y], axis=1),
            tractor_heading=np.asarray(s.tractor.theta),
        )

    def collision_times(self, t, *, nominal: bool = False) -> np.ndarray:
        """Sample times [s] at which any tractor/cart circle overlaps a combine circle."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        gaps, _ = pair_gaps(self.poses(t, nominal=nominal), self.vehicles)
        return t[gaps.min(axis=1) < 0]


def _nominal_hitch(plan: FormationPlan, sigma: np.ndarray) -> J.PlanarJet:
    """Hitch-point jet (order 2) of the nominal formation at combine arc length ``sigma``."""
    samples = WindowSamples(
        sigma, sigma, 1.0, J.from_stack(plan.trajectory.path_derivatives(sigma, order=4))
    )
    zero = np.zeros(2 * plan.config.n_coeffs)
    return _hitch_jets(zero, samples, plan.vehicles, plan.offset)["hitch"]


def _time_of_sigma(traj: Trajectory, sigma: np.ndarray) -> np.ndarray:
    grid = np.linspace(traj.t_start, traj.t_end, max(2000, int(traj.duration * 10)))
    sg = traj.sigma(grid)
    sg_unique, first = np.unique(sg, return_index=True)
    return np.interp(sigma, sg_unique, grid[first])


def _first_time_at(traj: Trajectory, sigma: np.ndarray) -> np.ndarray:
    """The first time [s] at which the combine reaches each ``sigma`` [m], to 1e-9 s
    (bisection from :func:`_time_of_sigma`'s grid), so a time of a window's start lies in
    that window."""
    grid = np.linspace(traj.t_start, traj.t_end, max(2000, int(traj.duration * 10)))
    idx = np.clip(np.searchsorted(traj.sigma(grid), sigma, side="left"), 1, len(grid) - 1)
    lo, hi = grid[idx - 1], grid[idx]
    while np.max(hi - lo) > 1e-9:
        mid = 0.5 * (lo + hi)
        below = traj.sigma(mid) < sigma
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return hi


def plan_formation(
    trajectory: Trajectory,
    vehicles: VehicleSet,
    *,
    offset: tuple[float, float] | None = None,
    config: PlannerConfig | None = None,
    progress=None,
    spans=None,
) -> FormationPlan:
    """Plan the cart deviation along ``trajectory`` (eq. 13), in receding windows.

    ``offset`` is (dx, dy) of eqs 6-7 (default: the vehicles' nominal offset);
    ``progress`` is an optional callable(done_m, total_m) for progress display. ``spans``:
    the :class:`~graincart.planners.followability.Span` s of the trajectory (None: all of
    it is followable); only followable ones are planned, each from a fresh start, and the
    others get a zero-deviation placeholder window (``Window.followable`` False).

    A window that fails is retried (:func:`_window_attempts`: less continuity, a re-seeded
    start, more samples, a shorter window) before it is declared infeasible; planning then
    goes on from a fresh start after it.
    """
    config = config or PlannerConfig()
    offset = tuple(float(v) for v in (offset or vehicles.nominal_offset()))
    check_offset(vehicles, *offset)
    s_start = float(trajectory.sigma(trajectory.t_start)[0])
    s_end = float(trajectory.sigma(trajectory.t_end)[0])
    if not s_end - s_start > 1e-6:
        raise PlannerError(f"trajectory {trajectory.name!r} does not move (length 0 m)")
    ranges = _followable_ranges(trajectory, spans, s_start, s_end)
    if vehicles.mount == "off_axle":
        longest = max([b - a for a, b, ok, _ in ranges if ok] or [0.0])
        window = min(config.window_m or longest, longest)
        _check_heading_step(min((1.0 + FOLD) * window, longest), vehicles.hitch_offset, config)
    solver = SOLVERS[config.solver](backed_off(vehicles), offset, config)
    windows: list[Window] = []
    t_total = 0.0
    for r0, r1, followable, reason in ranges:
        if not followable:
            zero = np.zeros(2 * config.n_coeffs)
            windows.append(
                Window(r0, r1, zero, 0.0, "unfollowable", 0.0, followable=False, reason=reason)
            )
            continue
        report = None if progress is None else lambda s: progress(s - s_start, s_end - s_start)
        done, t_span = _plan_range(trajectory, solver, vehicles, offset, config, r0, r1, report)
        windows += done
        t_total += t_span
    violations = [x for w in windows for x in w.violations]
    return FormationPlan(
        trajectory=trajectory,
        vehicles=vehicles,
        offset=offset,
        config=config,
        windows=tuple(windows),
        feasible=all(w.feasible for w in windows if w.followable),
        violations=tuple(violations),
        solve_time_s=t_total,
        spans=tuple(spans) if spans is not None else None,
    )


def _followable_ranges(traj: Trajectory, spans, s_start: float, s_end: float) -> list:
    """[(sigma0, sigma1, followable, reason)] [m] of the spans; a span of no length along
    the path (a standstill) joins its predecessor."""
    if spans is None:
        return [(s_start, s_end, True, None)]
    out: list = []
    for span in spans:
        a, b = (float(v) for v in traj.sigma([span.t0, span.t1]))
        a, b = max(a, s_start), min(b, s_end)
        if out and (b - a <= 1e-6 or out[-1][2:] == (span.followable, span.reason)):
            out[-1] = (out[-1][0], b, *out[-1][2:])
        else:
            out.append((a, b, span.followable, span.reason))
    return [r for r in out if r[1] - r[0] > 1e-6]


def _plan_range(traj, solver, vehicles, offset, config, r0, r1, progress):
    """Receding windows over [r0, r1] [m] of one followable span; (windows, solve time)."""
    window = min(config.window_m or (r1 - r0), r1 - r0)
    commit = config.commit_m or (window / 2 if config.window_m else window)
    windows: list[Window] = []
    s0, prev, t_total = r0, None, 0.0
    while True:
        s1 = min(s0 + window, r1)
        if r1 - s1 < FOLD * window:  # fold a short remainder into this window
            s1 = r1
        tic = time.perf_counter()
        win = None
        for attempt in _window_attempts(prev, s0, s1, r0, config, vehicles, offset):
            win = _attempt_window(traj, solver, vehicles, offset, attempt)
            if win.feasible:
                break
        if not win.feasible:
            win = _failed_window(traj, vehicles, offset, config, s0, s1, win)
        elapsed = time.perf_counter() - tic
        t_total += elapsed
        windows.append(replace(win, solve_time_s=elapsed))
        if progress is not None:
            progress(win.sigma1)
        if win.sigma1 >= r1:
            break
        prev = windows[-1] if win.feasible else None
        s0 = s0 + min(commit, win.sigma1 - win.sigma0)
    return windows, t_total


@dataclass(frozen=True)
class _Attempt:
    """One way to solve a window: its end [m], fixed leading coefficients, start, samples."""

    s0: float
    s1: float
    fixed: np.ndarray
    x0: np.ndarray
    config: PlannerConfig
    continuity: int | None
    how: str


def _window_attempts(prev, s0, s1, r0, config, vehicles, offset):
    """The attempts for one window, in order: with ``warm_start``, the previous window's
    solution shifted to this one as the start (:func:`warm_start`); the previous window's
    continuity (relaxed down to the position, with ``relax_continuity``) from the zero
    start; a start re-seeded from the previous solution (or, in a first window, the cart
    moved out by R/2); half the window (the same samples, twice as dense); then ``DENSER``
    times the samples."""
    nc = config.n_coeffs
    if prev is None:
        first = s0 == r0 and config.fixed_start
        fixed_sets = [(np.zeros((2, config.fixed_start if first else 0)), None)]
    else:
        start = (s0 - prev.sigma0) / (prev.sigma1 - prev.sigma0)
        ratio = (s1 - s0) / (prev.sigma1 - prev.sigma0)
        shifted = np.stack(
            [shift_polynomial(prev.coeffs[i * nc : (i + 1) * nc], start, ratio) for i in (0, 1)]
        )
        lowest = 0 if config.relax_continuity else config.continuity
        fixed_sets = [(shifted[:, : k + 1], k) for k in range(config.continuity, lowest - 1, -1)]
    if prev is not None and config.warm_start:  # the zero start below is its fall back
        fixed, k = fixed_sets[0]
        x0 = warm_start(shifted, k + 1, (1.0 - start) / ratio)
        yield _Attempt(s0, s1, fixed, x0, config, k, "warm")
    for fixed, k in fixed_sets:
        yield _Attempt(s0, s1, fixed, np.zeros(2 * (nc - fixed.shape[1])), config, k, "cold")
    fixed, k = fixed_sets[-1]
    nfree = nc - fixed.shape[1]
    if prev is not None:
        seed = np.concatenate([shifted[i, fixed.shape[1] :] for i in (0, 1)])
    else:  # the cart moved out, away from the combine, by R / 2
        seed = np.zeros(2 * nfree)
        if fixed.shape[1] == 0:
            seed[nfree] = math.copysign(0.5 * vehicles.deviation_radius, offset[1])
    yield _Attempt(s0, s1, fixed, seed, config, k, "reseeded")
    x0 = np.zeros(2 * nfree)
    if s1 - s0 > 2 * MIN_WINDOW_M:
        if prev is not None:  # the fixed coefficients scale with the window
            ratio = 0.5 * (s1 - s0) / (prev.sigma1 - prev.sigma0)
            shifted = np.stack(
                [shift_polynomial(prev.coeffs[i * nc : (i + 1) * nc], start, ratio) for i in (0, 1)]
            )
            fixed = shifted[:, : fixed.shape[1]]
        yield _Attempt(s0, s0 + 0.5 * (s1 - s0), fixed, x0, config, k, "shorter window")
    dense = replace(config, n_points=DENSER * config.n_points)
    yield _Attempt(s0, s1, fixed_sets[-1][0], x0, dense, k, "more samples")


BACKOFF = 0.01
"""The solver's limits lie this fraction inside the checked ones (the clearance margin
grows by this fraction of R), so that a plan that holds them at the solver's samples holds
the true limits between them (:func:`check_window`)."""


def backed_off(vehicles: VehicleSet) -> VehicleSet:
    """``vehicles`` with the limits the solver enforces: :data:`BACKOFF` inside the true ones."""
    k = 1.0 - BACKOFF
    return vehicles.with_(
        max_hitch=k * vehicles.max_hitch,
        deviation_radius=k * vehicles.deviation_radius,
        clearance_margin=vehicles.clearance_margin + BACKOFF * vehicles.deviation_radius,
        tractor={"max_steer": k * vehicles.tractor.max_steer},
        cart={"spout_radius": k * vehicles.cart.spout_radius},
    )


DENSER = 2  # the "more samples" attempt's sample count, in config.n_points
MIN_WINDOW_M = 5.0  # [m] a window is not halved below this
CHECK_DENSITY = 8  # the independent check's samples per solver sample


def _attempt_window(traj, solver, vehicles, offset, attempt: _Attempt) -> Window:
    """Solve one attempt and check the result at ``CHECK_DENSITY`` times the solver's
    samples: feasible only when the solver converged and that check passes every limit."""
    cfg = attempt.config
    samples = WindowSamples.from_trajectory(traj, attempt.s0, attempt.s1, cfg.n_points)
    times = _time_of_sigma(traj, samples.sigma)
    tight = solver.vehicles
    win, bad = _solve_window(solver, samples, attempt.fixed, attempt.x0, tight, offset, cfg, times)
    if not bad and win.status == "Solve_Succeeded":
        bad = check_window(traj, win.coeffs, attempt.s0, attempt.s1, vehicles, offset, cfg)
    converged = win.status == "Solve_Succeeded"
    return replace(
        win,
        continuity=attempt.continuity,
        n_points=cfg.n_points,
        attempt=attempt.how,
        feasible=converged and not bad,
        violations=tuple(bad),
    )


def check_window(traj, coeffs, s0, s1, vehicles, offset, config) -> list[Violation]:
    """Every limit of eq. 13 (all circle pairs) for deviation ``coeffs`` on [s0, s1] [m], at
    ``CHECK_DENSITY`` times ``config.n_points`` samples: the independent check."""
    n = CHECK_DENSITY * (config.n_points - 1) + 1
    samples = WindowSamples.from_trajectory(traj, s0, s1, n)
    terms, gaps, _ = _evaluate(np.asarray(coeffs), samples, vehicles, offset, config)
    return _violations(terms, gaps, samples, vehicles, config, _time_of_sigma(traj, samples.sigma))


def _failed_window(traj, vehicles, offset, config, s0, s1, last: Window) -> Window:
    """An infeasible window: zero deviation (never a diverged iterate) and, as its
    violations, the converged last attempt's or, when no solve converged, those of the
    nominal formation (``Violation.nominal``), worst first."""
    bad = list(last.violations)
    if last.status != "Solve_Succeeded" or not bad:
        zero = np.zeros(2 * config.n_coeffs)
        bad = [
            replace(v, solver_status=last.status, nominal=True)
            for v in check_window(traj, zero, s0, s1, vehicles, offset, config)
        ]
        if not bad:  # the nominal formation holds, but the solver could not show it
            bad = [
                Violation(
                    "solver",
                    float(_time_of_sigma(traj, np.array([s0]))[0]),
                    s0,
                    math.nan,
                    math.nan,
                    solver_status=last.status,
                    nominal=True,
                )
            ]
    bad.sort(key=_excess_of, reverse=True)
    zero = np.zeros(2 * config.n_coeffs)
    return replace(
        last,
        sigma0=s0,
        sigma1=s1,
        coeffs=zero,
        feasible=False,
        violations=tuple(bad),
        tractor_heading=None,
        n_points=config.n_points,
    )


def _excess_of(v: Violation) -> float:
    """How far ``v`` is past its bound, relative to the bound (metres for collisions)."""
    if not math.isfinite(v.value):
        return math.inf
    scale = abs(v.bound) if v.bound else 1.0
    return abs(v.value - v.bound) / scale


FOLD = 0.25  # a remainder shorter than this many windows joins the last window
MAX_HEADING_STEP = 8.0
"""Off-axle hitch: most sample spacing, in hitch offsets b, of the heading ODE's rule (its
error against an adaptive solver on the default path is within 5e-5 rad at 2 b and 1e-3 rad
at 8 b, tests/test_off_axle.py; wider, its Newton steps can land on a wrong root)."""


def _check_heading_step(longest_m: float, b: float, config: PlannerConfig) -> None:
    step = longest_m / (config.n_points - 1)
    if step > MAX_HEADING_STEP * b:
        need = math.ceil(longest_m / (MAX_HEADING_STEP * b)) + 1
        raise PlannerError(
            f"mount='off_axle': PlannerConfig.n_points={config.n_points} puts the samples of a "
            f"{longest_m:.1f} m window {step:.3g} m apart, more than {MAX_HEADING_STEP:g} x the "
            f"hitch offset b = {b:g} m that the tractor heading's rule allows: use n_points >= "
            f"{need} or a shorter window_m"
        )


def _solve_window(solver, samples, fixed, x0, vehicles, offset, config, times, rounds: int = 4):
    """Solve one window by constraint generation until every sample and circle pair holds.

    Violated circle pairs are added to the slots. With ``config.sample_slots`` (CasADi), the
    NLP first holds a screened subset of the samples and grows by the samples where the
    solution violates a constraint or exceeds the objective, warm-started; a subset that
    outgrows the slots, or a failed solve on it, falls back to every sample.
    """
    nc = config.n_coeffs
    affine = _affine_columns(samples, fixed, nc, offset, config.codegen)
    terms, gaps, theta_x0 = _evaluate_affine(affine, x0, samples, vehicles, config)
    theta = theta_x0
    worst = gaps  # smallest clearance of each pair over the iterates: picks the slots
    k = config.sample_slots if config.solver == "casadi" else None
    subset = None
    if k is not None and k < config.n_points:
        subset = _seed_samples(_excess(terms, 0.0, gaps, vehicles))
        subset = subset if len(subset) <= k else None
    x, z, lam, pair_rounds, screen_rounds, linear_rounds = x0, None, None, 0, 0, 0
    if terms["dev_sq"].max() > 0.0:  # the epigraph variable starts at the start's objective
        z = float(terms["dev_sq"].max())
    while True:
        rows = slice(None) if subset is None else subset
        slots = slots_from_gaps(
            worst[rows], vehicles, config.collision_slots, vehicles.clearance_margin
        )
        part = samples if subset is None else _subsample(samples, subset)
        index = np.arange(len(samples.tau)) if subset is None else subset
        prob = _Problem(
            part,
            fixed,
            slots,
            x,
            z,
            lam,
            window=samples,
            subset=index,
            theta0=theta,
            affine=affine,
        )
        x, objective, status = solver.solve(prob)
        terms, gaps, theta = _evaluate_affine(affine, x, samples, vehicles, config)
        worst = np.minimum(worst, gaps)
        if subset is not None:
            z, lam = objective, prob.lam_g
        if _heading_drift(prob, x, theta) > HEADING_TOL and linear_rounds < LINEAR_ROUNDS:
            linear_rounds += 1  # re-solve on the headings' model at the solution
            continue
        if subset is not None:
            missed = _peaks(_excess(terms, objective, gaps, vehicles), subset)
            if len(subset) + len(missed) > k:  # keep the samples with an active row
                keep = np.flatnonzero(np.abs(lam).max(axis=0) > 0.0)
                subset, lam = subset[keep], lam[:, keep]
            screen_rounds += 1
            if (
                status != "Solve_Succeeded"
                or len(subset) + len(missed) > k
                or (missed.size and screen_rounds >= SCREEN_ROUNDS)
            ):
                subset, x, z, lam, pair_rounds, theta = None, x0, None, None, 0, theta_x0
                continue
            if missed.size:
                subset = np.concatenate([subset, missed])
                continue
        collided = (vehicles.clearance_margin - gaps.min(axis=1) > config.tol).any()
        if not collided or pair_rounds >= rounds - 1:
            break
        pair_rounds += 1
    coeffs = np.asarray(_split(x, fixed, nc), dtype=float)
    # independent of the NLP: the whole chain from the coefficients, every circle pair
    terms, gaps, theta = _evaluate(coeffs, samples, vehicles, offset, config, config.codegen)
    bad = _violations(terms, gaps, samples, vehicles, config, times)
    if status != "Solve_Succeeded":
        bad = [replace(v, solver_status=status) for v in bad]
    window = Window(
        samples.sigma[0], samples.sigma[-1], coeffs, objective, status, 0.0, tractor_heading=theta
    )
    return window, bad


HEADING_TOL = 1e-10  # [rad] off-axle: the headings' model and the ODE agree at a solution
LINEAR_ROUNDS = 20  # off-axle: most re-solves on a new model of the headings per window


def _heading_drift(prob: _Problem, x, theta) -> float:
    """Largest gap [rad] between the headings' first-order model the NLP used and the ODE's
    headings ``theta`` at its solution ``x`` (0 without a model)."""
    if prob.theta_gradient is None:
        return 0.0
    model = prob.theta0 + prob.theta_gradient @ (x - prob.x0)
    return float(np.abs(model - theta).max())


SCREEN_SPREAD = 8  # samples spread evenly over the window in the first screened subset
SCREEN_ROUNDS = 12  # screened solves before a window falls back to every sample


def _excess(terms: dict, z: float, gaps: np.ndarray, vehicles: VehicleSet) -> np.ndarray:
    """Each constraint of eq. 13 at every sample, (N, 8), > 0 when violated: dev^2 - z [m^2],
    the terms of ``formation_terms`` and the clearance shortfall over all pairs [m]."""
    out = np.empty((len(gaps), len(_G_ORDER) + 2))
    out[:, 0] = terms["dev_sq"] - z
    for i, key in enumerate(_G_ORDER, start=1):
        out[:, i] = terms[key]
    out[:, -1] = vehicles.clearance_margin - gaps.min(axis=1)
    return out


def _peaks(excess: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Samples outside ``subset`` where a column of ``excess`` has a local maximum above
    ``SQP_TOL``, each with its larger neighbour (the continuous maximum lies between)."""
    e = excess.copy()
    e[subset] = -np.inf
    peak = e > SQP_TOL
    peak[1:] &= e[1:] >= e[:-1]
    peak[:-1] &= e[:-1] >= e[1:]
    rows, cols = np.nonzero(peak)
    n = len(excess)
    left, right = np.maximum(rows - 1, 0), np.minimum(rows + 1, n - 1)
    side = np.where(excess[left, cols] >= excess[right, cols], left, right)
    return _indices(n, [rows, side], subset)


def _indices(n: int, parts, without=None) -> np.ndarray:
    """The sorted distinct sample indices (< ``n``) in ``parts`` and not in ``without``."""
    mask = np.zeros(n, dtype=bool)
    for part in parts:
        mask[part] = True
    if without is not None:
        mask[without] = False
    return np.flatnonzero(mask)


def _seed_samples(excess: np.ndarray) -> np.ndarray:
    """First screened subset: ``SCREEN_SPREAD`` samples spread over the window and the
    largest sample of each column of ``excess`` (at the start)."""
    return _indices(len(excess), [_spread(len(excess)), np.argmax(excess, axis=0)])


@functools.lru_cache(maxsize=8)
def _spread(n: int) -> np.ndarray:
    """``SCREEN_SPREAD`` sample indices spread evenly over ``n`` samples."""
    return np.round(np.linspace(0, n - 1, SCREEN_SPREAD)).astype(int)


def _subsample(samples: WindowSamples, idx: np.ndarray) -> WindowSamples:
    """The samples ``idx`` of a window."""
    combine = tuple([a[idx] for a in axis] for axis in samples.combine)
    return WindowSamples(samples.sigma[idx], samples.tau[idx], samples.length, combine)
