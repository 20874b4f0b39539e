"""The formation planner on every pass of every real track, and on procedural fields.

For each pass of each yield-monitor track in ``DATA/tracks`` (numbered as ``graincart
passes`` and ``graincart plan --pass N`` number them) and for whole harvests of procedural
fields (:func:`graincart.field.synthetic.synthetic_field`, sizes, turn radius and speeds
drawn from the seed), this does what ``graincart plan`` does before its simulation: the
followability split (:mod:`graincart.planners.followability`), then :func:`plan_formation`
on the followable spans with the CLI's windows (100 m advancing 50 m, full-scale preset).

Recorded per pass: followable and planned time [s], unfollowable time by reason, the
infeasible spans with their blocking constraint, every window's solve time, the exit code
``graincart plan`` gives (:func:`graincart.cli.plan_exit_code`), any exception (with its
traceback), and ``limit_breaks``: an independent check of every span reported feasible,
on the plan's time-domain states (:meth:`FormationPlan.states`, another code path than the
planner's check) every ``CHECK_DT`` seconds: steering, hitch, spout, deviation and every
circle pair against the clearance margin.

    python benchmarks/real_passes.py [--data ../shared/data] [--fields 10] [--json]
        [--log FILE] [--tracks NAME,...] [--max-passes N] [--compare-cold] [--against REV]

``--log`` appends one JSON line per pass as it finishes (a long run can be watched;
``--from-log FILE`` summarises one, also a partial one);
``--json`` prints the summary as one JSON object; otherwise the README table (markdown).
``--compare-cold`` plans every pass also with the receding windows cold-started
(``PlannerConfig.warm_start=False``), ``--against REV`` also with ``formation.py`` at git
revision REV (:func:`planner_ab.formation_at`), one after the other in rotating order
(compare within one run); the summary then holds one block per variant (``{"warm": ...,
"cold": ..., REV: ...}``).
Tracks without a time column get ``assume_speed_m_s=ASSUMED_SPEED_M_S``.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import multiprocessing
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

from graincart.cli import WINDOWS_M, plan_exit_code
from graincart.field import TrackError, load_track
from graincart.field.synthetic import SyntheticFieldError, synthetic_field
from graincart.planners.figures import spout_distance
from graincart.planners.followability import followable_spans
from graincart.planners.formation import PlannerConfig, pair_gaps, plan_formation
from graincart.vehicles import preset

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
"""../shared/data beside the repository."""
TRACK_SUFFIXES = (".zip", ".csv", ".txt", ".shp")
ASSUMED_SPEED_M_S = 2.0
"""Speed [m/s] assumed for tracks without time (the FarmerI files): a harvesting speed."""
CHECK_DT = 0.05
"""Step [s] of the independent limit check."""
TOL = 1e-6


def track_files(data: Path, names: list[str] | None) -> list[Path]:
    """Yield-monitor files in ``data/tracks`` (licence and source notes skipped)."""
    out = []
    for p in sorted((data / "tracks").iterdir()):
        if p.suffix.lower() not in TRACK_SUFFIXES or p.name.upper().startswith(("LICENSE",)):
            continue
        if p.name.endswith(".SOURCE.txt"):
            continue
        if names and p.stem not in names and p.name not in names:
            continue
        out.append(p)
    return out


def load(path: Path):
    """The cleaned track; with an assumed speed where the file has no time column."""
    try:
        return load_track(path), None
    except TrackError as err:
        if "time" not in str(err):
            raise
        return load_track(path, assume_speed_m_s=ASSUMED_SPEED_M_S), ASSUMED_SPEED_M_S


def limit_breaks(plan) -> int:
    """Sample times in spans reported feasible where any limit fails (independent check)."""
    v, breaks = plan.vehicles, 0
    for span in plan.span_report():
        if not span["feasible"]:
            continue
        t = np.arange(span["t0_s"], span["t1_s"], CHECK_DT)
        if not len(t):
            continue
        st = plan.states(t)
        qx, qy = plan.deviation_jets(plan.trajectory.sigma(t), order=0)
        gaps, _ = pair_gaps(plan.poses(t), v, v.clearance_margin)
        bad = (
            (np.abs(st.tractor.steer) > v.tractor.max_steer + TOL)
            | (np.abs(st.hitch) > v.max_hitch + TOL)
            | (spout_distance(st) > v.cart.spout_radius + TOL)
            | (np.hypot(qx[0], qy[0]) > v.deviation_radius + TOL)
            | (gaps.min(axis=1) < -TOL)
        )
        breaks += int(bad.sum())
    return breaks


def plan_one(traj, fixes, vehicles, config, plan_fn=plan_formation) -> dict:
    """Followability, plan (by ``plan_fn``), and what the CLI would report, for one
    trajectory."""
    tic = time.perf_counter()
    spans = followable_spans(traj, vehicles, fixes=fixes)
    plan = plan_fn(traj, vehicles, config=config, spans=spans)
    report = plan.span_report()
    unfollowable = Counter()
    for s in report:
        if not s["followable"]:
            unfollowable[s["reason"]] += s["t1_s"] - s["t0_s"]
    summary = {"feasible": plan.feasible, "followable_s": plan.followable_s}
    return {
        "duration_s": traj.duration,
        "followable_s": plan.followable_s,
        "planned_s": plan.planned_s,
        "unfollowable_s": dict(unfollowable),
        "infeasible": [
            {"t0_s": s["t0_s"], "t1_s": s["t1_s"], "status": s["status"]}
            for s in report
            if s["followable"] and not s["feasible"]
        ],
        "window_solve_s": [w.solve_time_s for w in plan.windows if w.followable],
        "attempts": dict(Counter(w.attempt for w in plan.windows if w.followable)),
        "exit": plan_exit_code(summary),
        "limit_breaks": limit_breaks(plan),
        "wall_s": time.perf_counter() - tic,
        "error": None,
    }


def guarded(fn, *args) -> dict:
    """``fn(*args)``, or the exception and its traceback as the record (exit 1)."""
    try:
        return fn(*args)
    except Exception as err:  # noqa: BLE001 - the sweep records every failure
        return {"error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}


def field_params(seed: int) -> dict:
    """Procedural field ``seed``: size, turn radius and speeds drawn from it."""
    rng = np.random.default_rng(seed)
    speed = float(rng.uniform(1.5, 2.8))
    return {
        "width": float(rng.uniform(80.0, 200.0)),
        "length": float(rng.uniform(120.0, 350.0)),
        "turn_radius": float(rng.uniform(6.0, 12.0)),
        "headland_laps": int(rng.integers(1, 3)),
        "speed": speed,
        "turn_speed": float(rng.uniform(0.8, 1.0) * min(speed, 1.6)),
        "gps_noise": float(rng.uniform(0.01, 0.05)),
        "seed": seed,
    }


def procedural_field(seed: int):
    """The field of :func:`field_params`, with headland laps added and the field widened
    until its turns fit (as :func:`synthetic_field` requires)."""
    params = field_params(seed)
    for _ in range(20):
        try:
            return synthetic_field(**params)
        except SyntheticFieldError as err:
            if "headland" in str(err):
                params["headland_laps"] += 1
            elif "narrow" in str(err):
                params["width"] *= 1.2
            else:
                raise
    raise SyntheticFieldError(f"seed {seed}: no field fits {params}")


@functools.lru_cache(maxsize=2)
def load_cached(path: str):
    return load(Path(path))


@functools.lru_cache(maxsize=2)
def planner(variant: str):
    """(plan_formation, PlannerConfig) of a variant: ``"warm"`` (this tree), ``"cold"``
    (this tree, ``warm_start=False``) or a git revision's ``formation.py``."""
    window, commit = WINDOWS_M["full-scale"]
    if variant in ("warm", "cold"):
        cfg = PlannerConfig(window_m=window, commit_m=commit, warm_start=variant == "warm")
        return plan_formation, cfg
    from planner_ab import formation_at

    module = formation_at(variant)
    return module.plan_formation, module.PlannerConfig(window_m=window, commit_m=commit)


