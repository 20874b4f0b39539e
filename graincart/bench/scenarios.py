"""Named, versioned benchmark scenarios: each a complete set of ``GrainCart-v0`` keywords.

A :class:`Scenario` pins every env keyword that defines the task (trajectory or real track,
preset, sensor noise, delays, slip), so a results file's ``scenario`` block says exactly what
was run. Bump a scenario's ``version`` whenever its ``env_kwargs`` change: results of two
versions are not comparable.

:data:`SCENARIOS` holds the registry. The real-track scenarios (passes of the Montana 2014 wheat
field, OFPE data) are registered only when ``../shared/data`` holds the file
(:data:`SHARED_DATA` is resolved from the package location, not the working directory).

Seeds: :data:`TRAIN_SEEDS` and :data:`EVAL_SEEDS` are disjoint ranges; evaluate on eval seeds
only (:func:`check_eval_seeds`), so a learned policy is never scored on a start it trained on.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import graincart

SHARED_DATA = (Path(graincart.__file__).resolve().parents[2] / "shared" / "data").resolve()
"""``../shared/data`` next to the repository root, links resolved: the real-track scenarios
record this path, so checkouts that reach the same data through a link (a git worktree's
``../shared`` -> ``/work/shared``) write the same scenario and share a results folder."""

MONTANA_2014 = SHARED_DATA / "tracks" / "FarmerB_YE_YLD_2014_sec1west.zip"
"""Montana (FarmerB, section 1 west) 2014 wheat yield-monitor track."""

MONTANA_PASSES = (1, 3)
"""Passes of :data:`MONTANA_2014` used as scenarios: both start clear of the combine and are
shorter than the env's 250 s time limit (100 s and 80 s)."""

TRAIN_SEEDS = range(0, 1000)
"""Env seeds reserved for training."""

EVAL_SEEDS = range(1000, 2000)
"""Env seeds for evaluation, disjoint from :data:`TRAIN_SEEDS`."""


class ScenarioError(ValueError):
    """An unknown scenario name or an invalid seed; the message lists the valid choices."""


@dataclass(frozen=True)
class Scenario:
    """A named, versioned task: ``gym.make("GrainCart-v0", **env_kwargs)``.

    ``env_kwargs`` is stored read-only and must be JSON-serialisable (it goes into every
    results file as is).
    """

    name: str
    version: int
    description: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "env_kwargs", MappingProxyType(dict(self.env_kwargs)))

    def __reduce__(self):  # MappingProxyType does not pickle: rebuild from a plain dict
        return (type(self), (self.name, self.version, self.description, dict(self.env_kwargs)))

    def make_env(self, **overrides: Any):
        """The env of this scenario (``overrides``, e.g. ``render_mode``, replace keywords)."""
        import gymnasium as gym

        return gym.make("GrainCart-v0", **{**self.env_kwargs, **overrides})

    def to_result(self) -> dict[str, Any]:
        """The ``scenario`` block of a results file (:mod:`graincart.bench.results`)."""
        return {"name": self.name, "version": self.version, "env_kwargs": dict(self.env_kwargs)}


def _register(*scenarios: Scenario) -> dict[str, Scenario]:
    registry: dict[str, Scenario] = {}
    for scenario in scenarios:
        if scenario.name in registry or scenario.name == "all":
            raise ValueError(f"scenario name {scenario.name!r} is reserved or taken")
        registry[scenario.name] = scenario
    return registry


