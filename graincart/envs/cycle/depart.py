"""``task="depart"``: the cart starts in formation, fills, and must peel away.

The auger runs as in following (from ``unload_start_s`` until the tank is empty or the cart
full). When it stops, the cart is released (``release_time_s``) and must leave the combine:
the episode ends ``"departed"`` once every gap between the tractor-cart and the combine is
at least ``DEPART_CLEARANCE_M``. Cutting in front of the combine means driving over the
standing crop ahead of its header (``crop_run_over_m2``), cutting into it a collision. The
episode also ends at the end of the combine's path: a cart still beside it has not departed
(``depart_time_s`` None).

Readouts: ``depart_time_s`` (release to departure), ``crop_run_over_m2``, ``combine_idle_s``.
"""

from __future__ import annotations

from graincart.envs.cycle.ground import CropTask

DEPART_CLEARANCE_M = 15.0
"""Gap to the combine [m] (full-scale) at which the cart has departed."""


class DepartTask(CropTask):
    """The depart task (module docstring)."""

    ground_m = 60.0

    def reset(self, rng) -> None:
        super().reset(rng)
        self.release_time_s = self._departed_s = None

    def released(self) -> bool:
        """Whether the auger has finished (the cart may leave)."""
        return self.release_time_s is not None

    def advance(self, action, speed_scale: float = 1.0) -> None:
        super().advance(action, speed_scale)
        s = self.state
        if self.release_time_s is None and self.world.combines[0].auger == "done":
            self.release_time_s = s.time_s
        if (
            self.released()
            and self._departed_s is None
            and s.min_clearance_m >= DEPART_CLEARANCE_M * self.scale
        ):
            self._departed_s = s.time_s
            if self.end_reason is None:
                self.end_reason = "departed"

    def cycle_metrics(self) -> dict:
        out = super().cycle_metrics()
        if self._departed_s is not None:
            out["depart_time_s"] = self._departed_s - self.release_time_s
        return out