def run_job(job: tuple) -> dict:
    """One pass (``("real", path, pass index, variant)``) or field (``("synthetic", seed,
    variant)``), planned by :func:`planner` ``(variant)``."""
    vehicles = preset("full-scale")
    *job, variant = job
    plan_fn, config = planner(variant)
    if job[0] == "real":
        _, path, index = job

        def one():
            track, _ = load_cached(path)
            chosen = track.select(pass_index=index)
            fixes = (chosen.t, chosen.xy)
            return plan_one(chosen.trajectory(), fixes, vehicles, config, plan_fn)

        assumed = load_cached(path)[1]
        record = {"set": "real", "source": Path(path).name, "pass": index, "variant": variant}
        return {**record, "assumed_speed_m_s": assumed, **guarded(one)}
    seed = job[1]

    def field():
        f = procedural_field(seed)
        return plan_one(f.trajectory, (f.t, f.xy), vehicles, config, plan_fn)

    record = {"set": "synthetic", "source": f"seed {seed}", "pass": None, "variant": variant}
    return {**record, **guarded(field)}


def sweep(args) -> dict:
    jobs = []
    for path in track_files(Path(args.data), args.tracks):
        track, _ = load(path)
        n = sum(s.kind == "pass" for s in track.segments())
        jobs += [("real", str(path), i) for i in range(min(n, args.max_passes or n))]
    jobs += [("synthetic", seed) for seed in range(args.first_seed, args.first_seed + args.fields)]
    variants = ["warm"] + ["cold"] * args.compare_cold + ([args.against] if args.against else [])
    turn = [variants[i:] + variants[:i] for i in range(len(variants))]
    jobs = [(*job, v) for i, job in enumerate(jobs) for v in turn[i % len(variants)]]
    log = open(args.log, "a") if args.log else None  # noqa: SIM115 - kept open for the run
    records = []
    with (
        multiprocessing.Pool(args.workers) if args.workers > 1 else contextlib.nullcontext() as pool
    ):
        results = pool.imap(run_job, jobs) if pool else map(run_job, jobs)
        for record in results:
            records.append(record)
            if log:
                log.write(json.dumps(record) + "\n")
                log.flush()
    if log:
        log.close()
    return summaries(records)


