"""A collision shield for fleet commands: the last word before :meth:`World.step_fleet`.

Every control step the shield rolls each vehicle forward ``horizon_s`` under the proposed
commands: each combine along its track at its speed scale, each tractor at its commanded
speed (reached within ``max_accel``) and yaw rate, its cart behind it by the trailer
kinematics of eqs 11-12 (the cart's heading turns at the hitch point's sideways speed over
the hitch length). It measures the gap between the world's own collision rectangles
(combine body and header, tractor body, cart bin) at each sample. A pair *conflicts* when its
predicted gap falls below ``margin_m`` and below its gap now: moves that keep or open a gap
are always allowed, so the shield never holds a vehicle that is getting out of the way.

Conflicts are resolved by stopping vehicles, cheapest first: a cart brakes before a combine
is held (a held combine costs harvest time, a collision costs the machines), of two carts
the one with the higher index brakes first. A braked cart is rolled out braking, so if it
cannot stop in time its other party stops too. The cart unloading from (or departing) a
combine is not checked against that combine: the formation planner keeps their clearance.
"""

from __future__ import annotations

import math

import numpy as np

from graincart.envs.world import World, axis_box, wrap_angle

CLOSING_TOLERANCE_M = 0.02
"""A pair's predicted gap must fall this much below its gap now to count as closing [m]
(moving along a standing vehicle keeps the gap to within the rollout's error)."""


def straightening_reverse(world: World, j: int, speed: float) -> tuple[float, float]:
    """World (speed, turn) backing cart j at ``speed`` [m/s], its yaw rate steering the
    hitch angle phi back to straight: with the cart's heading rate v sin(phi) / L
    backwards, omega = v sin(phi) / L - k phi gives dphi/dt = -k phi (backing with no yaw
    rate folds a bent rig further)."""
    v, unit = -speed, world.carts[j]
    phi = wrap_angle(unit.tr[2] - unit.ka[2])
    length = world.vehicles.cart.hitch_length + world.vehicles.hitch_offset
    omega = v * math.sin(phi) / length - 2.0 * abs(v) / length * phi
    if world.vehicles.tractor_model == "car":
        return v, math.atan(omega * world.vehicles.tractor.wheelbase / v)
    return v, omega


_CORNERS = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])


def _corner_gaps(pose_a, box_a, pose_b, box_b) -> np.ndarray:
    """(N, K) smallest signed distances [m] from the corners of rectangles a to rectangles b;
    poses (N, K, 3) of the rectangles' frames, boxes (N, 4) as
    :func:`~graincart.envs.world.axis_box`."""
    lx = box_a[:, None, 0] + _CORNERS[None, :, 0] * box_a[:, None, 2]  # (N, 4)
    ly = box_a[:, None, 1] + _CORNERS[None, :, 1] * box_a[:, None, 3]
    ca, sa = np.cos(pose_a[..., 2])[..., None], np.sin(pose_a[..., 2])[..., None]  # (N, K, 1)
    cb, sb = np.cos(pose_b[..., 2])[..., None], np.sin(pose_b[..., 2])[..., None]
    dx = pose_a[..., 0, None] + ca * lx[:, None] - sa * ly[:, None] - pose_b[..., 0, None]
    dy = pose_a[..., 1, None] + sa * lx[:, None] + ca * ly[:, None] - pose_b[..., 1, None]
    ex = np.abs(cb * dx + sb * dy - box_b[:, None, None, 0]) - box_b[:, None, None, 2]
    ey = np.abs(cb * dy - sb * dx - box_b[:, None, None, 1]) - box_b[:, None, None, 3]
    outside = np.hypot(np.maximum(ex, 0.0), np.maximum(ey, 0.0))
    gap = np.where((ex > 0.0) | (ey > 0.0), outside, np.maximum(ex, ey))
    return gap.min(axis=-1)


def rectangle_gaps(pose_a, box_a, pose_b, box_b) -> np.ndarray:
    """(N, K) signed gaps [m] between rectangles a and b (see :func:`_corner_gaps`): the gap
    of two convex polygons is attained at a corner of one of them; negative: overlap."""
    n = len(box_a)  # both ways in one call
    both = _corner_gaps(
        np.concatenate([pose_a, pose_b]),
        np.concatenate([box_a, box_b]),
        np.concatenate([pose_b, pose_a]),
        np.concatenate([box_b, box_a]),
    )
    return np.minimum(both[:n], both[n:])


