"""Figures of a formation plan in the style of Hao et al. (2004), figs 7, 8 and 10.

* :func:`figure7`: snapshot sequences of the combine (body and header), the tractor and
  the cart, drawn to scale from :meth:`graincart.vehicles.Combine.outline` (and the
  tractor's and cart's) at their planned poses, pre-optimisation (nominal offset) beside
  post-optimisation; snapshots where any collision circles overlap are drawn in red.
* :func:`figure8`: the spout-to-cart-centre distance against the cart's ``spout_radius``
  and the hitch angle against +-``max_hitch``, over time, nominal and optimised (and
  simulated, when a tracking simulation is given).
* :func:`trajectories_figure`: the combine path, the cart and tractor references (nominal
  and optimised) and the simulated tractor and cart, with the tracking error over time.

Matplotlib is imported inside the functions and only :class:`matplotlib.figure.Figure`
objects are used (Agg canvas, no pyplot), so nothing is left in pyplot's global state.
Every function writes a PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graincart.planners.formation import FormationPlan, pair_gaps, spout_and_bin

COLORS = {
    "combine": "tab:green",
    "tractor": "tab:blue",
    "cart": "tab:orange",
    "collision": "red",
    "spout": "k",
}
DPI = 120


def _figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def planned_span(plan: FormationPlan) -> tuple[float, float]:
    """(t0, t1) [s] covered by the plan's windows: the whole trajectory when feasible, up
    to the end of the last solved window when planning stopped at an infeasible one."""
    traj = plan.trajectory
    t0, t1 = traj.t_start, traj.t_end
    if not plan.windows:
        return t0, t0
    sigma_end = plan.windows[-1].sigma1
    if sigma_end >= float(traj.sigma(t1)[0]) - 1e-9:
        return t0, t1
    grid = np.linspace(t0, t1, max(2000, int(traj.duration * 10)))
    sigma = traj.sigma(grid)
    return t0, float(grid[min(np.searchsorted(sigma, sigma_end), grid.size - 1)])


def evaluation_times(plan: FormationPlan, step: float = 0.1, min_samples: int = 500) -> np.ndarray:
    """Sample times [s] over :func:`planned_span`, ``step`` apart (finer for short plans)."""
    t0, t1 = planned_span(plan)
    if not t1 > t0:
        return np.array([t0])
    n = max(min_samples, int(np.ceil((t1 - t0) / step)) + 1)
    return np.linspace(t0, t1, n)


def snapshot_count(plan: FormationPlan, lo: int = 8, hi: int = 12) -> int:
    """Snapshots for fig. 7: about one per two formation lengths of track, in [lo, hi]."""
    c = plan.vehicles.combine
    length = c.header_front + c.body_rear
    return int(np.clip(round(plan.trajectory.length / (2.0 * length)), lo, hi))


def snapshot_times(plan: FormationPlan, n: int | None = None) -> np.ndarray:
    """``n`` instants (default :func:`snapshot_count`) equally spaced in time over the
    planned span, ends included."""
    t0, t1 = planned_span(plan)
    return np.linspace(t0, t1, snapshot_count(plan) if n is None else n)


def _place(corners: np.ndarray, x: float, y: float, theta: float) -> np.ndarray:
    """Body-frame points (M, 2) placed at pose (x, y, theta) in the world."""
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    return corners @ rot.T + np.array([x, y])


def _closed(points: np.ndarray) -> np.ndarray:
    return np.vstack([points, points[:1]])


def colliding(plan: FormationPlan, t, *, nominal: bool) -> np.ndarray:
    """Boolean mask: True at the times ``t`` where any mover circle overlaps the combine's."""
    return colliding_vehicles(plan, t, nominal=nominal).any(axis=1)


def colliding_vehicles(plan: FormationPlan, t, *, nominal: bool) -> np.ndarray:
    """(N, 2) booleans: does the tractor (column 0) / the cart (column 1) overlap the
    combine at each time ``t``? (The combine is in every overlap.)"""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    gaps, pairs = pair_gaps(plan.poses(t, nominal=nominal), plan.vehicles)
    mover = np.array([name for name, _, _ in pairs])
    hit = gaps < 0
    return np.stack(
        [hit[:, mover == "tractor"].any(axis=1), hit[:, mover == "cart"].any(axis=1)], axis=1
    )


