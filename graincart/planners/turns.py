"""Turning a tractor and cart round where there is no room for a forward U-turn.

:func:`plan_turn` searches (A*, over a lattice of poses) for a sequence of short moves that
brings the rig from its pose to near a target pose, heading its way, every sample of both
bodies on free ground: a multi-point turn over harvested ground, or a drive on to where
there is room to turn. Each move is a feedback law run for ``STEP_M`` metres of tractor travel,
so the controller that executes a plan runs the same law and lands where the plan did:

* forward at full lock left, straight, or full lock right (curvature 1/r, 0, -1/r);
* reverse, the tractor's yaw rate steering the hitch angle phi to 0 or to +-``REVERSE_PHI``
  (omega = v sin(phi) / L - 2 |v| (phi - phi*) / L: phi settles at phi*, the cart backs on a
  straight line or an arc), at most the tractor's curvature limit.

The rig model is eqs 11-12 (hitch ``hitch_offset`` behind the tractor's rear axle, axle
``hitch_length`` behind the hitch), integrated every ``SUBSTEP_M``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

STEP_M = 2.0
"""Tractor travel of one move [m]."""
SUBSTEP_M = 0.25
"""Integration step within a move [m]."""
CHECK_EVERY = 4
"""Footprint and hitch checked every this many integration steps."""
BAND_M = 2.0
"""A* expands together the nodes whose estimated total cost lies in one band [m]."""
REVERSE_PHI = 0.5
"""Hitch angle a curving reverse move settles at [rad]."""
CELL_M, HEADING_BINS, HITCH_BIN_RAD = 1.0, 24, 0.25
"""Lattice resolution: position [m], headings a turn, hitch angle [rad]."""
REVERSE_COST, SWITCH_COST = 2.0, 4.0
"""Cost of a metre reversing, and of changing direction, in metres driven forward."""

FORWARD = 1.0
REVERSE = -1.0
MOVES = (
    (FORWARD, 1.0),
    (FORWARD, 0.0),
    (FORWARD, -1.0),
    (REVERSE, 0.0),
    (REVERSE, 1.0),
    (REVERSE, -1.0),
)
"""(direction, steer): forward at full lock left / straight / right; reverse with the hitch
steered to 0, +REVERSE_PHI, -REVERSE_PHI (steer * REVERSE_PHI)."""
_DIRECTIONS = np.array([direction for direction, _ in MOVES])


@dataclass(frozen=True)
class Rig:
    """The tractor and cart as the turn search sees them.

    Attributes:
        hitch_offset: hitch point behind the tractor's rear axle [m].
        hitch_length: hitch point to the cart's axle [m].
        turn_radius: tightest tractor turn [m].
        max_hitch: |hitch angle| limit [rad].
        tractor_points: (n, 2) footprint samples in the tractor frame (rear axle) [m].
        cart_points: (m, 2) footprint samples in the cart frame (axle) [m].
    """

    hitch_offset: float
    hitch_length: float
    turn_radius: float
    max_hitch: float
    tractor_points: np.ndarray
    cart_points: np.ndarray


@dataclass(frozen=True)
class Turn:
    """A found turn: ``moves`` (direction, steer, metres) run one after another, and the
    tractor poses (x, y, theta) [m, rad] after each ``STEP_M`` (``poses``)."""

    moves: list[tuple[float, float, float]]
    poses: np.ndarray


def rect_points(front: float, rear: float, half_width: float, spacing_m: float = 1.5):
    """(n, 2) samples [m] of a rectangle from ``rear`` behind to ``front`` ahead of its
    frame's origin, ``half_width`` either side: along its edges and centre line, at most
    ``spacing_m`` apart along."""
    along = np.linspace(-rear, front, max(2, math.ceil((front + rear) / spacing_m) + 1))
    a, b = np.meshgrid(along, [-half_width, 0.0, half_width])
    return np.c_[a.ravel(), b.ravel()]


def curvature(rig: Rig, direction: float, steer: float, phi) -> np.ndarray:
    """Tractor path curvature [1/m] of a move at hitch angle ``phi`` (tractor heading minus
    cart heading) [rad]."""
    phi = np.asarray(phi, float)
    if direction > 0.0:
        return np.full_like(phi, steer / rig.turn_radius)
    # backwards (v = -1 per metre): omega = v kappa = -sin(phi) / L - 2 (phi - phi*) / L
    length = rig.hitch_length + rig.hitch_offset
    kappa = (np.sin(phi) + 2.0 * (phi - steer * REVERSE_PHI)) / length
    return np.clip(kappa, -1.0 / rig.turn_radius, 1.0 / rig.turn_radius)


def advance(rig: Rig, states: np.ndarray, direction: float, steer: float, metres: float):
    """States (n, 4) = (x, y, theta, psi) (tractor pose, cart heading) after a move of
    ``metres`` of tractor travel, and the (n, k, 4) states every ``SUBSTEP_M``."""
    x, y, th, psi = (states[:, i].copy() for i in range(4))
    d, length = rig.hitch_offset, rig.hitch_length
    n_sub = max(1, round(metres / SUBSTEP_M))
    h = metres / n_sub
    out = np.empty((len(states), n_sub, 4))
    for k in range(n_sub):
        kappa = curvature(rig, direction, steer, _wrap(th - psi))
        v, omega = direction, direction * kappa
        c, s = np.cos(th), np.sin(th)
        hx, hy = v * c + d * omega * s, v * s - d * omega * c
        psi = psi + h * (hy * np.cos(psi) - hx * np.sin(psi)) / length
        x, y, th = x + h * v * c, y + h * v * s, th + h * omega
        out[:, k] = np.stack([x, y, th, psi], axis=1)
    return out[:, -1], out


def footprint(rig: Rig, states: np.ndarray) -> np.ndarray:
    """(..., n + m, 2) world points of both bodies at states (..., 4) [m]."""
    x, y, th, psi = (states[..., i, None] for i in range(4))
    d, length = rig.hitch_offset, rig.hitch_length
    cx = x - d * np.cos(th) - length * np.cos(psi)
    cy = y - d * np.sin(th) - length * np.sin(psi)
    tp, cp = rig.tractor_points, rig.cart_points
    tractor = np.stack(
        [
            x + tp[:, 0] * np.cos(th) - tp[:, 1] * np.sin(th),
            y + tp[:, 0] * np.sin(th) + tp[:, 1] * np.cos(th),
        ],
        axis=-1,
    )
    cart = np.stack(
        [
            cx + cp[:, 0] * np.cos(psi) - cp[:, 1] * np.sin(psi),
            cy + cp[:, 0] * np.sin(psi) + cp[:, 1] * np.cos(psi),
        ],
        axis=-1,
    )
    return np.concatenate([tractor, cart], axis=-2)


def plan_turn(
    rig: Rig,
    start,
    target,
    free: Callable[[np.ndarray], np.ndarray],
    max_cost_m: float = 150.0,
    reach_m: float = 8.0,
    facing_rad: float = math.pi / 4,
    straight_rad: float = 0.35,
    off_free_m: float = 8.0,
    open_ground: Callable[[np.ndarray], np.ndarray] | None = None,
    crop_cost_m: float = 10.0,
    max_nodes: int = 40_000,
) -> Turn | None:
    """The cheapest moves (metres, reversing counted ``REVERSE_COST`` times, a change of
    direction ``SWITCH_COST`` m; A* search) from ``start`` (x, y, theta, psi) to within
    ``reach_m`` of ``target`` (x, y, theta), heading within ``facing_rad`` of its theta and
    the hitch within ``straight_rad`` of straight, every sample's footprint ``free`` ((k, 2)
    points -> (k,) bool) and the hitch within ``max_hitch`` (a move from a pose beyond it,
    never further out than there: a jackknifed rig may straighten); None if none costs at most
    ``max_cost_m`` or none is found among ``max_nodes`` lattice poses. A rig that starts
    off free ground (on crop) may take up to ``off_free_m`` of moves to get back onto it.

    With ``open_ground`` (points -> bool: where a rig may go at all, e.g. off holes and
    vehicles) the ground that is not ``free`` (standing crop) is allowed at ``crop_cost_m``
    per metre: the turn that runs over the least crop, for a rig boxed in."""
    start = np.asarray(start, float).reshape(1, 4)
    goal = _Goal(*(float(v) for v in target), reach_m, facing_rad, straight_rad, rig.turn_radius)
    tree = _Tree(start, clean=bool(free(footprint(rig, start)[0]).all()))
    seen = set(_keys(start).tolist())
    frontier = np.array([0])
    buckets: dict[float, list[np.ndarray]] = {}
    while True:
        done = tree.clean[frontier] & goal.reached(tree.states[frontier])
        if done.any():
            return tree.turn(int(frontier[np.argmax(done)]))
        states, cost = tree.states[frontier], tree.cost[frontier]
        may_leave = ~tree.clean[frontier] & (cost < off_free_m)
        came = tree.move[frontier]
        # a pose bent past the limit may move if no sample bends it further
        limit = np.maximum(np.abs(_wrap(states[:, 2] - states[:, 3])), rig.max_hitch)[:, None]
        for m, (direction, steer) in enumerate(MOVES):
            nxt, path = advance(rig, states, direction, steer, STEP_M)
            checked = path[:, CHECK_EVERY - 1 :: CHECK_EVERY]
            phi = _wrap(checked[..., 2] - checked[..., 3])
            ok = (np.abs(phi) <= limit).all(axis=1)
            on_free, on_open = np.zeros(len(ok), bool), np.zeros(len(ok), bool)
            if ok.any():
                pts = footprint(rig, checked[ok]).reshape(-1, 2)
                on_free[ok] = free(pts).reshape(ok.sum(), -1).all(axis=1)
                if open_ground is not None:
                    on_open[ok] = open_ground(pts).reshape(ok.sum(), -1).all(axis=1)
            ok &= (on_free | may_leave) if open_ground is None else on_open
            fresh = [
                i
                for i, key in zip(np.flatnonzero(ok), _keys(nxt[ok]).tolist(), strict=True)
                if key not in seen and not seen.add(key)
            ]
            if not fresh:
                continue
            switch = (came[fresh] >= 0) & (_DIRECTIONS[came[fresh]] != direction)
            step = STEP_M * (1.0 if direction > 0 else REVERSE_COST)
            new_cost = cost[fresh] + step + SWITCH_COST * switch
            if open_ground is not None:
                new_cost += crop_cost_m * STEP_M * ~on_free[fresh]
            nodes = tree.add(nxt[fresh], frontier[fresh], m, new_cost, on_free[fresh])
            rank = np.floor((new_cost + goal.estimate(nxt[fresh])) / BAND_M) * BAND_M
            for f in np.unique(rank):
                buckets.setdefault(float(f), []).append(nodes[rank == f])
        if not buckets or min(buckets) > max_cost_m or tree.size > max_nodes:
            return None
        frontier = np.concatenate(buckets.pop(min(buckets)))


class _Tree:
    """The search's nodes: state (x, y, theta, psi), parent, move, cost, clean (footprint
    on free ground), in arrays that double when full."""

    def __init__(self, start: np.ndarray, clean: bool):
        self.start, self.size = start, 1
        self.states = np.empty((1024, 4))
        self.parent = np.empty(1024, np.int64)
        self.move = np.empty(1024, np.int64)
        self.cost = np.empty(1024)
        self.clean = np.empty(1024, bool)
        self.states[0], self.parent[0], self.move[0], self.cost[0] = start[0], -1, -1, 0.0
        self.clean[0] = clean

    def add(self, states, parents, move: int, cost, clean) -> np.ndarray:
        n, first = len(states), self.size
        while first + n > len(self.cost):
            for name in ("states", "parent", "move", "cost", "clean"):
                old = getattr(self, name)
                grown = np.empty((2 * len(old), *old.shape[1:]), old.dtype)
                grown[: len(old)] = old
                setattr(self, name, grown)
        new = slice(first, first + n)
        self.states[new], self.parent[new], self.move[new] = states, parents, move
        self.cost[new], self.clean[new] = cost, clean
        self.size = first + n
        return np.arange(first, first + n)

    def turn(self, node: int) -> Turn:
        chain = []
        while self.parent[node] >= 0:
            chain.append(node)
            node = int(self.parent[node])
        chain.reverse()
        moves: list[tuple[float, float, float]] = []
        for k in chain:
            direction, steer = MOVES[self.move[k]]
            if moves and moves[-1][:2] == (direction, steer):
                moves[-1] = (direction, steer, moves[-1][2] + STEP_M)
            else:
                moves.append((direction, steer, STEP_M))
        return Turn(moves, np.vstack([self.start[:, :3], self.states[chain, :3]]))


@dataclass(frozen=True)
class _Goal:
    """Where a turn ends: within ``reach_m`` of (x, y), heading within ``facing_rad`` of
    theta, the hitch within ``straight_rad`` of straight."""

    x: float
    y: float
    theta: float
    reach_m: float
    facing_rad: float
    straight_rad: float
    turn_radius: float

    def reached(self, states: np.ndarray) -> np.ndarray:
        x, y, th, psi = states.T
        near = np.hypot(self.x - x, self.y - y) <= self.reach_m
        facing = np.abs(_wrap(th - self.theta)) <= self.facing_rad
        return near & facing & (np.abs(_wrap(th - psi)) <= self.straight_rad)

    def estimate(self, states: np.ndarray) -> np.ndarray:
        """Metres still to drive, at least: to within reach, or the turn still to make."""
        x, y, th, _ = states.T
        off = np.maximum(np.hypot(self.x - x, self.y - y) - self.reach_m, 0.0)
        turn = np.maximum(np.abs(_wrap(th - self.theta)) - self.facing_rad, 0.0)
        return np.maximum(off, self.turn_radius * turn)


def _keys(states: np.ndarray) -> np.ndarray:
    """One int64 lattice cell per state (position, heading, hitch angle)."""
    x, y, th, psi = states.T
    ix = np.floor(x / CELL_M).astype(np.int64) + (1 << 20)
    iy = np.floor(y / CELL_M).astype(np.int64) + (1 << 20)
    ih = np.floor(np.mod(th, 2 * math.pi) / (2 * math.pi / HEADING_BINS)).astype(np.int64)
    ip = np.floor((_wrap(th - psi) + math.pi) / HITCH_BIN_RAD).astype(np.int64)
    return ((ix * (1 << 21) + iy) * HEADING_BINS + ih) * 64 + ip


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi
