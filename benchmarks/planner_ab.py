"""Two versions of the formation planner's window solve timed in one process, interleaved.

The working tree's ``graincart.planners.formation`` against the ``formation.py`` of another
git revision (loaded beside it as its own module; the rest of the package is shared), on
the problems of ``benchmarks/planner_speed.py``: its three cold windows from the zero start
and its warm receding windows (from the previous window's shifted solution). The versions
alternate window by window, so that a loaded machine slows both alike: compare them within
one run. Prints, per version, the medians of wall and CPU time [ms] of a window solve, the
failed solves (not converged or not passing the check of every sample) and the largest
objective gap to the working tree.

Usage::

    python benchmarks/planner_ab.py --against 0a0a30c --params 8 --repeats 9 --codegen
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import planner_speed as PS

from graincart.field.synthetic import default_trajectory
from graincart.planners import formation as FM
from graincart.vehicles import full_scale


def formation_at(revision: str):
    """``graincart/planners/formation.py`` at git ``revision``, imported as a module."""
    source = subprocess.run(
        ["git", "show", f"{revision}:graincart/planners/formation.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "formation_at.py"
    path.write_text(source)
    name = f"graincart.planners.formation_{revision}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # (its dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", required=True, help="git revision to compare with")
    parser.add_argument("--params", type=int, default=8, choices=sorted(PS.PARAMS))
    parser.add_argument("--repeats", type=int, default=9, help="timed rounds (default 9)")
    parser.add_argument("--codegen", action="store_true", help="PlannerConfig.codegen")
    args = parser.parse_args(argv)
    traj, vehicles = default_trajectory(), full_scale()
    offset = tuple(float(v) for v in vehicles.nominal_offset())
    fs = PS.PARAMS[args.params]
    windows = PS.make_windows(traj, vehicles, offset, PS.WINDOW_STARTS, 100.0, 100)
    length, commit = PS.RECEDING_M
    common = {"order": PS.ORDER, "fixed_start": fs, "n_points": 100, "codegen": args.codegen}
    receding = {"window_m": length, "commit_m": commit}
    problems = PS.receding_problems(traj, vehicles, offset, FM.PlannerConfig(**common, **receding))
    versions = {"working tree": FM, args.against: formation_at(args.against)}
    runs = {}
    for name, module in versions.items():
        cold_cfg = module.PlannerConfig(**common)
        warm_cfg = module.PlannerConfig(**common, **receding)
        cold = [
            (w.samples, w.times, np.zeros((2, fs)), np.zeros(2 * (PS.ORDER + 1 - fs)))
            for w in windows
        ]
        solvers = (
            module.CasadiSolver(vehicles, offset, cold_cfg),
            module.CasadiSolver(vehicles, offset, warm_cfg),
        )
        runs[name] = (module, [(cold, solvers[0], cold_cfg), (problems, solvers[1], warm_cfg)])
    times = {name: ([], []) for name in versions}
    objectives = {name: ([], []) for name in versions}
    failed = dict.fromkeys(versions, 0)
    for r in range(args.repeats + 1):  # the first round builds the NLPs: untimed
        for name, (module, kinds) in runs.items():
            for kind, (probs, solver, cfg) in enumerate(kinds):
                for samples, sample_times, fixed, x0 in probs:
                    tic, cpu = time.perf_counter(), time.process_time()
                    win, bad = module._solve_window(
                        solver, samples, fixed, x0, vehicles, offset, cfg, sample_times
                    )
                    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
                    if r:
                        times[name][kind].append((wall, cpu))
                        objectives[name][kind].append(float(win.objective))
                        failed[name] += bool(bad) or win.status != "Solve_Succeeded"
    print(f"{args.params} parameters, 100 points, {args.repeats} rounds, codegen={args.codegen}")
    base = objectives["working tree"]
    for name in versions:
        row = [f"{name:>14}"]
        for kind, label in enumerate(("cold", "warm")):
            wall = statistics.median(t[0] for t in times[name][kind]) * 1e3
            cpu = statistics.median(t[1] for t in times[name][kind]) * 1e3
            a, b = np.array(objectives[name][kind]), np.array(base[kind])
            gap = np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12))
            row.append(f"{label} {wall:.2f} ms wall, {cpu:.2f} ms CPU (gap {gap:.1e})")
        print(" | ".join(row) + f" | failed {failed[name]}")


if __name__ == "__main__":
    main()
