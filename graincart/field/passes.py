"""Splitting a track into passes (long, roughly straight runs) and headland turns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from graincart.field.track import Track

SegmentKind = Literal["pass", "turn"]


@dataclass(frozen=True)
class Segment:
    """A pass or a turn: track samples ``row_start`` to ``row_end - 1``, times t0..t1 [s].

    ``index`` counts segments of the same kind from 0 in time order.
    """

    kind: SegmentKind
    index: int
    row_start: int
    row_end: int
    t0: float
    t1: float

    def __len__(self) -> int:
        return self.row_end - self.row_start


def segment_passes(
    track: Track,
    *,
    min_pass_length_m: float = 50.0,
    turn_window_m: float = 8.0,
    max_turn_rad: float = 0.35,
) -> list[Segment]:
    """Passes and turns covering every sample of ``track`` in order.

    A sample is turning when the direction of travel over the ``turn_window_m`` [m] of path
    before it and the one after it differ by more than ``max_turn_rad`` [rad]. Runs of
    straight samples at least ``min_pass_length_m`` [m] long are passes; the rest are turns.
    Where the track has a ``pass`` column with more than one value, a change of pass number
    also ends a pass. Segments never span two parts of the track (see ``Track.n_parts``).
    """
    n = len(track)
    part = track.columns.get("part", np.zeros(n, dtype=int))
    straight = np.empty(n, dtype=bool)
    arc = np.empty(n)
    for lo, hi in _runs(part):
        arc[lo:hi], straight[lo:hi] = _straight(
            track.x[lo:hi], track.y[lo:hi], turn_window_m, max_turn_rad
        )
    boundary = np.r_[True, part[1:] != part[:-1]]
    pass_number = track.columns.get("pass")
    if pass_number is not None and np.unique(pass_number).size > 1:
        boundary |= np.r_[True, pass_number[1:] != pass_number[:-1]]

    pieces: list[list] = []  # [kind, start, stop]
    for lo, hi in _runs(np.cumsum(boundary | np.r_[True, straight[1:] != straight[:-1]])):
        long_enough = arc[hi - 1] - arc[lo] >= min_pass_length_m
        kind = "pass" if straight[lo] and long_enough else "turn"
        if kind == "turn" and pieces and pieces[-1][0] == "turn" and part[lo] == part[lo - 1]:
            pieces[-1][2] = hi
        else:
            pieces.append([kind, lo, hi])

    counters = {"pass": 0, "turn": 0}
    segments = []
    for kind, lo, hi in pieces:
        segments.append(
            Segment(kind, counters[kind], lo, hi, float(track.t[lo]), float(track.t[hi - 1]))
        )
        counters[kind] += 1
    return segments


def _straight(
    x: np.ndarray, y: np.ndarray, window: float, max_turn: float
) -> tuple[np.ndarray, np.ndarray]:
    """Arc length [m] and a not-turning flag per sample of one continuous piece of track."""
    arc = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    back_s = np.maximum(arc - window, 0.0)
    ahead_s = np.minimum(arc + window, arc[-1])
    bx, by = x - np.interp(back_s, arc, x), y - np.interp(back_s, arc, y)
    ax, ay = np.interp(ahead_s, arc, x) - x, np.interp(ahead_s, arc, y) - y
    turn = np.abs(np.angle(np.exp(1j * (np.arctan2(ay, ax) - np.arctan2(by, bx)))))
    both_sides = (arc - back_s >= window / 2) & (ahead_s - arc >= window / 2)
    return arc, ~(both_sides & (turn > max_turn))


def _runs(labels: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index ranges of the runs of equal labels."""
    edges = np.flatnonzero(np.diff(labels)) + 1
    return list(zip(np.r_[0, edges].tolist(), np.r_[edges, len(labels)].tolist(), strict=True))
