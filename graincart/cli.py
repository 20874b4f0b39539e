"""Command line: ``graincart plan`` (a formation plan on a track) and ``graincart demo``.

``graincart plan`` plans the cart's formation along a combine track (a yield-monitor file,
or the embedded synthetic finishing pass), simulates the combine and the tractor with its
cart tracking their references (kinematic, Samson controller, k1 = k2 = k3 = 0.5) and
writes ``summary.json`` with figs 7, 8 and the trajectories as PNGs beside it.

``graincart demo`` reproduces Hao et al. (2004): the full-scale formation on the finishing
pass (figs 7, 8, table 1) and the laboratory experiment from the paper's initial
conditions (table 1). The demo is a sequence of steps (:data:`DEMO_STEPS`); each writes
into its own folder and returns its part of the combined summary.

Exit codes: 0 feasible, 2 infeasible (the summary lists the violations), 1 bad input (one
line ``graincart: error: ...`` on stderr).

Heavy modules (numpy, scipy, CasADi, matplotlib) load inside the commands only.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import shlex
import sys
import textwrap
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from graincart.atomic import atomic_path

PROG = "graincart"

DEFAULT_TRACK = "embedded default: graincart.field.synthetic.default_trajectory()"
"""How the summary names the embedded default track (the synthetic finishing pass)."""

WINDOWS_M = {"full-scale": (100.0, 50.0), "lab": (10.0, 5.0)}
"""Receding-window length and advance [m] of ``graincart plan`` per preset."""

SIM_DT = 0.05
"""Simulation step [s]."""

MAX_LISTED_VIOLATIONS = 200

PAPER_TABLE1 = {
    "combine": {"x": 0.24, "y": 0.50},
    "cart": {"x": 1.30, "y": 0.75},
    "tractor": {"x": 1.65, "y": 0.77},
}
"""Table 1 of Hao et al. (2004): mean error [%] of the laboratory robots ("trailer" = cart)."""

PAPER_LAB_INITIAL = {
    "combine": (0.0, 0.0, 1.06),
    # The paper prints (x_t, y_t, theta_t) = (-0.68, -0.19, 1.22) for the tractor and
    # (x_p, y_p, theta_p) = (-0.48, 0.35, 1.12) for the trailer; the labels are swapped:
    # the kingpin tractor sits l ahead of the trailer axle along the trailer heading, and
    # (-0.68, -0.19) + 0.576 (cos 1.22, sin 1.22) = (-0.48, 0.35).
    "cart": (-0.68, -0.19, 1.22),
    "tractor": (-0.48, 0.35, 1.12),
}
"""The lab's initial conditions at t = 0 (positions [m], headings [rad])."""

LAB_SCALE = 0.1
"""The lab is 10 % scale: lengths x 0.1, times x sqrt(0.1) (Froude), as the lab preset."""

LAB_DURATION_S = 17.3
"""The lab run: the first 17.3 s of the scaled finishing pass (10.9 m of path within
5.3 x 9.6 m), a path "sized to fit the available space within the lab" as the paper's."""


class CliError(ValueError):
    """Bad command-line input; the message names the file or parameter."""