def summaries(records: list[dict]) -> dict:
    """:func:`summarise` of the records, or, when they hold several variants
    (``--compare-cold``, ``--against``), ``{"variants": {variant: summary}}``."""
    groups: dict[str, list] = {}
    for r in records:
        groups.setdefault(r.get("variant", "warm"), []).append(r)
    if len(groups) == 1:
        return summarise(records)
    return {"variants": {name: summarise(rows) for name, rows in groups.items()}}


def summarise(records: list[dict]) -> dict:
    """Per source and per set: passes, time, reasons, infeasible spans, solve times."""

    def block(rows: list[dict]) -> dict:
        ok = [r for r in rows if r.get("error") is None]
        solves = np.array([s for r in ok for s in r["window_solve_s"]])
        reasons = Counter()
        for r in ok:
            reasons.update(r["unfollowable_s"])
        blocking = Counter(
            s["status"].split(" at ")[0] for r in ok for s in r["infeasible"]
        )  # the constraint name
        followable = sum(r["followable_s"] for r in ok)
        planned = sum(r["planned_s"] for r in ok)
        return {
            "passes": len(rows),
            "errors": len(rows) - len(ok),
            "exit_0": sum(r["exit"] == 0 for r in ok),
            "exit_2": sum(r["exit"] == 2 for r in ok),
            "duration_s": sum(r["duration_s"] for r in ok),
            "followable_s": followable,
            "planned_s": planned,
            "planned_frac": planned / followable if followable else None,
            "unfollowable_s": dict(reasons),
            "infeasible_spans": sum(len(r["infeasible"]) for r in ok),
            "infeasible_by_constraint": dict(blocking),
            "limit_breaks": sum(r["limit_breaks"] for r in ok),
            "windows": int(solves.size),
            "window_solve_median_s": float(np.median(solves)) if solves.size else None,
            "window_solve_p95_s": float(np.percentile(solves, 95)) if solves.size else None,
            "window_solve_total_s": float(solves.sum()),
            "attempts": dict(sum((Counter(r.get("attempts", {})) for r in ok), Counter())),
        }

    sources = sorted({(r["set"], r["source"]) for r in records})
    return {
        "by_source": {s: block([r for r in records if r["source"] == s]) for _, s in sources},
        "real": block([r for r in records if r["set"] == "real"]),
        "synthetic": block([r for r in records if r["set"] == "synthetic"]),
        "synthetic_seeds": sorted(
            int(r["source"].split()[1]) for r in records if r["set"] == "synthetic"
        ),
        "errors": [
            {k: r.get(k) for k in ("source", "pass", "error", "traceback")}
            for r in records
            if r.get("error")
        ],
    }