def draw_formation(
    ax,
    plan: FormationPlan,
    t: float,
    *,
    nominal: bool,
    colors: dict | None = None,
    lw=1.0,
    circles: bool = False,
):
    """Draw the combine (body, header, auger), tractor and cart (bin, tongue) at time ``t``.

    ``colors`` maps vehicle names ("combine", "tractor", "cart") to colours that override
    :data:`COLORS`, e.g. red for the vehicles in a collision; ``lw`` is a line width or a
    dict of them by vehicle; ``circles`` adds the collision circles (fig. 3a), dotted.
    """
    v = plan.vehicles
    colors = {**COLORS, **(colors or {})}
    st = plan.states(np.array([t]), nominal=nominal)
    poses = {
        "combine": (st.combine.x[0], st.combine.y[0], st.combine.theta[0]),
        "tractor": (st.tractor.x[0], st.tractor.y[0], st.tractor.theta[0]),
        "cart": (st.cart.x[0], st.cart.y[0], st.cart.theta[0]),
    }
    shapes = {
        "combine": v.combine.outline(),
        "tractor": v.tractor.outline(),
        "cart": v.cart.outline(),
    }
    for name, outline in shapes.items():
        col = colors[name]
        width = lw.get(name, 1.0) if isinstance(lw, dict) else lw
        for part, pts in outline.items():
            world = _place(pts, *poses[name])
            if part == "tongue":
                ax.plot(world[:, 0], world[:, 1], color=col, lw=width)
            else:
                ax.plot(*_closed(world).T, color=col, lw=width)
        if circles:
            from matplotlib.patches import Circle as CirclePatch

            vehicle = {"combine": v.combine, "tractor": v.tractor, "cart": v.cart}[name]
            for c in vehicle.collision_circles():
                centre = _place(np.array([[c.x, c.y]]), *poses[name])[0]
                ax.add_patch(CirclePatch(centre, c.r, fill=False, color=col, lw=0.7, ls=":"))
    # Unloading auger from its pivot to the spout, and the spout itself.
    auger = np.array(
        [[v.combine.auger_pivot_x, v.combine.auger_pivot_y], [v.combine.spout_x, v.combine.spout_y]]
    )
    world = _place(auger, *poses["combine"])
    ax.plot(world[:, 0], world[:, 1], color=colors["combine"], lw=0.7, ls="--")
    ax.plot(*st.spout[0], marker="x", ms=4, color=colors["spout"], lw=0)


def _line(**kwargs):
    from matplotlib.lines import Line2D

    return Line2D([], [], **kwargs)


def _legend_handles(with_collision: bool = True):
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=COLORS["combine"], label="combine (body, header, auger)"),
        Line2D([], [], color=COLORS["tractor"], label="tractor"),
        Line2D([], [], color=COLORS["cart"], label="grain cart (bin, tongue)"),
        Line2D([], [], color="k", marker="x", lw=0, label="auger spout"),
        Line2D([], [], color="0.6", lw=0.8, label="combine path"),
    ]
    if with_collision:
        handles += [
            Line2D([], [], color=COLORS["collision"], lw=1.8, label="vehicles in a collision"),
            Line2D(
                [],
                [],
                color=COLORS["collision"],
                lw=3,
                alpha=0.35,
                label="cart path where the formation collides",
            ),
        ]
    return handles


def _min_clearance(plan: FormationPlan, t, *, nominal: bool) -> np.ndarray:
    """Smallest circle clearance [m] between the movers and the combine at times ``t``."""
    gaps, _ = pair_gaps(plan.poses(np.atleast_1d(t), nominal=nominal), plan.vehicles)
    return gaps.min(axis=1)