class _UsageError(Exception):
    """An argparse usage error, reported as one line with exit code 1."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(message)


# --------------------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------------------


def _wrap(text: str) -> str:
    return textwrap.fill(text, 79)


def build_parser() -> argparse.ArgumentParser:
    """The ``graincart`` argument parser with its ``plan`` and ``demo`` subcommands."""
    from graincart.vehicles import HITCH_MOUNTS, PRESETS

    formatter = argparse.RawDescriptionHelpFormatter
    parser = _Parser(
        prog=PROG,
        formatter_class=formatter,
        description=_wrap(
            "GrainCart: differential-flatness formation following of a tractor and grain "
            "cart beside a harvesting combine (Hao, Laxton, Benson & Agrawal, Trans. ASAE "
            "47(3), 2004)."
        ),
        epilog=(
            "examples:\n"
            "  graincart demo --out demo\n"
            "  graincart plan --out plan                      # the embedded finishing pass\n"
            "  graincart plan --track field.zip --pass 3 --out pass3\n"
            "  graincart plan --track field.csv --window 100 250 --preset full-scale\n"
            "\n"
            "exit codes: 0 feasible plan, 2 infeasible plan (summary.json lists the\n"
            "violations), 1 bad input."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    plan = sub.add_parser(
        "plan",
        formatter_class=formatter,
        help="plan the formation on a combine track, simulate tracking, write figures",
        description=_wrap(
            "Plan the cart's deviation from its nominal offset beside the combine (eq. 13: "
            "no collision, steering and hitch within pi/3, the auger spout over the cart), "
            "in receding windows along the track; simulate the combine and the tractor "
            "with its cart tracking their references (kinematic, Samson controller, "
            "k1 = k2 = k3 = 0.5); write OUT/summary.json, OUT/fig7.png (snapshots before "
            "and after optimisation), OUT/fig8.png (spout distance, hitch angle) and "
            "OUT/trajectories.png."
        ),
        epilog=_wrap(
            "Tracks (shapefile, .zip, CSV, Ag Leader text) are cleaned and split into parts "
            "at logging gaps and position jumps; a multi-part track needs --pass, --window "
            "or --part. Times are seconds from the track's first kept fix."
        )
        + "\n\nexit codes: 0 feasible, 2 infeasible (summary.json lists the violations), "
        "1 bad input.",
    )
    plan.add_argument(
        "--track",
        metavar="FILE",
        help="yield-monitor file; default: the embedded synthetic finishing pass",
    )
    which = plan.add_mutually_exclusive_group()
    which.add_argument(
        "--pass",
        dest="pass_index",
        metavar="N",
        type=int,
        help="plan the N-th detected harvesting pass (0-based)",
    )
    which.add_argument(
        "--window",
        nargs=2,
        type=float,
        metavar=("T0", "T1"),
        help="plan the fixes between T0 and T1 [s from the track's first point]",
    )
    plan.add_argument(
        "--part", type=int, metavar="N", help="restrict to the N-th part of the track (0-based)"
    )
    _add_time_options(plan)
    plan.add_argument(
        "--preset",
        default="full-scale",
        choices=sorted(PRESETS),
        help="vehicle preset (default: %(default)s)",
    )
    plan.add_argument(
        "--mount",
        choices=HITCH_MOUNTS,
        help="trailer hitch: kingpin (on the tractor axle) or off_axle (default: the preset's)",
    )
    plan.add_argument(
        "--window-m",
        type=float,
        metavar="M",
        help="receding planning window [m] (default: 100 full-scale, 10 lab; 0: one window)",
    )
    plan.add_argument(
        "--commit-m",
        type=float,
        metavar="M",
        help="how far each window advances [m] (default: half the window)",
    )
    plan.add_argument(
        "--out",
        default="graincart-plan",
        metavar="DIR",
        help="output folder (default: %(default)s)",
    )
    plan.add_argument("--quiet", action="store_true", help="no progress bar")
    plan.set_defaults(func=cmd_plan)

    demo = sub.add_parser(
        "demo",
        formatter_class=formatter,
        help="reproduce the paper: full-scale finishing pass and the lab experiment",
        description=_wrap(
            "Reproduce Hao et al. (2004) on the embedded synthetic field. full-scale: the "
            "full-scale preset on the finishing pass (fig. 7 snapshots, fig. 8 constraints, "
            "table 1 tracking errors). lab: the 10 % scale robots from the paper's initial "
            "conditions (x_c, y_c, theta_c) = (0, 0, 1.06), trailer (-0.68, -0.19, 1.22), "
            "tractor (-0.48, 0.35, 1.12) on the finishing pass scaled to the lab, table 1; "
            "the lab preset is adapted to fit the paper's initial formation (listed in "
            "OUT/lab/summary.json, vehicle_changes). video: the planner policy driving the "
            "pymunk world on the finishing pass, a frame every 2 s. Writes OUT/full-scale/*, "
            "OUT/lab/*, OUT/video/episode.gif and OUT/summary.json combining them."
        ),
    )
    demo.add_argument(
        "--out",
        default="graincart-demo",
        metavar="DIR",
        help="output folder (default: %(default)s)",
    )
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=cmd_demo)
    passes = sub.add_parser(
        "passes",
        formatter_class=formatter,
        help="list the parts and passes of a track (what plan --pass N picks)",
        description=_wrap(
            "List the passes of a yield-monitor track as plan --pass N numbers them: part, "
            "time range [s from the track's first kept fix], duration, length, median speed "
            "and the followable fraction of its time (full-scale preset unless --preset)."
        ),
    )
    passes.add_argument("--track", metavar="FILE", required=True, help="yield-monitor file")
    passes.add_argument("--json", action="store_true", help="print a JSON list")
    passes.add_argument(
        "--preset", default="full-scale", choices=sorted(PRESETS), help="for followable_frac"
    )
    _add_time_options(passes)
    passes.set_defaults(func=cmd_passes)
    _add_train_parser(sub, formatter)
    _add_bench_parser(sub, formatter)
    _add_leaderboard_parser(sub, formatter)
    _add_sweep_parser(sub, formatter)
    _add_harvest_parser(sub, formatter)
    _add_dispatch_parsers(sub, formatter)
    return parser


def _add_time_options(parser) -> None:
    """--assume-interval-s / --assume-speed-m-s: time for tracks without a time column."""
    parser.add_argument(
        "--assume-interval-s",
        type=float,
        metavar="S",
        help="track without a time column: the logging interval between rows [s]",
    )
    parser.add_argument(
        "--assume-speed-m-s",
        type=float,
        metavar="V",
        help="track without a time column: a constant speed [m/s] (time from distance)",
    )


def _add_train_parser(sub, formatter) -> None:
    train = sub.add_parser(
        "train",
        formatter_class=formatter,
        help="train PPO, SAC or the residual agent (stable-baselines3)",
        description=_wrap(
            "Train an agent on GrainCart-v0 with the hyperparameters of the config's "
            "'GrainCart-v0' block (configs/<algo>.yaml). Writes the run directory OUT: "
            "config.yaml, model.zip + vecnormalize.pkl (final), checkpoints/<steps>/, best/, "
            "eval/evaluations.npz and TensorBoard logs in tb/ (tensorboard --logdir OUT/tb). "
            "'residual' trains PPO on a bounded correction to the planner's action. Ctrl-C "
            "or SIGTERM saves a checkpoint and exits 130 or 143; --resume OUT continues it."
        ),
        epilog=(
            "examples:\n"
            "  graincart train --algo ppo --config configs/ppo.yaml --seed 0 --out runs/ppo\n"
            "  graincart train --resume runs/ppo\n"
        ),
    )
    train.add_argument("--algo", choices=["ppo", "sac", "residual"], help="algorithm")
    train.add_argument("--config", metavar="YAML", help="config file (default configs/<algo>.yaml)")
    train.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    train.add_argument(
        "--timesteps", type=int, metavar="N", help="total env steps (default: the config's)"
    )
    out = train.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", metavar="DIR", help="new run directory")
    out.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=cmd_train)


def _add_bench_parser(sub, formatter) -> None:
    bench = sub.add_parser(
        "bench",
        formatter_class=formatter,
        help="evaluate policies on the benchmark scenarios, one results file per episode",
        description=_wrap(
            "Run every --policy on every scenario with the same evaluation seeds and write "
            "OUT/<name>__<scenario>__seed<k>__ep<j>.json (schema: graincart.bench.results). "
            "A policy is 'planner' (the flatness + CasADi baseline) or KIND:DIR for a trained "
            "run directory (ppo, sac, residual); NAME=KIND:DIR names its entry, and repeated "
            "with one NAME gathers several training runs into one entry. A file already "
            "holding its run is kept (a rerun continues). --engine ray runs each episode as a "
            "Ray task, on a local Ray with --workers CPUs or on the cluster at --address."
        ),
        epilog=(
            "example:\n"
            "  graincart bench --policy planner --policy ppo:runs/ppo --policy residual:runs/res "
            "\\\n      --scenarios all --seeds 1000-1004 --out results\n"
        ),
    )
    bench.add_argument(
        "--policy",
        action="append",
        metavar="[NAME=]KIND[:DIR]",
        help="a policy to evaluate (repeat for several; required unless --list)",
    )
    bench.add_argument(
        "--scenarios", default="all", help="comma-separated scenario names or 'all' (default)"
    )
    bench.add_argument(
        "--seeds",
        default="1000-1004",
        help="evaluation seeds: 'A-B' (inclusive) or 'A,B,C' (default: %(default)s)",
    )
    bench.add_argument("--episodes", type=int, default=1, help="episodes per seed (default: 1)")
    bench.add_argument("--workers", type=int, default=2, help="processes (default: 2; 0: inline)")
    bench.add_argument(
        "--out",
        default="results",
        metavar="DIR",
        help="results folder (default: %(default)s); a file there holding the same entry is "
        "kept and its run skipped, one holding another run is an error",
    )
    bench.add_argument(
        "--overwrite", action="store_true", help="rerun and replace existing results files"
    )
    bench.add_argument("--list", action="store_true", help="list the scenarios and exit")
    bench.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_engine_arguments(bench)
    bench.set_defaults(func=cmd_bench)


def _add_engine_arguments(parser) -> None:
    """``--engine`` and ``--address`` (bench and sweep)."""
    parser.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help="local processes, or a Ray task per run on a local Ray with --workers CPUs "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="join the Ray cluster at ADDR (HOST:PORT or auto; from 'ray start --head') "
        "instead of starting a local Ray with --workers CPUs",
    )


def _add_sweep_parser(sub, formatter) -> None:
    sweep = sub.add_parser(
        "sweep",
        formatter_class=formatter,
        help="train one algorithm over several training seeds, bench them, leaderboard",
        description=_wrap(
            "Train --algo once per training seed into OUT/runs/<algo>-seed<k>/ (ordinary run "
            "folders, as 'graincart train'), bench the planner and every run (its best/ model "
            "when the periodic evaluation saved one) into OUT/results/, and write "
            "OUT/LEADERBOARD.md, where the learned entry's CIs are over the training seeds. "
            "Training seeds must keep every env seed (n_envs of them, and the periodic "
            "evaluation's) out of the evaluation seeds 1000-1999. A rerun keeps finished "
            "runs, resumes interrupted ones and skips written results."
        ),
        epilog=(
            "examples:\n"
            "  graincart sweep --algo ppo --seeds 0-4 --out sweeps/ppo --engine ray\n"
            "  graincart sweep --algo sac --seeds 0-4 --timesteps 50000 --out sweeps/sac \\\n"
            "      --engine ray --address auto\n"
        ),
    )
    sweep.add_argument("--algo", choices=["ppo", "sac", "residual"], required=True)
    sweep.add_argument(
        "--seeds", default="0-4", help="training seeds: 'A-B' or 'A,B' (default: %(default)s)"
    )
    sweep.add_argument("--config", metavar="YAML", help="config file (default configs/<algo>.yaml)")
    sweep.add_argument("--out", required=True, metavar="DIR", help="sweep folder")
    sweep.add_argument(
        "--timesteps", type=int, metavar="N", help="env steps per run (default: the config's)"
    )
    sweep.add_argument(
        "--name", metavar="NAME", help="the learned entry's name in the results (default: --algo)"
    )
    sweep.add_argument(
        "--workers",
        type=int,
        default=2,
        help="CPUs: of the local Ray, or of the local processes (each run takes n_envs; "
        "default: %(default)s; 0: inline, local engine)",
    )
    _add_engine_arguments(sweep)
    sweep.add_argument(
        "--scenarios", default="all", help="bench scenarios: comma-separated names or 'all'"
    )
    sweep.add_argument(
        "--eval-seeds", default="1000-1009", help="bench evaluation seeds (default: %(default)s)"
    )
    sweep.add_argument("--episodes", type=int, default=1, help="episodes per evaluation seed")
    sweep.add_argument("--quiet", action="store_true", help="no progress bars")
    sweep.set_defaults(func=cmd_sweep)


def _add_leaderboard_parser(sub, formatter) -> None:
    board = sub.add_parser(
        "leaderboard",
        formatter_class=formatter,
        help="render LEADERBOARD.md and charts from results files",
        description=_wrap(
            "Read every results file under RESULTS and write OUT/LEADERBOARD.md with PNG charts "
            "in OUT/charts/: per scenario the mean of each metric with a 95 % bootstrap CI over "
            "seeds, and the IQM of the score normalised to the baseline with stratified "
            "bootstrap CIs (rliable)."
        ),
    )
    board.add_argument("results", nargs="+", metavar="RESULTS", help="results folder(s) or files")
    board.add_argument("--out", default=".", metavar="DIR", help="output folder (default: .)")
    board.add_argument("--baseline", default="planner", help="baseline policy name")
    board.set_defaults(func=cmd_leaderboard)


def _add_harvest_parser(sub, formatter) -> None:
    harvest = sub.add_parser(
        "harvest",
        formatter_class=formatter,
        help="harvest a whole field with N combines and M carts (model-based fleet baseline)",
        description=_wrap(
            "Plan the combines' routes on a field boundary (headlands, swaths, lands), run the "
            "fleet world with the model-based baseline (dispatcher, cart routes over harvested "
            "ground, formation tracking, trucks) and write OUT/summary.json, OUT/map.png (paths "
            "coloured by cycle state, where combines waited), OUT/gantt.png and OUT/video.gif "
            "(cart 0's first unload cycle, the view following it). Without "
            "--field the embedded default field; without --yield a procedural yield map."
        ),
    )
    harvest.add_argument(
        "--field", metavar="FILE", help="field boundary (.zip shapefile, GML, GeoJSON)"
    )
    harvest.add_argument(
        "--yield", dest="yield_file", metavar="FILE", help="yield file of the field"
    )
    harvest.add_argument(
        "--combines", type=int, default=2, metavar="N", help="combines (default 2)"
    )
    harvest.add_argument(
        "--carts", type=int, default=2, metavar="M", help="tractor-carts (default 2)"
    )
    harvest.add_argument("--trucks", type=int, default=1, metavar="K", help="trucks (default 1)")
    harvest.add_argument(
        "--dispatcher",
        choices=("heuristic", "optimising"),
        default="heuristic",
        help="call-a-cart rule (default heuristic)",
    )
    harvest.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    harvest.add_argument("--out", required=True, metavar="DIR", help="output folder")
    harvest.add_argument("--quiet", action="store_true", help="no progress bar")
    harvest.add_argument("--no-video", action="store_true", help="skip OUT/video.gif")
    harvest.set_defaults(func=cmd_harvest)


def cmd_harvest(args) -> int:
    """``graincart harvest``: a whole field, summary.json, map.png, gantt.png, video.gif."""
    from graincart.bench.harvest import (
        run_harvest,
        save_gantt,
        save_map,
        save_video,
        write_summary,
    )
    from graincart.field.boundaries import default_field, load_field
    from graincart.field.yieldmap import yield_from_file

    field_ = load_field(args.field) if args.field else default_field()
    yield_map = yield_from_file(args.yield_file, field_) if args.yield_file else None
    result = run_harvest(
        field_,
        yield_map,
        combines=args.combines,
        carts=args.carts,
        trucks=args.trucks,
        dispatcher=args.dispatcher,
        seed=args.seed,
        progress=not args.quiet,
        video=not args.no_video,
    )
    out = Path(args.out)
    video = save_video(result, out / "video.gif")
    summary = {**result.summary, "video": video, "command": _command_line(args)}
    write_summary(summary, out / "summary.json")
    save_map(result, out / "map.png")
    save_gantt(result, out / "gantt.png")
    s = summary
    field_time = "unfinished" if s["field_time_s"] is None else f"{s['field_time_s']:.0f} s"
    print(
        f"{s['field']}: {s['harvested_area_ha']:.2f} of {s['field_area_ha']:.2f} ha, field time "
        f"{field_time} (bound {s['lower_bound_field_time_s']:.0f} s), "
        f"idle {sum(s['combine_idle_s']):.0f} s, collisions {s['collisions']}, crop run over "
        f"{s['crop_run_over_m2']:.0f} m^2 -> {out}"
    )
    return 0


def _add_dispatch_parsers(sub, formatter) -> None:
    train = sub.add_parser(
        "train-dispatch",
        formatter_class=formatter,
        help="learn cart dispatch: RLlib multi-agent PPO or SB3 PPO (small fields)",
        description=_wrap(
            "Train the carts' dispatch orders (graincart_fleet_v0, action_level='dispatch'): "
            "rllib-ppo, one PPO policy shared by every cart, on a local Ray with --workers "
            "CPUs (or the cluster at --address); sb3-ppo, the one cart of GrainCartField-v0. "
            "Writes OUT/run.json, OUT/progress.jsonl and the policy (OUT/cart/ or "
            "OUT/model.zip), saved after every update."
        ),
        epilog="example:\n  graincart train-dispatch --algo rllib-ppo --out models/dispatch/rl\n",
    )
    train.add_argument("--algo", choices=["rllib-ppo", "sb3-ppo"], required=True)
    train.add_argument("--config", default="configs/dispatch.yaml", metavar="YAML")
    train.add_argument("--fleet", metavar="NxM", help="combines x carts (default: the config's)")
    train.add_argument("--seed", type=int, default=0, help="training seed (default: 0)")
    train.add_argument("--budget-s", type=float, help="wall-time budget [s] (default: config's)")
    train.add_argument("--workers", type=int, default=2, help="local Ray CPUs (default: 2)")
    train.add_argument("--address", metavar="ADDR", help="join the Ray cluster at ADDR")
    train.add_argument("--out", required=True, metavar="DIR", help="run folder")
    train.add_argument(
        "--resume", action="store_true", help="rllib-ppo: continue from OUT's saved policy"
    )
    train.set_defaults(func=cmd_train_dispatch)
    rank = sub.add_parser(
        "rank-dispatch",
        formatter_class=formatter,
        help="rank dispatchers and learned dispatch policies (OUT/LOGISTICS.md)",
        description=_wrap(
            "Play every --policy (heuristic, optimising, rllib-ppo:DIR, sb3-ppo:DIR) on the "
            "evaluation seeds, one file per episode in OUT/episodes/ (a rerun skips them), "
            "then write OUT/LOGISTICS.md from all of them. Seeds must be >= 1000 (training "
            "draws 0-999)."
        ),
    )
    rank.add_argument("--policy", action="append", required=True, metavar="[NAME=]KIND[:DIR]")
    rank.add_argument("--fleet", metavar="NxM", help="fleet of the baselines (default 2x2)")
    rank.add_argument(
        "--field",
        metavar="FILE|default",
        help="field boundary (.zip shapefile, GML, GeoJSON) or 'default' (the embedded "
        "default field); default: the 200 x 110 m rectangle",
    )
    rank.add_argument("--seeds", default="1000-1009", help="'A-B' or 'A,B' (default %(default)s)")
    rank.add_argument("--workers", type=int, default=2, help="Ray CPUs (default: 2)")
    rank.add_argument("--out", default="logistics", metavar="DIR", help="default %(default)s")
    rank.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_engine_arguments(rank)
    rank.set_defaults(func=cmd_rank_dispatch)


def cmd_train_dispatch(args) -> int:
    """``graincart train-dispatch``: one training run of --algo."""
    from graincart.agents.dispatch import dataclass_from, load_dispatch_config
    from graincart.bench.dispatch_board import with_fleet

    scenario, block = load_dispatch_config(args.config, args.algo)
    if args.fleet:
        scenario = with_fleet(scenario, args.fleet)
    if args.budget_s is not None:
        block = {**block, "time_budget_s": args.budget_s}
    where = f"{args.config}: {args.algo}.train"
    if args.algo == "sb3-ppo":
        from graincart.agents.sb3_dispatch import Sb3Config, train_sb3

        train_sb3(scenario, dataclass_from(Sb3Config, block, where), args.out, seed=args.seed)
    else:
        from graincart.agents.rllib_dispatch import RllibConfig, train_rllib
        from graincart.bench.ray_engine import ray_session

        config = dataclass_from(RllibConfig, block, where)
        with ray_session(args.workers, args.address):
            train_rllib(scenario, config, args.out, seed=args.seed, resume=args.resume)
    print(f"policy -> {args.out}")
    return 0


def cmd_rank_dispatch(args) -> int:
    """``graincart rank-dispatch``: the episodes, then OUT/LOGISTICS.md."""
    from graincart.bench.dispatch_board import evaluate, render_board

    failures = evaluate(
        args.policy,
        _parse_seeds(args.seeds),
        args.out,
        fleet=args.fleet,
        field=args.field,
        engine=args.engine,
        workers=args.workers,
        address=args.address,
        progress=not args.quiet,
    )
    for (name, _, _, scenario, seed, _), reason in failures:
        fleet = f"{scenario['combines']}x{scenario['carts']}"
        print(f"{PROG}: failed: {name} fleet {fleet} seed {seed}: {reason}", file=sys.stderr)
    print(f"logistics leaderboard -> {render_board(args.out, _command_line(args))}")
    return 1 if failures else 0


def main(argv: list[str] | None = None) -> int:
    """Run ``graincart`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except _UsageError as err:
        return _fail(str(err))
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    args.argv = argv
    try:
        return args.func(args)
    except ValueError as err:
        if not type(err).__module__.startswith("graincart"):
            raise
        return _fail(str(err))
    except OSError as err:
        return _fail(f"{err.filename or ''}: {err.strerror or err}".lstrip(": "))


def _fail(message: str) -> int:
    line = " ".join(str(message).split())  # one line
    print(f"{PROG}: error: {line}", file=sys.stderr)
    return 1


def _command_line(args) -> str:
    return shlex.join([PROG, *args.argv])


# --------------------------------------------------------------------------------------
# One case: plan, simulate, figures, summary
# --------------------------------------------------------------------------------------


@dataclass
class Case:
    """What one plan-and-simulate run needs.

    Attributes:
        name: label (progress bar, figure titles).
        trajectory: the combine's :class:`~graincart.field.Trajectory`.
        vehicles: the :class:`~graincart.vehicles.VehicleSet`.
        config: the :class:`~graincart.planners.formation.PlannerConfig`.
        offset: (dx, dy) [m] of eqs 6-7; None: the vehicles' nominal offset.
        initial: simulation start poses: ``{"tractor": (x, y, theta, theta_cart),
            "combine": (x, y, theta)}``; a unit missing starts on its reference.
        info: extra summary entries (track source, selection, ...).
        spans: followability spans (:mod:`graincart.planners.followability`); None: all
            of the trajectory is followable.
    """

    name: str
    trajectory: object
    vehicles: object
    config: object
    offset: tuple[float, float] | None = None
    initial: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    spans: list | None = None


@dataclass
class CaseResult:
    summary: dict
    plan: object
    sims: dict


def _progress_bar(name: str, total: float, quiet: bool):
    """A tqdm bar on stderr fed by plan_formation's progress(done_m, total_m)."""
    from tqdm import tqdm

    bar = tqdm(
        total=round(total, 1),
        desc=f"planning {name}",
        unit="m",
        file=sys.stderr,
        disable=quiet,
        leave=True,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} m [{elapsed}]",
    )

    def update(done_m: float, total_m: float) -> None:
        bar.total = round(total_m, 1)
        bar.n = round(done_m, 1)
        bar.refresh()

    return bar, update


def plan_case(case: Case, quiet: bool = False):
    """:func:`plan_formation` with a progress bar; CasADi's banner is kept off stdout."""
    from graincart.planners.formation import plan_formation

    bar, update = _progress_bar(case.name, case.trajectory.length, quiet)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            return plan_formation(
                case.trajectory,
                case.vehicles,
                offset=case.offset,
                config=case.config,
                progress=update,
                spans=case.spans,
            )
    finally:
        bar.close()


def _reference(times, states):
    from graincart.planners.tracking import VehicleReference

    return VehicleReference.from_arrays(
        times, states.x, states.y, states.theta, states.speed, states.yaw_rate
    )


def simulate_case(plan, initial: dict) -> tuple[dict, dict]:
    """Simulate the combine and the tractor with its cart on the plan's references.

    Returns ({"combine": SimResult, "tractor": SimResult}, references by vehicle).
    """
    import numpy as np

    from graincart.planners.figures import planned_span
    from graincart.planners.tracking import simulate

    t0, t1 = planned_span(plan)
    n = max(1000, int(math.ceil((t1 - t0) / SIM_DT * 2)) + 1)
    times = np.linspace(t0, t1, n)
    st = plan.states(times)
    refs = {
        "combine": _reference(times, st.combine),
        "cart": _reference(times, st.cart),
        "tractor": _reference(times, st.tractor),
    }
    dt = min(SIM_DT, (t1 - t0) / 10)
    sims = {
        "combine": simulate(
            plan.vehicles, refs["combine"], unit="combine", initial=initial.get("combine"), dt=dt
        ),
        "tractor": simulate(
            plan.vehicles,
            refs["tractor"],
            unit="tractor",
            cart_ref=refs["cart"],
            initial=initial.get("tractor"),
            dt=dt,
        ),
    }
    return sims, refs


def tracking_errors(sims: dict, refs: dict) -> dict:
    """Table 1: mean error [%] in x and y of each vehicle (None where undefined)."""
    import numpy as np

    from graincart.planners.tracking import TrackingError, tracking_error_pct

    actual = {
        "combine": sims["combine"],
        "cart": sims["tractor"],
        "tractor": sims["tractor"],
    }
    out = {}
    for name, sim in actual.items():
        xy = sim.cart if name == "cart" else sim.pose
        ref = np.column_stack(refs[name].at(sim.t)[:2])
        try:
            out[name] = tracking_error_pct(xy[:, :2], ref)
        except TrackingError:
            out[name] = None
    return out


def _round_list(values, ndigits: int = 3) -> list[float]:
    return [round(float(v), ndigits) for v in values]


def _max(values) -> float:
    import numpy as np

    return float(np.nanmax(np.abs(values)))


def run_case(case: Case, out_dir: Path, *, quiet: bool = False, command: str = "") -> CaseResult:
    """Plan, simulate (when feasible), draw the figures and write ``summary.json``."""
    import numpy as np

    from graincart.planners import figures
    from graincart.planners.formation import pair_gaps

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = plan_case(case, quiet)
    v = plan.vehicles
    t_all = figures.evaluation_times(plan)
    spans = plan.span_report()
    planned = np.zeros(len(t_all), dtype=bool)
    for span in spans:
        planned |= span["feasible"] & (t_all >= span["t0_s"]) & (t_all <= span["t1_s"])
    t_eval = t_all[planned] if planned.any() else t_all[:1]
    nominal = plan.states(t_eval, nominal=True)
    optimised = plan.states(t_eval)
    hits_nominal = plan.collision_times(t_eval, nominal=True)
    hits_optimised = plan.collision_times(t_eval)
    qx, qy = plan.deviation_jets(plan.trajectory.sigma(t_eval), order=0)
    deviation = np.hypot(qx[0], qy[0])

    sims, refs, errors, sim_summary = {}, {}, None, None
    if plan.feasible and all(span["feasible"] for span in spans):
        sims, refs = simulate_case(plan, case.initial)
        errors = tracking_errors(sims, refs)
        tractor = sims["tractor"]
        _, sim_spout = figures.simulated_spout_distance(plan, sims["combine"], tractor)
        from graincart.planners.formation import Poses

        ct = tractor.t
        comb = sims["combine"]
        sim_poses = Poses(
            combine=np.column_stack(
                [np.interp(ct, comb.t, comb.pose[:, 0]), np.interp(ct, comb.t, comb.pose[:, 1])]
            ),
            combine_heading=np.interp(ct, comb.t, comb.pose[:, 2]),
            cart=tractor.cart[:, :2],
            cart_heading=tractor.cart[:, 2],
            tractor=tractor.pose[:, :2],
            tractor_heading=tractor.pose[:, 2],
        )
        gaps, _ = pair_gaps(sim_poses, v)
        sim_hits = ct[gaps.min(axis=1) < 0]
        sim_summary = {
            "dt_s": round(float(tractor.t[1] - tractor.t[0]), 6),
            "controller": "Samson & Ait-Abderrahim (1991), eqs 30-31, k1 = k2 = k3 = 0.5",
            "model": f"kinematic, tractor_model={v.tractor_model!r}, mount={v.mount!r}",
            "initial": {
                "combine": _round_list(comb.pose[0], 4),
                "tractor": _round_list(tractor.pose[0], 4),
                "cart": _round_list(tractor.cart[0], 4),
            },
            "max_abs_steer_rad": _max(tractor.steer),
            "max_abs_hitch_rad": _max(tractor.hitch),
            "max_spout_to_cart_m": _max(sim_spout),
            "collisions": _round_list(sim_hits),
        }

    paths = {
        "fig7": figures.figure7(plan, out_dir / "fig7.png", t_eval=t_all),
        "fig8": figures.figure8(plan, out_dir / "fig8.png", t_eval=t_all, sims=sims),
        "trajectories": figures.trajectories_figure(
            plan, out_dir / "trajectories.png", t_eval=t_all, sims=sims
        ),
    }

    violations = [str(x) for x in plan.violations]
    summary = {
        "name": case.name,
        "command": command,
        "preset": v.name,
        **case.info,
        "trajectory": {
            "name": plan.trajectory.name,
            "t_start_s": plan.trajectory.t_start,
            "t_end_s": plan.trajectory.t_end,
            "duration_s": plan.trajectory.duration,
            "length_m": plan.trajectory.length,
        },
        "feasible": bool(plan.feasible),
        "violations": violations[:MAX_LISTED_VIOLATIONS],
        "violations_total": len(violations),
        "violations_by_constraint": dict(
            Counter(x.constraint for x in plan.violations).most_common()
        ),
        "n_points": plan.config.n_points,
        "n_windows": len(plan.windows),
        "n_params": plan.n_params,
        "solve_time_s": plan.solve_time_s,
        "solver": plan.config.solver,
        "solver_status": sorted({w.status for w in plan.windows}),
        "planner_config": {
            "order": plan.config.order,
            "fixed_start": plan.config.fixed_start,
            "window_m": plan.config.window_m,
            "commit_m": plan.config.commit_m,
        },
        "offset_m": list(plan.offset),
        "coefficients": [
            {
                "sigma0_m": w.sigma0,
                "sigma1_m": w.sigma1,
                "a": list(map(float, w.coeffs[: plan.config.n_coeffs])),
                "b": list(map(float, w.coeffs[plan.config.n_coeffs :])),
            }
            for w in plan.windows
        ],
        "samples_checked": len(t_eval),
        "sample_step_s": round(float(t_eval[1] - t_eval[0]), 6) if len(t_eval) > 1 else 0.0,
        "collisions_nominal": _round_list(hits_nominal),
        "collisions_optimised": _round_list(hits_optimised),
        "max_abs_steer_rad": _max(optimised.tractor.steer),
        "max_abs_hitch_rad": _max(optimised.hitch),
        "max_spout_to_cart_m": _max(figures.spout_distance(optimised)),
        "max_deviation_m": _max(deviation),
        "radius_R_m": v.deviation_radius,
        "limits": {
            "max_steer_rad": v.tractor.max_steer,
            "max_hitch_rad": v.max_hitch,
            "spout_radius_m": v.cart.spout_radius,
            "deviation_radius_m": v.deviation_radius,
        },
        "nominal": {
            "max_abs_steer_rad": _max(nominal.tractor.steer),
            "max_abs_hitch_rad": _max(nominal.hitch),
            "max_spout_to_cart_m": _max(figures.spout_distance(nominal)),
        },
        "tracking_error_pct": errors,
        "simulation": sim_summary,
        "figures": {k: p.name for k, p in paths.items()},
        "spans": spans,
        "followable_s": plan.followable_s,
        "planned_s": plan.planned_s,
    }
    write_json(out_dir / "summary.json", summary)
    return CaseResult(summary=summary, plan=plan, sims=sims)


def _jsonable(value):
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_jsonable(data), indent=2) + "\n")


def _report(summary: dict, path: Path) -> None:
    """One line per case on stdout."""
    state = "feasible" if summary["feasible"] else "INFEASIBLE"
    errors = summary.get("tracking_error_pct") or {}
    err = ", ".join(f"{k} {e['x']:.2f}/{e['y']:.2f}" for k, e in errors.items() if e is not None)
    print(
        f"{summary['name']}: {state}; collisions nominal {len(summary['collisions_nominal'])}, "
        f"optimised {len(summary['collisions_optimised'])} of {summary['samples_checked']} "
        f"samples; solve {summary['solve_time_s']:.2f} s"
        + f"; planned {summary['planned_s']:.0f} of {summary['followable_s']:.0f} s followable"
        + "".join(
            f"; {s['t0_s']:.0f}-{s['t1_s']:.0f} s infeasible: {s['status']}"
            for s in summary["spans"][:3]
            if s["followable"] and not s["feasible"]
        )
        + (f"; tracking error x/y [%]: {err}" if err else "")
        + f" -> {path}"
    )


# --------------------------------------------------------------------------------------
# graincart plan
# --------------------------------------------------------------------------------------


def _select_track(args):
    """(trajectory, info) for --track/--pass/--window/--part, or the embedded default."""
    from graincart.field import TrackError
    from graincart.field.synthetic import default_trajectory

    if args.track is None:
        if args.pass_index is not None or args.part is not None:
            raise CliError("--pass and --part need --track FILE (the default is one pass)")
        traj = default_trajectory()
        selection = None
        if args.window is not None:
            t0, t1 = args.window
            if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1 <= traj.duration):
                raise CliError(
                    f"--window {t0:g} {t1:g}: needs 0 <= T0 < T1 <= {traj.duration:g} s "
                    f"(the embedded default lasts {traj.duration:g} s)"
                )
            traj = traj.window(traj.t_start + t0, traj.t_start + t1)
            selection = {"window_s": [t0, t1]}
        return traj, {"source": DEFAULT_TRACK, "selection": selection, "n_fixes": None}, None

    track = load_cli_track(args)
    path = Path(args.track)
    selection = {}
    kwargs = {}
    if args.part is not None:
        kwargs["part"] = args.part
        selection["part"] = args.part
    if args.pass_index is not None:
        kwargs["pass_index"] = args.pass_index
        selection["pass"] = args.pass_index
    if args.window is not None:
        t0, t1 = args.window
        kwargs["window"] = (float(track.t[0]) + t0, float(track.t[0]) + t1)
        selection["window_s"] = [t0, t1]
    flags = " ".join(
        f"--{name} {value}"
        for name, value in (
            ("part", args.part),
            ("pass", args.pass_index),
            ("window", None if args.window is None else " ".join(f"{t:g}" for t in args.window)),
        )
        if value is not None
    )
    try:
        chosen = track.select(**kwargs) if kwargs else track
    except TrackError as err:
        raise CliError(f"{flags}: {err}") from err
    if chosen.n_parts > 1:
        n_passes = sum(s.kind == "pass" for s in track.segments())
        what = "the track" if not kwargs else f"the selection {flags}"
        if not kwargs:
            from graincart.vehicles import preset

            print(format_passes(pass_table(track, preset(args.preset))), file=sys.stderr)
        raise CliError(
            f"{args.track}: {what} has {chosen.n_parts} parts (split at logging gaps or "
            f"position jumps; fixes at t = {track.t[0]:.0f}..{track.t[-1]:.0f} s); pick one "
            f"with --pass N (0..{n_passes - 1}), --window T0 T1 or --part N "
            f"(0..{track.n_parts - 1})"
        )
    traj = chosen.trajectory()
    info = {
        "source": str(path),
        "selection": selection or None,
        "n_fixes": len(chosen),
        "track_t_s": [float(chosen.t[0]), float(chosen.t[-1])],
        "swath_width_m": chosen.swath_width_m,
        "crs": chosen.crs,
    }
    return traj, info, (chosen.t, chosen.xy)


def load_cli_track(args):
    """The cleaned track of ``--track`` with ``--assume-interval-s`` / ``--assume-speed-m-s``."""
    from graincart.field import load_track

    path = Path(args.track)
    if not path.exists():
        raise CliError(f"--track {args.track}: file not found")
    assume = {}
    for flag in ("assume_interval_s", "assume_speed_m_s"):
        value = getattr(args, flag, None)
        if value is not None:
            if not (math.isfinite(value) and value > 0):
                raise CliError(f"--{flag.replace('_', '-')} {value:g}: must be > 0")
            assume[flag] = value
    try:
        return load_track(path, **assume)
    except ValueError as err:  # name the command-line options instead of the keywords
        text = str(err).replace("assume_interval_s=...", "--assume-interval-s S")
        raise CliError(text.replace("assume_speed_m_s=...", "--assume-speed-m-s V")) from err


def pass_table(track, vehicles) -> list[dict]:
    """One row per pass of ``track`` (as ``plan --pass N`` numbers them): pass, part,
    t0_s, t1_s, duration_s, length_m, median_speed_m_s, followable_frac."""
    import numpy as np

    from graincart.planners.followability import followable_spans, followable_time

    rows = []
    part = track.columns.get("part", np.zeros(len(track), dtype=int))
    for seg in (s for s in track.segments() if s.kind == "pass"):
        lo, hi = seg.row_start, seg.row_end
        steps = np.hypot(np.diff(track.x[lo:hi]), np.diff(track.y[lo:hi]))
        dt = np.diff(track.t[lo:hi])
        duration = seg.t1 - seg.t0
        frac = 0.0
        if hi - lo >= 2 and steps.sum() > 0:
            chosen = track.select(pass_index=seg.index)
            traj = chosen.trajectory()
            spans = followable_spans(traj, vehicles, fixes=(chosen.t, chosen.xy))
            frac = followable_time(spans) / traj.duration
        rows.append(
            {
                "pass": seg.index,
                "part": int(part[lo]),
                "t0_s": round(seg.t0, 3),
                "t1_s": round(seg.t1, 3),
                "duration_s": round(duration, 3),
                "length_m": round(float(steps.sum()), 2),
                "median_speed_m_s": round(float(np.median(steps / dt)), 3) if len(dt) else 0.0,
                "followable_frac": round(frac, 4),
            }
        )
    return rows


def format_passes(rows: list[dict]) -> str:
    """The pass table as aligned text."""
    head = f"{'pass':>4} {'part':>4} {'t0 [s]':>10} {'t1 [s]':>10} {'dur [s]':>8} "
    head += f"{'length [m]':>10} {'speed [m/s]':>11} {'followable':>10}"
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['pass']:>4} {r['part']:>4} {r['t0_s']:>10.1f} {r['t1_s']:>10.1f} "
            f"{r['duration_s']:>8.1f} {r['length_m']:>10.1f} {r['median_speed_m_s']:>11.2f} "
            f"{100 * r['followable_frac']:>9.1f}%"
        )
    return "\n".join(lines)


def cmd_passes(args) -> int:
    """``graincart passes``: the track's passes as text or JSON."""
    from graincart.vehicles import preset

    rows = pass_table(load_cli_track(args), preset(args.preset))
    print(json.dumps(rows, indent=1) if args.json else format_passes(rows))
    return 0


def _planner_config(args, preset_name: str):
    from graincart.planners.formation import PlannerConfig

    window, commit = WINDOWS_M.get(preset_name, WINDOWS_M["full-scale"])
    if args.window_m is not None:
        if not (math.isfinite(args.window_m) and args.window_m >= 0):
            raise CliError(f"--window-m {args.window_m:g}: must be >= 0 (0: one window)")
        window, commit = (args.window_m or None), None
    if args.commit_m is not None:
        if not (math.isfinite(args.commit_m) and args.commit_m > 0):
            raise CliError(f"--commit-m {args.commit_m:g}: must be > 0")
        if window is None:
            raise CliError("--commit-m needs a receding window (--window-m > 0)")
        if args.commit_m > window:
            raise CliError(f"--commit-m {args.commit_m:g} exceeds the window {window:g} m")
        commit = args.commit_m
    return PlannerConfig(window_m=window, commit_m=commit)


def cmd_plan(args) -> int:
    """``graincart plan``: exit 0 feasible, 2 infeasible."""
    from graincart.vehicles import preset

    vehicles = preset(args.preset, **({"mount": args.mount} if args.mount else {}))
    from graincart.planners.followability import followable_spans

    traj, info, fixes = _select_track(args)
    case = Case(
        name=f"{vehicles.name}",
        trajectory=traj,
        vehicles=vehicles,
        config=_planner_config(args, vehicles.name),
        info=info,
        spans=followable_spans(traj, vehicles, fixes=fixes),
    )
    out = Path(args.out)
    result = run_case(case, out, quiet=args.quiet, command=_command_line(args))
    _report(result.summary, out / "summary.json")
    return plan_exit_code(result.summary)


def plan_exit_code(summary: dict) -> int:
    """0: every followable span planned feasibly (and some span is followable); 2: not."""
    return 0 if summary["feasible"] and summary["followable_s"] > 0 else 2


# --------------------------------------------------------------------------------------
# graincart demo
# --------------------------------------------------------------------------------------


@dataclass
class DemoContext:
    """Shared by the demo steps: arguments, output root and the results so far."""

    args: argparse.Namespace
    out: Path
    results: dict = field(default_factory=dict)  # step name -> CaseResult (or anything)


def demo_full_scale(ctx: DemoContext, out: Path) -> dict:
    """The full-scale preset on the finishing pass: figs 7, 8 and table 1."""
    from graincart.field.synthetic import default_trajectory
    from graincart.planners.formation import PlannerConfig
    from graincart.vehicles import preset

    case = Case(
        name="full-scale",
        trajectory=default_trajectory(),
        vehicles=preset("full-scale"),
        # One window over the whole pass, as the paper's single polynomial; a0, b0 are free
        # because the nominal offset collides from the first sample on.
        config=PlannerConfig(),
        info={"source": DEFAULT_TRACK, "selection": None, "n_fixes": None},
    )
    result = run_case(case, out, quiet=ctx.args.quiet, command=_command_line(ctx.args))
    ctx.results["full-scale"] = result
    _report(result.summary, out / "summary.json")
    return result.summary


def scaled_trajectory(traj, scale: float, heading: float, start=(0.0, 0.0), name: str = ""):
    """``traj`` scaled by ``scale`` in space and ``sqrt(scale)`` in time (Froude, as the lab
    preset's speeds), rotated and moved to start at ``start`` [m] heading ``heading`` [rad],
    its time starting at 0 s. Exact: the B-spline knots and coefficients are transformed."""
    import numpy as np
    from scipy.interpolate import BSpline

    from graincart.field.trajectory import Trajectory

    time_scale = math.sqrt(scale)
    t0 = traj.t_start
    s0 = float(traj.sigma(t0)[0])
    p0 = traj.path(s0)
    rot = heading - float(traj.heading(t0)[0])
    c, s = math.cos(rot), math.sin(rot)
    rotation = np.array([[c, -s], [s, c]])
    path = BSpline(
        (traj.path.t - s0) * scale,
        (traj.path.c - p0) @ rotation.T * scale + np.asarray(start, dtype=float),
        traj.path.k,
    )
    progress = BSpline(
        (traj.progress.t - t0) * time_scale, (traj.progress.c - s0) * scale, traj.progress.k
    )
    return Trajectory(
        path, progress, name=name or traj.name, t_bounds=(0.0, traj.duration * time_scale)
    )


LAB_CHANGES_WHY = (
    "The 10 % lab preset cannot start from the paper's formation: its cart at the paper's "
    "trailer offset (-0.50, 0.50) m in the combine frame overlaps the combine body (bin 0.5 m "
    "wide), its spout (-0.15, 0.66) m is 0.34 m from that bin centre (limit 0.25 m), and its "
    "tractor beside the 0.914 m header collides with it for any deviation within R = 0.2 m "
    "(the planner then fails). The paper's robots were not the scaled machines (Magellan Pro "
    "robots with a scratch-built trailer, 'approximately 10 %'); the changes are the fewest "
    "found that fit its formation: hitch length from the initial positions, a 0.4 m bin "
    "(spout radius 0.2 m, the paper's ratio), the spout over the bin at the initial offset, "
    "a 0.6 m header (the paper's initial tractor then clears it by 3 cm)."
)


def paper_lab_vehicles():
    """The lab preset adapted to the paper's initial conditions, and the changes made
    (see :data:`LAB_CHANGES_WHY`)."""
    from graincart.vehicles import lab

    cart = PAPER_LAB_INITIAL["cart"]
    tractor = PAPER_LAB_INITIAL["tractor"]
    dx, dy = lab_offset()
    base = lab()
    changes = {
        "cart": {
            # Hitch length from the paper's initial trailer and tractor positions.
            "hitch_length": math.hypot(tractor[0] - cart[0], tractor[1] - cart[1]),
            "bin_length": 0.4,
            "bin_width": 0.4,
            "body_width": 0.4,
            "spout_radius": 0.2,  # the paper's ratio, 2.5 m for a 5 m bin
        },
        "combine": {
            # The spout over the bin centre at the paper's initial offset.
            "spout_x": dx + base.cart.bin_center_x,
            "spout_y": dy,
            # Narrower than the scaled 0.914 m so that the paper's initial tractor clears it.
            "header_width": 0.6,
        },
    }
    vehicles = base.with_(**{k: dict(v) for k, v in changes.items()})
    return vehicles, changes


def lab_offset() -> tuple[float, float]:
    """The paper's initial trailer position in the combine frame: (dx, dy) [m]."""
    xc, yc, hc = PAPER_LAB_INITIAL["combine"]
    xt, yt, _ = PAPER_LAB_INITIAL["cart"]
    c, s = math.cos(hc), math.sin(hc)
    return (c * (xt - xc) + s * (yt - yc), -s * (xt - xc) + c * (yt - yc))


def demo_lab(ctx: DemoContext, out: Path) -> dict:
    """The lab robots from the paper's initial conditions on the finishing pass scaled to
    10 % (the paper's lab path was "arbitrary and sized to fit the lab"); table 1."""
    from graincart.field.synthetic import default_trajectory
    from graincart.planners.formation import PlannerConfig

    vehicles, changes = paper_lab_vehicles()
    xc, yc, hc = PAPER_LAB_INITIAL["combine"]
    traj = scaled_trajectory(
        default_trajectory(), LAB_SCALE, hc, (xc, yc), name="finishing pass at 10 % (lab)"
    ).window(0.0, LAB_DURATION_S)
    cart, tractor = PAPER_LAB_INITIAL["cart"], PAPER_LAB_INITIAL["tractor"]
    case = Case(
        name="lab",
        trajectory=traj,
        vehicles=vehicles,
        config=PlannerConfig(fixed_start=1),  # the paper's 8 parameters: a0 = b0 = 0
        offset=lab_offset(),
        initial={
            "combine": PAPER_LAB_INITIAL["combine"],
            "tractor": (tractor[0], tractor[1], tractor[2], cart[2]),
        },
        info={
            "source": DEFAULT_TRACK + f" scaled by {LAB_SCALE:g} in space, "
            f"{math.sqrt(LAB_SCALE):.4f} in time, started at ({xc:g}, {yc:g}) heading {hc:g} rad, "
            f"its first {LAB_DURATION_S:g} s",
            "selection": None,
            "n_fixes": None,
            "vehicle_changes": changes,
            "vehicle_changes_why": LAB_CHANGES_WHY,
            "paper_initial_conditions": {k: list(v) for k, v in PAPER_LAB_INITIAL.items()},
            "paper_table1_pct": PAPER_TABLE1,
        },
    )
    result = run_case(case, out, quiet=ctx.args.quiet, command=_command_line(ctx.args))
    ctx.results["lab"] = result
    _report(result.summary, out / "summary.json")
    if result.plan.feasible:
        from graincart.envs.robot_run import format_table1, run_robots, table1

        table = table1(run_robots(result.plan, case.initial, seed=0))
        write_json(ctx.out / "table1.json", table)
        print(format_table1(table) + f" -> {ctx.out / 'table1.json'}")
    return result.summary


def demo_video(ctx: DemoContext, out: Path, frame_every: int = 20) -> dict:
    """The planner policy in the pymunk world on the default field: OUT/video/episode.gif."""
    import gymnasium as gym
    import imageio.v2 as imageio

    import graincart  # noqa: F401  (registers GrainCart-v0)
    from graincart.agents.planner_policy import FlatnessPlannerPolicy

    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("GrainCart-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    policy = FlatnessPlannerPolicy(env)
    frames, step, done = [env.render()], 0, False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        step += 1
        done = terminated or truncated
        if step % frame_every == 0 or done:
            frames.append(env.render())
    env.close()
    gif = out / "episode.gif"
    imageio.mimsave(gif, frames, duration=100, loop=0)  # [ms] per frame
    metrics = {k: v for k, v in info["episode_metrics"].items() if not isinstance(v, dict)}
    summary = {"gif": str(gif), "frames": len(frames), "steps": step, "episode_metrics": metrics}
    write_json(out / "summary.json", summary)
    return summary


def cmd_train(args) -> int:
    """``graincart train``: a new run (--algo, --config, --out) or --resume DIR."""
    from graincart.agents.config import load_config
    from graincart.agents.train import TrainingInterrupted, train

    if args.resume:
        run_dir = args.resume
        algo, config = args.algo, None
    else:
        if args.algo is None:
            return _fail("train: --algo is required for a new run (or give --resume DIR)")
        run_dir, algo = args.out, args.algo
        config = load_config(args.config or f"configs/{algo}.yaml", algo)
    try:
        out = train(
            algo,
            config,
            run_dir,
            seed=args.seed,
            timesteps=args.timesteps,
            resume=bool(args.resume),
            progress=not args.quiet,
        )
    except TrainingInterrupted as stop:
        print(
            f"interrupted: checkpoint {stop.checkpoint} saved; continue with: "
            f"{PROG} train --resume {run_dir}",
            file=sys.stderr,
        )
        return 128 + stop.signum  # 130 for SIGINT, 143 for SIGTERM
    except KeyboardInterrupt:  # while the envs were built or the final model saved
        print(
            f"interrupted outside the training loop; {PROG} train --resume {run_dir} continues "
            "from the newest checkpoint, if there is one",
            file=sys.stderr,
        )
        return 130
    print(f"trained -> {out}")
    return 0


def _parse_seeds(text: str, flag: str = "--seeds") -> list[int]:
    try:
        if "-" not in text:
            return [int(part) for part in text.split(",") if part.strip()]
        first, last = (int(part) for part in text.split("-", 1))
    except ValueError:
        raise CliError(f"{flag} {text!r}: expected 'A-B' or 'A,B,C' (integers)") from None
    if last < first:
        raise CliError(f"{flag} {text}: reversed range (write {last}-{first})")
    return list(range(first, last + 1))


def _parse_policies(values: list[str]) -> dict[str, str | list[str]]:
    """``--policy`` values by entry name; a name given with several models (KIND:DIR or
    NAME=KIND:DIR repeated) holds them as a list of training runs."""
    policies: dict[str, list[str]] = {}
    for value in values:
        name, sep, spec = value.partition("=")
        if not sep:
            name, spec = value.partition(":")[0], value
        if name in policies and ":" not in spec:
            raise CliError(
                f"--policy {value!r}: the name {name!r} is given twice (repeat a name only "
                "with models, the training runs of one entry)"
            )
        policies.setdefault(name, []).append(spec)
    return {name: specs[0] if len(specs) == 1 else specs for name, specs in policies.items()}


def cmd_bench(args) -> int:
    """``graincart bench``: evaluate the policies and write the results files."""
    from graincart.bench.evaluate import evaluate
    from graincart.bench.scenarios import SCENARIOS

    if args.list:
        for scenario in SCENARIOS.values():
            print(f"{scenario.name} (v{scenario.version}): {scenario.description}")
        return 0
    if not args.policy:
        return _fail("bench: the following arguments are required: --policy (or give --list)")
    paths = evaluate(
        _parse_policies(args.policy),
        args.scenarios,
        _parse_seeds(args.seeds),
        args.episodes,
        args.out,
        engine=args.engine,
        address=args.address,
        workers=args.workers,
        progress=not args.quiet,
        command=[PROG, *args.argv],
        overwrite=args.overwrite,
    )
    print(f"{len(paths)} results -> {args.out}")
    return 0


def cmd_sweep(args) -> int:
    """``graincart sweep``: train over the seeds, bench, leaderboard (exit 130 on Ctrl-C)."""
    from graincart.agents.config import load_config
    from graincart.bench.sweep import sweep

    config = load_config(args.config or f"configs/{args.algo}.yaml", args.algo)
    try:
        board = sweep(
            args.algo,
            config,
            _parse_seeds(args.seeds, "--seeds"),
            args.out,
            timesteps=args.timesteps,
            name=args.name,
            engine=args.engine,
            workers=args.workers,
            address=args.address,
            scenarios=args.scenarios,
            eval_seeds=_parse_seeds(args.eval_seeds, "--eval-seeds"),
            episodes=args.episodes,
            progress=not args.quiet,
            command=[PROG, *args.argv],
        )
    except KeyboardInterrupt:
        print(
            f"interrupted: finished runs, checkpoints and results are kept; rerun the same "
            f"command to continue ({args.out})",
            file=sys.stderr,
        )
        return 130
    print(f"leaderboard -> {board}")
    return 0


def cmd_leaderboard(args) -> int:
    """``graincart leaderboard``: LEADERBOARD.md and charts from results files."""
    from graincart.bench import read_results, render_leaderboard

    path = render_leaderboard(read_results(args.results), args.out, baseline_policy=args.baseline)
    print(f"leaderboard -> {path}")
    return 0


DemoStep = Callable[[DemoContext, Path], dict]

DEMO_STEPS: list[tuple[str, DemoStep]] = [
    ("full-scale", demo_full_scale),
    ("lab", demo_lab),
    ("video", demo_video),
]


def cmd_demo(args) -> int:
    """``graincart demo``: every step of :data:`DEMO_STEPS`; exit 2 if any is infeasible."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = DemoContext(args=args, out=out)
    combined = {"command": _command_line(args), "steps": [name for name, _ in DEMO_STEPS]}
    for name, step in DEMO_STEPS:
        combined[name] = step(ctx, out / name)
    write_json(out / "summary.json", combined)
    feasible = all(
        part.get("feasible", True) for part in combined.values() if isinstance(part, dict)
    )
    print(f"demo summary -> {out / 'summary.json'}")
    return 0 if feasible else 2


if __name__ == "__main__":
    sys.exit(main())