def markdown(summary: dict) -> str:
    """The README table (one per variant with ``--compare-cold`` or ``--against``)."""
    if "variants" in summary:
        blocks = summary["variants"].items()
        return "\n\n".join(f"{name}:\n\n{markdown(block)}" for name, block in blocks)

    def row(name: str, b: dict) -> str:
        frac = "-" if b["planned_frac"] is None else f"{b['planned_frac']:.3f}"
        reasons = ", ".join(f"{k} {v:.0f}" for k, v in sorted(b["unfollowable_s"].items()))
        infeasible = ", ".join(f"{k} {v}" for k, v in sorted(b["infeasible_by_constraint"].items()))
        med = b["window_solve_median_s"]
        p95 = b["window_solve_p95_s"]
        times = "-" if med is None else f"{1e3 * med:.0f} / {1e3 * p95:.0f}"
        return (
            f"| {name} | {b['passes']} | {b['exit_0']} / {b['exit_2']} / {b['errors']} | "
            f"{b['duration_s']:.0f} | {b['followable_s']:.0f} | {b['planned_s']:.0f} | {frac} | "
            f"{reasons or '-'} | {b['infeasible_spans']} ({infeasible or '-'}) | "
            f"{b['limit_breaks']} | {times} |"
        )

    lines = [
        "| track | passes | exit 0 / 2 / error | time [s] | followable [s] | planned [s] | "
        "planned / followable | unfollowable [s] by reason | infeasible spans (blocking) | "
        "limit breaks | window solve median / p95 [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, b in summary["by_source"].items():
        if not name.startswith("seed"):
            lines.append(row(name, b))
    lines.append(row("**all real passes**", summary["real"]))
    seeds = summary["synthetic_seeds"]
    if seeds:
        name = f"**synthetic fields, seeds {seeds[0]}-{seeds[-1]}**"
        lines.append(row(name, summary["synthetic"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=str(DATA), help="data folder (tracks/ in it)")
    parser.add_argument("--tracks", type=lambda s: s.split(","), help="only these files")
    parser.add_argument("--max-passes", type=int, help="at most this many passes per track")
    parser.add_argument("--fields", type=int, default=10, help="procedural fields (seeds)")
    parser.add_argument("--first-seed", type=int, default=0, help="their first seed")
    parser.add_argument("--workers", type=int, default=1, help="processes (default: 1)")
    parser.add_argument("--log", help="append one JSON line per pass to this file")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--from-log", metavar="FILE", help="summarise a --log file, plan nothing")
    parser.add_argument(
        "--compare-cold", action="store_true", help="also plan each pass cold-started"
    )
    parser.add_argument("--against", metavar="REV", help="also with formation.py at git REV")
    args = parser.parse_args(argv)
    if args.from_log:
        records = [json.loads(line) for line in Path(args.from_log).read_text().splitlines()]
        summary = summaries(records)
        print(json.dumps(summary, indent=1) if args.json else markdown(summary))
        return 0
    if not (Path(args.data) / "tracks").is_dir():
        print(f"real_passes.py: error: {args.data}/tracks not found", file=sys.stderr)
        return 1
    summary = sweep(args)
    print(json.dumps(summary, indent=1) if args.json else markdown(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