def _formation_bounds(plan: FormationPlan, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower-left, upper-right) corners [m] of every vehicle outline at time ``t``, for both
    the nominal and the optimised plan."""
    v = plan.vehicles
    points = []
    for nominal in (True, False):
        st = plan.states(np.array([t]), nominal=nominal)
        for unit, vehicle in (
            (st.combine, v.combine),
            (st.tractor, v.tractor),
            (st.cart, v.cart),
        ):
            for pts in vehicle.outline().values():
                points.append(_place(pts, unit.x[0], unit.y[0], unit.theta[0]))
    points = np.vstack(points)
    return points.min(axis=0), points.max(axis=0)


def _draw_snapshot(
    ax, plan: FormationPlan, t: float, *, nominal: bool, hit, circles: bool = False
) -> None:
    """One snapshot, the colliding vehicles (and the combine they hit) in red."""
    tractor_hit, cart_hit = (bool(h) for h in hit)
    red = {
        name: COLORS["collision"]
        for name, bad in (
            ("combine", tractor_hit or cart_hit),
            ("tractor", tractor_hit),
            ("cart", cart_hit),
        )
        if bad
    }
    draw_formation(
        ax, plan, t, nominal=nominal, colors=red, lw={n: 1.8 for n in red}, circles=circles
    )


def figure7(
    plan: FormationPlan,
    path,
    *,
    n_snapshots: int | None = None,
    t_eval: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """Fig. 7: snapshot sequences before (nominal offset) and after optimisation.

    Top row: ``n_snapshots`` instants (default :func:`snapshot_count`) equally spaced in
    time along the track; the vehicles
    of a snapshot whose collision circles overlap are red, and the cart path is marked red
    wherever the finer grid ``t_eval`` collides. Bottom row: both plans enlarged at the
    instant of the optimised plan's smallest clearance, with the collision circles.
    """
    t_eval = evaluation_times(plan) if t_eval is None else t_eval
    snaps = snapshot_times(plan, n_snapshots)
    # Size the top row to the track's shape (equal aspect), the enlarged row square.
    both = [plan.states(t_eval, nominal=n) for n in (True, False)]
    xs = np.concatenate([np.r_[b.combine.x, b.cart.x, b.tractor.x] for b in both])
    ys = np.concatenate([np.r_[b.combine.y, b.cart.y, b.tractor.y] for b in both])
    pad = 2.0 * (plan.vehicles.combine.header_front + plan.vehicles.combine.body_rear)
    aspect = (np.ptp(ys) + pad) / (np.ptp(xs) + pad)
    top_h = float(np.clip(6.5 * aspect, 2.5, 8.0)) + 0.8
    fig = _figure((14, top_h + 6.6))
    grid = fig.add_gridspec(2, 2, height_ratios=[top_h, 6.0])
    # An infeasible solution may wander far off: then each panel gets its own limits.
    share = {"sharex": None, "sharey": None}
    top = [fig.add_subplot(grid[0, 0])]
    if plan.feasible:
        share = {"sharex": top[0], "sharey": top[0]}
    top.append(fig.add_subplot(grid[0, 1], **share))
    bottom = [fig.add_subplot(grid[1, 0])]
    bottom.append(fig.add_subplot(grid[1, 1], sharex=bottom[0], sharey=bottom[0]))
    combine = plan.states(t_eval, nominal=True).combine
    clearance = _min_clearance(plan, t_eval, nominal=False)
    t_zoom = float(t_eval[int(np.argmin(clearance))])
    for ax, zoom, nominal, label in (
        (top[0], bottom[0], True, "(a) pre-optimisation: nominal offset"),
        (
            top[1],
            bottom[1],
            False,
            "(b) post-optimisation" + ("" if plan.feasible else ": INFEASIBLE, must not be driven"),
        ),
    ):
        ax.plot(combine.x, combine.y, color="0.6", lw=0.8, zorder=0)
        cart = plan.states(t_eval, nominal=nominal).cart
        hit = colliding(plan, t_eval, nominal=nominal)
        for axis in (ax, zoom):
            axis.plot(
                np.where(hit, cart.x, np.nan),
                np.where(hit, cart.y, np.nan),
                color=COLORS["collision"],
                lw=3,
                alpha=0.35,
                zorder=0,
            )
        snap_hit = colliding_vehicles(plan, snaps, nominal=nominal)
        for t, h in zip(snaps, snap_hit, strict=True):
            _draw_snapshot(ax, plan, float(t), nominal=nominal, hit=h)
        n_hit = int(hit.sum())
        ax.set_title(
            f"{label}\n{int(snap_hit.any(axis=1).sum())}/{len(snaps)} snapshots collide; "
            f"{n_hit}/{len(t_eval)} samples collide"
        )
        # Enlarged snapshot with the path around it.
        zoom_hit = colliding_vehicles(plan, [t_zoom], nominal=nominal)[0]
        zoom.plot(combine.x, combine.y, color="0.6", lw=0.8, zorder=0)
        _draw_snapshot(zoom, plan, t_zoom, nominal=nominal, hit=zoom_hit, circles=True)
        gap = float(_min_clearance(plan, t_zoom, nominal=nominal)[0])
        zoom.set_title(
            f"({'c' if nominal else 'd'}) enlarged at t = {t_zoom:.1f} s: circle clearance "
            f"{gap:.3f} m"
        )
        for axis in (ax, zoom):
            axis.set_xlabel("x [m]")
            axis.set_aspect("equal", adjustable="box")  # shared axes: equal scale by the box
            axis.grid(True, lw=0.3)
    lo, hi = _formation_bounds(plan, t_zoom)
    centre, half = (lo + hi) / 2.0, 0.6 * float((hi - lo).max())
    bottom[0].set_xlim(centre[0] - half, centre[0] + half)
    bottom[0].set_ylim(centre[1] - half, centre[1] + half)
    for ax in (top[0], bottom[0]):
        ax.set_ylabel("y [m]")
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncols=4, fontsize=8)
    bottom[1].legend(
        handles=[
            _line(color="0.3", lw=0.7, ls=":", label="collision circles (fig. 3a)"),
        ],
        loc="upper right",
        fontsize=8,
        title="the optimised plan's closest approach",
        title_fontsize=8,
    )
    fig.suptitle(title or f"Snapshot sequences: {plan.vehicles.name}, {plan.trajectory.name}")
    return _save(fig, path)


def spout_distance(states) -> np.ndarray:
    """Distance [m] from the auger spout to the cart's bin centre."""
    return np.linalg.norm(states.spout - states.bin_center, axis=1)