def _builtin_scenarios() -> list[Scenario]:
    paper = {"preset": "full-scale", "trajectory": "finishing-pass"}
    scenarios = [
        Scenario(
            "paper-finishing-pass",
            1,
            "Hao et al. (2004) full-scale finishing pass (200 s), ideal sensing and actuation",
            paper,
        ),
        Scenario(
            "lab-robots",
            1,
            "lab-robot preset on the finishing pass scaled to it (the paper's lab test bed)",
            {"preset": "lab", "trajectory": "finishing-pass"},
        ),
        Scenario("straight", 1, "full-scale, one straight pass", {"trajectory": "straight"}),
        Scenario(
            "headland-turn",
            1,
            "full-scale, a pass with a headland turn",
            {"trajectory": "headland-turn"},
        ),
        Scenario("s-curve", 1, "full-scale, an S-shaped pass", {"trajectory": "s-curve"}),
        Scenario(
            "speed-changes",
            1,
            "full-scale, straight pass with combine speed changes",
            {"trajectory": "speed-changes"},
        ),
        Scenario(
            "gnss-10cm",
            1,
            "finishing pass with 10 cm GNSS noise (std per axis)",
            {**paper, "gnss_noise": 0.1},
        ),
        Scenario(
            "gnss-30cm",
            1,
            "finishing pass with 30 cm GNSS noise (std per axis)",
            {**paper, "gnss_noise": 0.3},
        ),
        Scenario(
            "actuation-delay",
            1,
            "finishing pass with commands delayed by 0.3 s",
            {**paper, "actuation_delay": 0.3},
        ),
        Scenario(
            "wheel-slip",
            1,
            "finishing pass with traction and side friction 30 % lower",
            {**paper, "wheel_slip": 0.3},
        ),
        Scenario(
            "off-axle-hitch",
            1,
            "finishing pass, the cart hitched behind the tractor axle (off-axle mount, fig. 1c/d)",
            {**paper, "mount": "off_axle"},
        ),
    ]
    scenarios += [
        Scenario(
            "approach",
            1,
            "unload cycle: the cart starts staged at rest 50-150 m away on harvested ground "
            "(seeded) and must merge before the auger (auto) unloads; a full tank stops the "
            "combine",
            {"trajectory": "straight", "task": "approach", "initial_tank_fill": 0.96},
        ),
        Scenario(
            "depart",
            1,
            "unload cycle: the cart fills in formation, then must peel away 15 m clear of the "
            "combine over harvested ground, not in front of it",
            {"trajectory": "straight", "task": "depart"},
        ),
        Scenario(
            "even-fill",
            1,
            "unload cycle: the spout's aim point moves along the bin front to back as the tank "
            "empties; scored on the evenness of the fill",
            {"trajectory": "straight", "task": "even-fill"},
        ),
    ]
    if MONTANA_2014.is_file():
        scenarios += [
            Scenario(
                f"montana-2014-pass{index}",
                1,
                f"real combine path: Montana 2014 wheat (OFPE FarmerB sec1west), pass {index}",
                {"preset": "full-scale", "track": str(MONTANA_2014), "pass_index": index},
            )
            for index in MONTANA_PASSES
        ]
    return scenarios


SCENARIOS: dict[str, Scenario] = _register(*_builtin_scenarios())
"""All registered scenarios by name (real-track ones only where the data exists)."""


def get_scenario(name: str) -> Scenario:
    """The registered scenario ``name``; :class:`ScenarioError` lists the valid names."""
    try:
        return SCENARIOS[name]
    except (KeyError, TypeError):
        raise ScenarioError(
            f"unknown scenario {name!r}; valid: {', '.join(SCENARIOS)} (or 'all')"
        ) from None


def resolve(names: str | Scenario | Iterable[str | Scenario]) -> list[Scenario]:
    """Scenarios from names, :class:`Scenario` objects, ``"all"`` or a comma-separated string.

    Order is kept, duplicates dropped; an empty selection raises :class:`ScenarioError`.
    """
    if isinstance(names, str | Scenario):
        names = [names]
    chosen: dict[str, Scenario] = {}
    for item in names:
        if isinstance(item, Scenario):
            items = [item]
        else:
            parts = [part.strip() for part in str(item).split(",") if part.strip()]
            items = [
                scenario
                for part in parts
                for scenario in (SCENARIOS.values() if part == "all" else [get_scenario(part)])
            ]
        for scenario in items:
            chosen.setdefault(scenario.name, scenario)
    if not chosen:
        raise ScenarioError(f"no scenarios selected; valid: {', '.join(SCENARIOS)} (or 'all')")
    return list(chosen.values())


def check_eval_seeds(seeds: Iterable[int]) -> list[int]:
    """``seeds`` as a list of ints, refusing any in :data:`TRAIN_SEEDS` or negative ones."""
    seeds = list(seeds)
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int) or s < 0]
    if bad:
        raise ScenarioError(f"seeds must be ints >= 0, got {bad}")
    leaked = [s for s in seeds if s in TRAIN_SEEDS]
    if leaked:
        raise ScenarioError(
            f"seed(s) {leaked} are training seeds ({TRAIN_SEEDS.start}..{TRAIN_SEEDS.stop - 1}); "
            f"evaluate on EVAL_SEEDS ({EVAL_SEEDS.start}..{EVAL_SEEDS.stop - 1})"
        )
    return seeds


def eval_seeds(n: int) -> list[int]:
    """The first ``n`` evaluation seeds."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= len(EVAL_SEEDS):
        raise ScenarioError(f"n must be an int in 1..{len(EVAL_SEEDS)}, got {n!r}")
    return list(EVAL_SEEDS[:n])
