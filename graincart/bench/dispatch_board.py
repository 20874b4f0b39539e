"""The logistics leaderboard of cart dispatch: baseline dispatchers and learned policies on
the same fields and evaluation seeds (paired): the 200 x 110 m rectangle, the embedded
default field or a real boundary (``field``, harvested whole).

An entry is ``heuristic`` or ``optimising`` (the model-based baseline's dispatchers), or
``rllib-ppo:DIR`` / ``sb3-ppo:DIR`` (a run folder of ``graincart train-dispatch``). Every
(entry, field, fleet, seed) episode is one file
``OUT/episodes/<entry>__[<field>__]<fleet>__seed<S>.json`` (a rerun skips those written);
with the ray engine each is a Ray task. The seed draws the field's procedural yield map
(:class:`graincart.agents.dispatch.DispatchScenario`); it must not be a training seed.
``rllib-ppo`` policies play every cart through
:class:`~graincart.agents.dispatch.FleetDecisions`; ``sb3-ppo`` plays ``cart_0`` of
``GrainCartField-v0`` (:class:`~graincart.agents.dispatch.FieldDecisions`), the baseline
runs the other carts.

:func:`render_board` writes ``OUT/LOGISTICS.md`` from every episode file: a section per
field, in it per fleet each entry's mean over seeds with a 95 % percentile-bootstrap CI
(:mod:`graincart.bench.stats`), the IQM of combine idle, and the paired difference of
combine idle to the heuristic dispatcher on the same seeds, with its CI.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from graincart.agents.dispatch import (
    BASELINES,
    REWARD_WEIGHTS,
    DispatchError,
    DispatchScenario,
    FieldDecisions,
    check_eval_seeds,
    run_episode,
    run_field_episode,
)
from graincart.atomic import atomic_path
from graincart.bench.stats import bootstrap_ci, iqm

LEARNED = ("rllib-ppo", "sb3-ppo")
BOARD_FILE = "LOGISTICS.md"


def parse_entry(text: str) -> tuple[str, str, str | None]:
    """A baseline (``heuristic``, ``optimising``), ``rllib-ppo:DIR`` or
    ``sb3-ppo:DIR`` (``NAME=`` in front renames it) -> (name, kind, run folder or None)."""
    name, sep, spec = text.partition("=")
    if not sep:
        name, spec = "", text
    kind, _, run = spec.partition(":")
    if kind in BASELINES and not run:
        return name or kind, kind, None
    if kind in LEARNED and run:
        if not (Path(run) / "run.json").is_file():
            raise DispatchError(f"--policy {text}: {run} is not a train-dispatch run folder")
        return name or f"{kind}-{Path(run).name}", kind, run
    raise DispatchError(
        f"--policy {text!r}: expected heuristic, optimising, rllib-ppo:DIR or sb3-ppo:DIR"
    )


def scenario_of(
    kind: str, run: str | None, fleet: str | None, field: str | None = None
) -> DispatchScenario:
    """The scenario an entry is evaluated on: the run's own (learned), or the default one
    with ``fleet`` (``NxM``) combines and carts on ``field`` (a boundary file or
    ``"default"``, harvested whole: truncated at ``graincart harvest``'s limit; None: the
    rectangle); a learned run with another fleet or field raises."""
    if run is not None:
        trained = DispatchScenario(**json.loads((Path(run) / "run.json").read_text())["scenario"])
        if fleet is not None and fleet != f"{trained.combines}x{trained.carts}":
            raise DispatchError(
                f"{run} was trained on fleet {trained.combines}x{trained.carts}, not {fleet}"
            )
        if field is not None and field != trained.field:
            raise DispatchError(f"{run} was trained on {trained.field_label}, not --field {field}")
        return trained
    if field is None:
        return with_fleet(DispatchScenario(), fleet or "2x2")
    return with_fleet(DispatchScenario(field=field, max_field_s=None), fleet or "2x2")


def with_fleet(scenario: DispatchScenario, fleet: str) -> DispatchScenario:
    """``scenario`` with the combines and carts of ``fleet`` (``NxM``)."""
    n, sep, m = fleet.partition("x")
    if not (sep and n.isdigit() and m.isdigit() and int(n) >= 1 and int(m) >= 1):
        raise DispatchError(f"--fleet {fleet!r}: expected NxM, e.g. 2x1")
    return DispatchScenario(**{**scenario.to_dict(), "combines": int(n), "carts": int(m)})


def episode_path(out: Path, name: str, scenario: DispatchScenario, seed: int) -> Path:
    """``OUT/episodes/<entry>__[<field>__]<N>x<M>__seed<S>.json`` (no field part on the
    rectangle)."""
    field = f"{scenario.field_tag}__" if scenario.field_tag else ""
    fleet = f"{scenario.combines}x{scenario.carts}"
    return out / "episodes" / f"{name}__{field}{fleet}__seed{seed}.json"


def play(item: tuple) -> str:
    """Play one (name, kind, run, scenario dict, seed, path) episode and write its file."""
    name, kind, run, scenario, seed, path = item
    scenario = DispatchScenario(**scenario)
    start = time.process_time()
    record = {"entry": name, "kind": kind, "run": run, "seed": seed, "scenario": scenario.to_dict()}
    if kind in BASELINES:
        metrics = run_episode(scenario, seed, kind)
    elif kind == "rllib-ppo":
        import torch

        from graincart.agents.rllib_dispatch import load_rllib_policy

        torch.set_num_threads(1)
        metrics = run_episode(scenario, seed, load_rllib_policy(run))
    else:
        import torch

        from graincart.agents.sb3_dispatch import load_sb3_policy

        torch.set_num_threads(1)
        env = FieldDecisions(scenario, dispatcher="heuristic")
        metrics = run_field_episode(env, seed, load_sb3_policy(run))
    if run is not None:
        record["train_seed"] = json.loads((Path(run) / "run.json").read_text())["train_seed"]
    record["metrics"] = metrics
    record["cpu_s"] = round(time.process_time() - start, 2)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(record, indent=1) + "\n")
    return str(path)


def evaluate(
    entries: list[str],
    seeds,
    out,
    *,
    fleet: str | None = None,
    field: str | None = None,
    engine: str = "local",
    workers: int = 2,
    address: str | None = None,
    progress: bool = True,
) -> list[tuple[tuple, str]]:
    """Play every missing (entry, seed) episode on ``field`` (a boundary file or
    ``"default"``; None: the rectangle); returns the failed items with the reason. A bad
    ``field`` raises before any episode."""
    from tqdm import tqdm

    seeds, out = check_eval_seeds(seeds), Path(out)
    if field is not None:
        DispatchScenario(field=field).make_field()  # a bad file: one error, up front
    items = []
    for text in entries:
        name, kind, run = parse_entry(text)
        scenario = scenario_of(kind, run, fleet, field)
        for seed in seeds:
            path = episode_path(out, name, scenario, seed)
            if not path.exists():
                items.append((name, kind, run, scenario.to_dict(), seed, str(path)))
    bar = tqdm(total=len(items), desc="episodes", disable=not progress)
    failures = []
    if engine == "ray":
        from graincart.bench.ray_engine import ray_session, run_tasks

        with ray_session(workers, address):
            failures = run_tasks(items, play, bar)
    else:
        for item in items:
            try:
                play(item)
            except DispatchError as error:
                failures.append((item, str(error)))
            bar.update()
    bar.close()
    return failures


def read_episodes(out) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(out).glob("episodes/*.json"))]


def team_return(m: dict) -> float:
    """The episode's team reward (what the learned policies maximise) from its metrics."""
    w = REWARD_WEIGHTS
    return (
        w["idle_min"] * m["combine_idle_s"] / 60.0
        + w["collision"] * m["collisions"]
        + w["crop_run_over_m2"] * m["crop_run_over_m2"]
    )