def simulated_spout_distance(plan: FormationPlan, combine_sim, tractor_sim) -> tuple:
    """(t, distance [m]) from the spout of the simulated combine to the bin centre of the
    simulated cart, on the tractor simulation's times."""
    t = tractor_sim.t
    cx, cy, ch = (np.interp(t, combine_sim.t, combine_sim.pose[:, i]) for i in range(3))
    kx, ky, kh = tractor_sim.cart.T
    (sx, sy), (bx, by) = spout_and_bin(
        plan.vehicles,
        ([cx], [cy]),
        ([np.cos(ch)], [np.sin(ch)]),
        ([kx], [ky]),
        ([np.cos(kh)], [np.sin(kh)]),
    )
    return t, np.hypot(sx - bx, sy - by)


def figure8(
    plan: FormationPlan,
    path,
    *,
    t_eval: np.ndarray | None = None,
    sims: dict | None = None,
    title: str | None = None,
) -> Path:
    """Fig. 8: (a) spout-to-cart-centre distance and (b) hitch angle over time.

    Nominal and optimised plans, against ``cart.spout_radius`` and +-``max_hitch``;
    ``sims`` ({"tractor": SimResult, "combine": SimResult}) adds the simulated run.
    """
    t_eval = evaluation_times(plan) if t_eval is None else t_eval
    v = plan.vehicles
    nom = plan.states(t_eval, nominal=True)
    opt = plan.states(t_eval)
    fig = _figure((10, 7))
    ax_a, ax_b = fig.subplots(2, 1, sharex=True)
    ax_a.plot(t_eval, spout_distance(nom), color="0.5", ls="--", label="pre-optimisation")
    ax_a.plot(t_eval, spout_distance(opt), color="tab:blue", label="post-optimisation")
    ax_b.plot(t_eval, nom.hitch, color="0.5", ls="--", label="pre-optimisation")
    ax_b.plot(t_eval, opt.hitch, color="tab:blue", label="post-optimisation")
    if sims and sims.get("tractor") is not None:
        tractor = sims["tractor"]
        if sims.get("combine") is not None:
            ts, dist = simulated_spout_distance(plan, sims["combine"], tractor)
            ax_a.plot(ts, dist, color="tab:orange", lw=0.9, ls=":", label="simulated tracking")
        ax_b.plot(
            tractor.t, tractor.hitch, color="tab:orange", lw=0.9, ls=":", label="simulated tracking"
        )
    r = v.cart.spout_radius
    ax_a.axhline(r, color="red", lw=1.2, label=f"bin limit {r:g} m")
    worst = float(np.nanmax(np.r_[spout_distance(nom), spout_distance(opt)]))
    ax_a.set_ylim(0.0, min(max(1.15 * r, 1.05 * worst), 4.0 * r))
    ax_a.set_ylabel("spout to cart centre [m]")
    ax_a.set_title("(a) auger spout to cart (bin) centre distance")
    lim = v.max_hitch
    for sign in (1, -1):
        ax_b.axhline(
            sign * lim, color="red", lw=1.2, label=f"limit ±{lim:.3f} rad" if sign > 0 else None
        )
    worst = float(np.nanmax(np.abs(np.r_[nom.hitch, opt.hitch])))
    top = min(max(1.15 * lim, 1.05 * worst), np.pi)
    ax_b.set_ylim(-top, top)
    ax_b.set_ylabel("hitch angle β [rad]")
    ax_b.set_xlabel("time t [s]")
    ax_b.set_title("(b) cart hitch angle")
    for ax in (ax_a, ax_b):
        ax.grid(True, lw=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title or f"Vehicle constraints: {v.name}, {plan.trajectory.name}")
    return _save(fig, path)