class CollisionShield:
    """Stops the vehicles whose commands would bring them within ``margin_m`` [m] of another
    in the next ``horizon_s`` [s], sampled every ``step_s`` [s] (see the module docstring);
    a cart braked ``escape_after_s`` [s] for a vehicle that stands too creeps ``escape_m``
    [m] away where a move opens the gap; a cart that has held a combine ``evict_after_s``
    [s] drives out of its path, over standing crop if it must (:meth:`_evict`); and
    a combine held ``release_after_s`` [s] (a deadlock nothing resolved) goes on for
    ``release_s`` [s]. Vehicles are numbered combines first, then carts."""

    def __init__(
        self,
        world: World,
        margin_m: float = 0.4,
        horizon_s: float = 3.0,
        step_s: float = 0.25,
        escape_after_s: float = 5.0,
        escape_m: float = 4.0,
        release_after_s: float = 120.0,
        release_s: float = 30.0,
        evict_after_s: float = 45.0,
    ):
        v = world.vehicles
        self.world, self.margin_m, self.step_s = world, margin_m, step_s
        self.escape_after_s, self.escape_m = escape_after_s, escape_m
        self.release_after_s, self.release_s = release_after_s, release_s
        self.evict_after_s = evict_after_s
        self._held_for: dict[int, int] = {}
        """Held combine -> the cart (vehicle number) it was last held for."""
        self._evicting: dict[int, int] = {}
        """Cart -> the combine whose path it is driving out of."""
        self.evictions = 0
        self._braked_since: dict[int, tuple[int, float]] = {}
        self._held_since: dict[int, float] = {}
        self._escaping: dict[int, tuple[tuple[float, float], tuple[float, float]]] = {}
        """Cart -> (escape move, where it began): kept up to ``escape_m`` while it conflicts
        with nothing."""
        self._released_until: dict[int, float] = {}
        self.times = np.arange(step_s, horizon_s + 1e-9, step_s)
        self._horizon_s = float(self.times[-1])
        combine = v.combine.outline()
        self._boxes_combine = np.array([axis_box(combine["body"]), axis_box(combine["header"])])
        self._boxes_rig = np.array(
            [axis_box(v.tractor.outline()["body"]), axis_box(v.cart.outline()["bin"])]
        )
        boxes = self._boxes_rig
        self._rig_corners = (
            boxes[:, 0, None] + _CORNERS[:, 0] * boxes[:, 2, None],
            boxes[:, 1, None] + _CORNERS[:, 1] * boxes[:, 3, None],
        )
        """(x, y) [m] of the corners of the tractor body and the cart bin in their frames."""
        self._swath_half_m = float(
            (abs(self._boxes_combine[:, 1]) + self._boxes_combine[:, 3]).max()
        )
        """Half the width of a combine's swept lane (body or header) [m]."""
        self._circles = [
            [math.hypot(*b[:2]) + math.hypot(*b[2:]) for b in boxes]
            for boxes in (self._boxes_combine, self._boxes_rig)
        ]
        """Per rectangle (combines', then rigs'), its centre's distance from its frame's
        origin plus its half diagonal [m]."""
        # plain floats (numpy scalars are slow in the per-step arithmetic; the same values)
        reach = [float(np.hypot(*(abs(b[:2]) + b[2:]))) for b in self._boxes_combine]
        self._reach_combine = max(reach)
        self._reach_rig = v.cart.hitch_length + v.hitch_offset
        self._reach_rig += max(float(np.hypot(*(abs(b[:2]) + b[2:]))) for b in self._boxes_rig)
        self._speed_combine = v.combine.max_speed
        self.overrides = 0
        """Commands the shield has overridden so far (a cart braked or a combine held)."""
        self._formation: set[tuple[int, int]] = set()
        self.escapes = 0
        """Escape moves given so far (a braked cart backing or creeping out of the way)."""
        self.braked: dict[int, int] = {}
        """At the last call: each braked cart -> the vehicle it was braked for (combines
        numbered first, then carts)."""

    def _combine_poses(self, i: int, scale: float) -> np.ndarray:
        """(2, K + 1, 3) poses (now, then at the sample times) of combine i's body and header
        frames (one frame) at speed scale ``scale``."""
        c = self.world.combines[i]
        rate = scale if c.state != "done" and not c.held else 0.0
        taus = np.minimum(c.tau + self.times * rate, c.track.t_end)
        poses = np.array([c.pose, *(c.track.pose(t) for t in taus.tolist())])
        return np.stack([poses, poses])

    def _rig_poses(self, j: int, command) -> np.ndarray:
        """(2, K + 1, 3) tractor and cart poses of rig j, now and at the sample times, under
        ``command`` (speed, turn): speed reached within ``max_accel``, the cart behind by the
        trailer kinematics (eqs 11-12)."""
        w = self.world
        tr, unit = w.vehicles.tractor, w.carts[j]
        x, y, th, vx, vy, _ = unit.tr
        psi = unit.ka[2]
        v = vx * math.cos(th) + vy * math.sin(th)
        v_cmd = min(max(command[0], -tr.max_reverse_speed), tr.max_speed)
        turn = command[1]
        d, length, h = w.vehicles.hitch_offset, w.vehicles.cart.hitch_length, self.step_s
        dv = tr.max_accel * h
        car = w.vehicles.tractor_model == "car"
        tractor, cart = [unit.tr[:3]], [unit.ka[:3]]
        for _ in self.times:
            v += min(max(v_cmd - v, -dv), dv)
            omega = v * math.tan(turn) / tr.wheelbase if car else turn
            c, s = math.cos(th), math.sin(th)
            hx, hy = v * c + d * omega * s, v * s - d * omega * c  # hitch point velocity
            psi += h * (hy * math.cos(psi) - hx * math.sin(psi)) / length
            x, y, th = x + h * v * c, y + h * v * s, th + h * omega
            cart_x = x - d * math.cos(th) - length * math.cos(psi)
            cart_y = y - d * math.sin(th) - length * math.sin(psi)
            tractor.append((x, y, th))
            cart.append((cart_x, cart_y, psi))
        return np.array([tractor, cart])

    def _candidates(self, commands, scales) -> list[tuple[int, int]]:
        """Vehicle pairs that could come within the margin over the horizon."""
        w = self.world
        n_c = len(w.combines)
        # (x, y, speed, reach) of each vehicle
        reach_c, reach_r = self._reach_combine, self._reach_rig
        near = [(*c.pose[:2], math.hypot(*c.vel[:2]) + 0.5, reach_c) for c in w.combines]
        for cmd, u in zip(commands, w.carts, strict=True):
            tr = u.tr
            near.append((tr[0], tr[1], max(abs(cmd[0]), math.hypot(tr[3], tr[4])), reach_r))
        horizon, margin = self._horizon_s, self.margin_m
        still: dict[int, bool] = {}  # of the vehicles near another only
        pairs = []
        for a in range(len(near)):
            if a < n_c and w.combines[a].gone:
                continue
            xa, ya, va, ra = near[a]
            for b in range(max(a + 1, n_c), len(near)):
                xb, yb, vb, rb = near[b]
                if math.hypot(xa - xb, ya - yb) >= ra + rb + (va + vb) * horizon + margin:
                    continue
                for k in (a, b):
                    if k not in still:
                        still[k] = self._still(k, commands, scales)
                if not (still[a] and still[b]):
                    pairs.append((a, b))
        return pairs

    def _still(self, k: int, commands, scales) -> bool:
        """Whether vehicle k stands and is commanded to stand (two still ones cannot close)."""
        w = self.world
        n_c = len(w.combines)
        if k < n_c:
            c = w.combines[k]
            return scales[k] == 0.0 or c.held or c.state == "done"
        speed, turn = commands[k - n_c]
        unit = w.carts[k - n_c]
        rotating = turn != 0.0 and w.vehicles.tractor_model != "car"
        moving = math.hypot(*unit.tr[3:5]) > 0.05 or abs(unit.tr[5]) > 0.01
        return speed == 0.0 and not rotating and not moving

    def _poses(self, k: int, commands, scales) -> np.ndarray:
        """(2, K + 1, 3) frames of vehicle k's two rectangles, now and at the sample times."""
        w = self.world
        n_c = len(w.combines)
        if k < n_c:
            return self._combine_poses(k, scales[k])
        if self._still(k, commands, scales):
            unit = w.carts[k - n_c]
            now = np.array([unit.tr[:3], unit.ka[:3]])
            return np.repeat(now[:, None], len(self.times) + 1, axis=1)
        return self._rig_poses(k - n_c, commands[k - n_c])

    def _conflicts(self, pairs, poses) -> list[tuple[int, int]]:
        """The pairs whose predicted gap falls below the margin (zero for a formation pair)
        and below their gap now;
        ``poses`` maps each vehicle to :meth:`_poses`. Rectangle pairs whose bounding circles
        stay apart by the margin are not measured."""
        if self._far_apart(pairs, poses):
            return []
        n_c = len(self.world.combines)
        ia, ib = np.array(pairs).T
        pose_a = np.stack([poses[a] for a in ia])  # (P, 2, K + 1, 3)
        pose_b = np.stack([poses[b] for b in ib])
        box_a = np.where((ia < n_c)[:, None, None], self._boxes_combine, self._boxes_rig)
        box_b = np.where((ib < n_c)[:, None, None], self._boxes_combine, self._boxes_rig)
        pose_a, pose_b = pose_a[:, _RA], pose_b[:, _RB]  # (P, 4, K + 1, 3): all four pairings
        box_a, box_b = box_a[:, _RA], box_b[:, _RB]  # (P, 4, 4)

        def centre(pose, box):
            c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
            bx, by = box[..., 0, None], box[..., 1, None]
            return pose[..., 0] + c * bx - s * by, pose[..., 1] + s * bx + c * by

        (xa, ya), (xb, yb) = centre(pose_a, box_a), centre(pose_b, box_b)
        radii = np.hypot(box_a[..., 2], box_a[..., 3]) + np.hypot(box_b[..., 2], box_b[..., 3])
        near = (np.hypot(xa - xb, ya - yb) - radii[..., None]).min(axis=-1) < self.margin_m
        if not near.any():
            return []
        gaps = np.full(near.shape + (pose_a.shape[2],), np.inf)
        gaps[near] = rectangle_gaps(pose_a[near], box_a[near], pose_b[near], box_b[near])
        gaps = gaps.min(axis=1)  # (P, K + 1)
        now, ahead = gaps[:, 0], gaps[:, 1:].min(axis=1)
        margin = [0.0 if pair in self._formation else self.margin_m for pair in pairs]
        hit = (ahead < np.asarray(margin)) & (ahead < now - CLOSING_TOLERANCE_M)
        return [pair for pair, h in zip(pairs, hit, strict=True) if h]

    def _far_apart(self, pairs, poses) -> bool:
        """Whether no rectangle pair of ``pairs`` comes near (:meth:`_conflicts`' test): the
        bounding boxes of each two frames' paths stay apart by more than the margin plus
        the reach of their rectangles' bounding circles from the frame origins."""
        n_c = len(self.world.combines)
        ks = list({k for pair in pairs for k in pair})
        xy = np.stack([poses[k] for k in ks])[..., :2]  # (vehicles, 2 frames, K + 1, 2)
        lows, highs = xy.min(axis=2).tolist(), xy.max(axis=2).tolist()
        boxes = {k: (lo, hi) for k, lo, hi in zip(ks, lows, highs, strict=True)}
        for a, b in pairs:
            (lo_a, hi_a), (lo_b, hi_b) = boxes[a], boxes[b]
            reach_a = self._circles[0 if a < n_c else 1]
            reach_b = self._circles[0 if b < n_c else 1]
            for fa, fb in zip(_RA.tolist(), _RB.tolist(), strict=True):
                gx = max(lo_b[fb][0] - hi_a[fa][0], lo_a[fa][0] - hi_b[fb][0], 0.0)
                gy = max(lo_b[fb][1] - hi_a[fa][1], lo_a[fa][1] - hi_b[fb][1], 0.0)
                if math.hypot(gx, gy) <= self.margin_m + reach_a[fa] + reach_b[fb] + 1e-6:
                    return False
        return True

    def _closing(self, k: int, other: int, poses) -> float:
        """How far [m] vehicle k's own motion over the horizon brings its frames nearer to
        where the other's frames are now (negative: it moves away)."""
        mine, theirs = poses[k][:, :, :2], poses[other][:, 0, :2]
        now = np.hypot(*(mine[:, None, 0] - theirs[None]).transpose(2, 0, 1)).min()
        then = np.hypot(*(mine[:, None, -1] - theirs[None]).transpose(2, 0, 1)).min()
        return float(now - then)

    def _may_stop(self, k: int, scales) -> bool:
        """Whether the shield may stop vehicle k: any cart; a combine that moves and is not
        let go after a deadlock (held ``release_after_s``, free for ``release_s``)."""
        if k >= len(self.world.combines):
            return True
        return scales[k] > 0.0 and self.world.time_s >= self._released_until.get(k, -math.inf)

    def _stop(self, k: int, commands, scales) -> None:
        n_c = len(self.world.combines)
        if k < n_c:
            scales[k] = 0.0
        else:
            commands[k - n_c] = (0.0, commands[k - n_c][1])

    def __call__(self, commands, scales, formation=frozenset()) -> tuple[list, list]:
        """Safe (commands, scales): ``commands[j]`` (speed, turn) of cart j, ``scales[i]`` the
        speed scale of combine i; ``formation`` holds the (cart, combine) pairs unloading,
        kept only from touching (their planner keeps the clearance). Each
        conflict stops the one vehicle whose stop resolves it (a cart before a combine; of
        two carts, the one driving into the other), else both; a cart braked for a vehicle
        that stands too gets an escape move (:meth:`_escape`) where one opens the gap."""
        commands, scales = list(commands), list(scales)
        self.braked = {}
        n_c = len(self.world.combines)
        self._formation = {(i, n_c + j) for j, i in formation}
        pairs = self._candidates(commands, scales)
        if not pairs:  # nothing near: no vehicle held, braked or escaping any more
            self._held_since.clear()
            self._braked_since.clear()
            self._escaping.clear()
            self._evicting.clear()
            return commands, scales
        poses = {k: self._poses(k, commands, scales) for k in {k for p in pairs for k in p}}
        stopped: set[int] = set()
        checked = list(pairs)
        while pairs:
            conflicts = self._conflicts(pairs, poses)
            if not conflicts:
                break
            a, b = conflicts[0]
            options = [k for k in (a, b) if k not in stopped and self._may_stop(k, scales)]
            options.sort(key=lambda k: (k < n_c, -self._closing(k, a + b - k, poses)))
            chosen = options
            for k in options:
                trial_commands, trial_scales = list(commands), list(scales)
                self._stop(k, trial_commands, trial_scales)
                trial = dict(poses)
                trial[k] = self._poses(k, trial_commands, trial_scales)
                if not self._conflicts([(a, b)], trial):
                    chosen = [k]
                    break
            if not chosen:
                pairs.remove((a, b))  # both stand already: nothing more to stop
                continue
            for k in chosen:
                self._stop(k, commands, scales)
                poses[k] = self._poses(k, commands, scales)
                stopped.add(k)
                if k >= n_c:
                    self.braked[k - n_c] = a + b - k
                elif a + b - k >= n_c:
                    self._held_for[k] = a + b - k
            self.overrides += len(chosen)
        now = self.world.time_s
        for i in range(n_c):
            if i not in stopped:
                self._held_since.pop(i, None)
                self._held_for.pop(i, None)
            elif now - self._held_since.setdefault(i, now) >= self.release_after_s:
                self._released_until[i] = now + self.release_s  # a deadlock: let it go on
        for j in [j for j in self._braked_since if j not in self.braked]:
            del self._braked_since[j]
        for j, (move, start) in list(self._escaping.items()):
            unit = self.world.carts[j]
            if move[0] < 0.0:  # backing: steer the hitch straight from where it is now
                move = straightening_reverse(self.world, j, -move[0])
            trial = {**poses, n_c + j: self._rig_poses(j, move)}
            mine = [p for p in checked if n_c + j in p]
            if math.dist(unit.tr[:2], start) >= self.escape_m or self._conflicts(mine, trial):
                del self._escaping[j]
            else:
                commands[j], poses[n_c + j] = move, trial[n_c + j]  # go on with the escape
                self.braked.pop(j, None)
        for i, since in self._held_since.items():
            m = self._held_for.get(i)
            if m is not None and now - since >= self.evict_after_s:
                self._evicting.setdefault(m - n_c, i)
        for j, i in list(self._evicting.items()):
            if not self._evict(j, i, checked, poses, commands):
                del self._evicting[j]
        for j, other in list(self.braked.items()):
            if j in self._escaping or j in self._evicting:
                continue
            since = self._braked_since.setdefault(j, (other, now))
            if since[0] != other:
                self._braked_since[j] = since = (other, now)
            if self._still(other, commands, scales) and now - since[1] >= self.escape_after_s:
                self._escape(j, checked, poses, commands)  # both stand: creep out of the way
        return commands, scales

    def _escape(self, j: int, pairs, poses, commands) -> None:
        """Give braked cart j the first of the escape moves (back with its hitch steered
        straight, straight on,
        or on at full lock either way, slowly) that conflicts with nothing (see
        :meth:`_conflicts`) and keeps its tractor and cart off standing crop and holes; it
        keeps standing if none does."""
        w = self.world
        k = len(w.combines) + j
        mine = [pair for pair in pairs if k in pair]
        moves = self._slow_moves(j)
        paths = {move: self._rig_poses(j, move) for move in moves}
        crop = w.crop
        for move in moves:
            off_crop = crop is None or crop.free_points(paths[move][:, :, :2].reshape(-1, 2)).all()
            if off_crop and not self._conflicts(mine, {**poses, k: paths[move]}):
                break
        else:
            return
        commands[j], poses[k] = move, paths[move]
        self._escaping[j] = (move, tuple(w.carts[j].tr[:2]))
        self.escapes += 1

    def _slow_moves(self, j: int) -> list[tuple[float, float]]:
        """Cart j's slow (speed, turn) moves out of the way: back with its hitch steered
        straight, straight on, on at full lock either way."""
        w = self.world
        lock = w.vehicles.tractor.max_steer if w.vehicles.tractor_model == "car" else 0.5
        back = straightening_reverse(w, j, min(1.0, w.vehicles.tractor.max_reverse_speed))
        return [back, (1.0, 0.0), (1.0, lock), (1.0, -lock)]

    def _evict(self, j: int, i: int, pairs, poses, commands) -> bool:
        """Drive cart j on out of standing combine i's path (a deadlock: the cart stands in
        its way, the shield holds it): of the slow moves of :meth:`_escape`, the one that
        conflicts with nothing, keeps off holes and takes the rig farthest out to the side
        it is on, over standing crop if it must. False once the rig is clear of the
        combine's swath by the margin or far from it, or no move takes it farther out."""
        w, n_c = self.world, len(self.world.combines)
        k = n_c + j
        cx, cy, tc = w.combines[i].pose
        cs, sn = math.cos(tc), math.sin(tc)
        now = np.array([w.carts[j].tr[:3], w.carts[j].ka[:3]])[:, None]
        lx, ly = self._rig_corners

        def lateral(path: np.ndarray) -> np.ndarray:  # the rig's box corners at its end [m]
            x, y, th = (path[:, -1, d, None] for d in range(3))
            px, py = x + np.cos(th) * lx - np.sin(th) * ly, y + np.sin(th) * lx + np.cos(th) * ly
            return cs * (py - cy) - sn * (px - cx)

        side = 1.0 if lateral(now).sum() >= 0.0 else -1.0
        swath = self._swath_half_m

        def out(path: np.ndarray) -> float:  # how far the rig is out of the swath [m]
            return float((side * lateral(path)).min()) - swath

        if out(now) >= self.margin_m or math.dist(now[0, 0, :2], (cx, cy)) > 8.0 * swath:
            return False
        back, straight, lock_left, lock_right = self._slow_moves(j)
        mine = [pair for pair in pairs if k in pair]
        best, gain = None, 0.05
        for move in (lock_left, lock_right, back, straight):
            path = self._rig_poses(j, move)
            if w.crop is not None and not w.crop.open_points(path[:, :, :2].reshape(-1, 2)).all():
                continue
            farther = out(path) - out(now)
            if farther > gain and not self._conflicts(mine, {**poses, k: path}):
                best, gain = (move, path), farther
        if best is None:
            return False
        commands[j], poses[k] = best
        self.braked.pop(j, None)
        self.evictions += 1
        return True


_RA, _RB = np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])
"""The four pairings of two vehicles' two rectangles."""
