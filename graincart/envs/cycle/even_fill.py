"""``task="even-fill"``: formation following that fills the bin evenly, front to back.

The spout's aim point moves along the bin's centre line from its front to its back as the
combine's tank empties (:func:`graincart.planners.dispatch.spout_target` at the share of this
unload done, ``transferred / (transferred + tank)``, its running maximum; ``AIM_MARGIN_M``
inside the spout circle): the observation's spout error and the ``formation`` reward term
are measured to it, not to the bin centre.

The fill profile: each step's transferred grain lands where the spout is along the bin, spread
uniformly over ``SPREAD_M`` either side (the stream's footprint and the pile's slump: an
estimate), clipped to the bin. ``fill_evenness`` = 1 - total-variation distance between the
profile over ``SLICES`` slices of the bin and a level fill: 1 for a level fill, 0.2 for one
heap under a spout held still (its 1 m spread covers 2 of the 10 slices).
"""

from __future__ import annotations

import math

import numpy as np

from graincart.envs.task import FormationTask
from graincart.planners.dispatch import spout_target

AIM_MARGIN_M = 0.5
"""The aim point stays this far inside the spout circle [m] (full-scale 2.5 m radius)."""
SPREAD_M = 0.5
"""Grain spreads this far either side of the spout's landing point [m]."""
SLICES = 10
"""Slices of the bin's length in ``fill_evenness``."""
_CELLS_PER_SLICE = 10


class EvenFillTask(FormationTask):
    """The even-fill task (module docstring)."""

    def __init__(self, scenario):
        super().__init__(scenario)
        cart = self.vehicles.cart
        self._margin = AIM_MARGIN_M * cart.spout_radius / 2.5
        self._cell_m = cart.bin_length / (SLICES * _CELLS_PER_SLICE)
        self._spread = max(1, round(SPREAD_M * cart.bin_length / 5.0 / self._cell_m))

    def reset(self, rng) -> None:
        super().reset(rng)
        self._profile = np.zeros(SLICES * _CELLS_PER_SLICE)
        self._share = 0.0
        self._aim = self._aim_of_state()

    def _aim_of_state(self) -> float:
        """The aim for the share of the unload done so far (never moving back: the tank
        refills once the auger has stopped)."""
        s, cart = self.state, self.vehicles.cart
        moved = s.transferred_kg + s.tank_kg
        self._share = max(self._share, s.transferred_kg / moved if moved > 0 else 1.0)
        return spout_target(self._share * cart.capacity_kg, cart, self._margin)[0]

    def aim_x(self) -> float:
        return self._aim

    def aim_distance(self) -> float:
        s = self.state
        c, k = math.cos(s.cart_theta), math.sin(s.cart_theta)
        return math.hypot(
            s.spout_x - s.cart_x - self._aim * c, s.spout_y - s.cart_y - self._aim * k
        )

    def advance(self, action, speed_scale: float = 1.0) -> None:
        before = self.state.transferred_kg
        super().advance(action, speed_scale)
        s, cart = self.state, self.vehicles.cart
        moved = s.transferred_kg - before
        if moved > 0.0:
            c, k = math.cos(s.cart_theta), math.sin(s.cart_theta)
            along = (s.spout_x - s.cart_x) * c + (s.spout_y - s.cart_y) * k  # cart frame x
            u = (cart.bin_front - along) / self._cell_m  # cells from the bin's front
            n = len(self._profile)
            i = min(max(int(u), 0), n - 1)
            lo, hi = max(i - self._spread, 0), min(i + self._spread + 1, n)
            self._profile[lo:hi] += moved / (hi - lo)
        self._aim = self._aim_of_state()

    def fill_profile(self) -> np.ndarray:
        """Grain per slice of the bin, front to back [kg]."""
        return self._profile.reshape(SLICES, _CELLS_PER_SLICE).sum(axis=1)

    def cycle_metrics(self) -> dict:
        out = super().cycle_metrics()
        total = self._profile.sum()
        if total > 0:
            share = self.fill_profile() / total
            out["fill_evenness"] = 1.0 - 0.5 * float(np.abs(share - 1.0 / SLICES).sum())
        return out