def trajectories_figure(
    plan: FormationPlan,
    path,
    *,
    t_eval: np.ndarray | None = None,
    sims: dict | None = None,
    title: str | None = None,
) -> Path:
    """Paths (fig. 10 style) and, with ``sims``, the tracking error over time.

    Left: combine path, cart and tractor references (optimised solid, nominal cart
    dashed), simulated tractor and cart. Right: position error [m] of each simulated
    vehicle against its reference.
    """
    t_eval = evaluation_times(plan) if t_eval is None else t_eval
    nom = plan.states(t_eval, nominal=True)
    opt = plan.states(t_eval)
    has_sim = bool(sims) and any(s is not None for s in sims.values())
    fig = _figure((14, 7) if has_sim else (8, 7))
    if has_sim:
        ax, ax_err = fig.subplots(1, 2, width_ratios=[1.3, 1])
    else:
        ax, ax_err = fig.subplots(1, 1), None
    ax.plot(opt.combine.x, opt.combine.y, color=COLORS["combine"], lw=1.4, label="combine")
    ax.plot(nom.cart.x, nom.cart.y, color="0.5", ls="--", lw=0.9, label="cart, nominal reference")
    ax.plot(opt.cart.x, opt.cart.y, color=COLORS["cart"], lw=1.4, label="cart reference")
    ax.plot(
        opt.tractor.x, opt.tractor.y, color=COLORS["tractor"], lw=1.4, label="tractor reference"
    )
    if has_sim:
        tractor = sims.get("tractor")
        combine = sims.get("combine")
        if tractor is not None:
            ax.plot(
                *tractor.pose[:, :2].T, color="navy", ls=":", lw=1.2, label="tractor, simulated"
            )
            ax.plot(
                *tractor.cart[:, :2].T, color="saddlebrown", ls=":", lw=1.2, label="cart, simulated"
            )
        if combine is not None:
            ax.plot(
                *combine.pose[:, :2].T,
                color="darkgreen",
                ls=":",
                lw=1.2,
                label="combine, simulated",
            )
        refs = {"combine": opt.combine, "cart": opt.cart, "tractor": opt.tractor}
        runs = {
            "combine": (combine, None if combine is None else combine.pose),
            "cart": (tractor, None if tractor is None else tractor.cart),
            "tractor": (tractor, None if tractor is None else tractor.pose),
        }
        for name, (sim, xy) in runs.items():
            if sim is None:
                continue
            ref = refs[name]
            rx = np.interp(sim.t, t_eval, ref.x)
            ry = np.interp(sim.t, t_eval, ref.y)
            err = np.hypot(xy[:, 0] - rx, xy[:, 1] - ry)
            ax_err.plot(sim.t, err, color=COLORS[name], lw=1.0, label=name)
        ax_err.set_xlabel("time t [s]")
        ax_err.set_ylabel("position error |actual − reference| [m]")
        ax_err.set_title("Tracking error (Samson controller, k1 = k2 = k3 = 0.5)")
        ax_err.set_yscale("symlog", linthresh=1e-3)  # the lab's start error and mm after
        ax_err.grid(True, lw=0.3)
        ax_err.legend(loc="best", fontsize=8)
    start = (opt.combine.x[0], opt.combine.y[0])
    ax.plot(*start, marker="o", color="k", ms=4, lw=0, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Reference and simulated trajectories")
    fig.suptitle(title or f"Trajectories: {plan.vehicles.name}, {plan.trajectory.name}")
    return _save(fig, path)