def _ci(values, digits: int = 0) -> str:
    mean, low, high = bootstrap_ci(values)
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


COMMANDS_FILE = "commands.txt"


def render_board(out, command: str = "") -> Path:
    """Write ``OUT/LOGISTICS.md`` from the episode files (see the module docstring), with
    every command that wrote them (``command`` added to ``OUT/commands.txt``)."""
    out = Path(out)
    commands_file = out / COMMANDS_FILE
    commands = commands_file.read_text().splitlines() if commands_file.exists() else []
    if command and command not in commands:
        commands.append(command)
        with atomic_path(commands_file) as tmp:
            Path(tmp).write_text("\n".join(commands) + "\n")
    episodes = read_episodes(out)
    if not episodes:
        raise DispatchError(f"{out}: no episode files in {out / 'episodes'}")
    lines = [
        "# Logistics leaderboard: cart dispatch",
        "",
        "Combine idle = time a combine stood with a full tank plus time the controller stopped "
        "it to wait for a cart, summed over the combines [s] (`graincart harvest`'s metric). "
        "Each cell: mean over evaluation seeds [95 % percentile-bootstrap CI, 2000 resamples]; "
        "IQM: interquartile mean over seeds. Δ idle: paired difference to `heuristic` on the "
        "same seeds (negative = less idle). Finished: episodes that harvested the field with "
        "the tanks empty before truncation (the rectangle at `max_field_s` = 2500 s, a boundary "
        "field at 3 x its lower bound + 1800 s, as `graincart harvest`; a truncated episode "
        "counts its field time as the truncation time). Lower bound: the field time if no "
        "combine ever waited. Team return: the learned policies' reward summed over the episode, "
        f"{REWARD_WEIGHTS['idle_min']:g} x idle [min] {REWARD_WEIGHTS['collision']:+g} x "
        f"collisions {REWARD_WEIGHTS['crop_run_over_m2']:+g} x crop run over [m²]. A seed "
        "draws the field's procedural yield map; training used seeds 0-999.",
        "",
    ]
    by_field: dict[str, dict[str, list[dict]]] = {}
    for e in episodes:
        s = DispatchScenario(**e["scenario"])
        by_field.setdefault(s.field_label, {}).setdefault(s.label, []).append(e)
    for field_label in sorted(by_field):
        lines += [f"## {field_label}", ""]
        for label in sorted(by_field[field_label]):
            lines += _fleet_table(label, by_field[field_label][label])
    if commands:
        lines += ["Commands:", "", "```bash", *commands, "```", ""]
    path = out / BOARD_FILE
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines))
    return path


def _fleet_table(label: str, rows: list[dict]) -> list[str]:
    """The lines of one scenario's table (``label``) from its episodes ``rows``."""
    lines = [f"### {label}", ""]
    lines += [
        "| Entry | Seeds | Finished | Combine idle [s] ↓ | IQM idle [s] | Δ idle vs heuristic "
        "[s] | Field time [s] ↓ | Lower bound [s] | Delivered [kg] ↑ | Collisions ↓ | "
        "Crop run over [m²] ↓ | Team return ↑ |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    entries: dict[str, dict[int, dict]] = {}
    for e in rows:
        entries.setdefault(e["entry"], {})[e["seed"]] = e["metrics"]
    base = entries.get("heuristic", {})
    order = sorted(
        entries, key=lambda n: np.mean([m["combine_idle_s"] for m in entries[n].values()])
    )
    for name in order:
        runs = entries[name]
        seeds = sorted(runs)
        m = [runs[s] for s in seeds]
        idle = [x["combine_idle_s"] for x in m]
        paired = [s for s in seeds if s in base]
        delta = "—"
        if name != "heuristic" and paired:
            delta = _ci([runs[s]["combine_idle_s"] - base[s]["combine_idle_s"] for s in paired])
        lines.append(
            f"| `{name}` | {len(seeds)} | {sum(x['finished'] for x in m)}/{len(m)} | "
            f"{_ci(idle)} | {iqm(idle):.0f} | {delta} | "
            f"{_ci([x['field_time_s'] for x in m])} | "
            f"{np.mean([x['lower_bound_field_time_s'] for x in m]):.0f} | "
            f"{_ci([x['delivered_kg'] for x in m])} | "
            f"{_ci([x['collisions'] for x in m], 1)} | "
            f"{_ci([x['crop_run_over_m2'] for x in m])} | "
            f"{_ci([team_return(x) for x in m])} |"
        )
    lines.append("")
    return lines
