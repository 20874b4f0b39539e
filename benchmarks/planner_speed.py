"""Formation-planner solve time: CasADi (sqpmethod + qpOASES) beside scipy SLSQP, same problems.

Solves the minimax problem of eq. 13 (Hao et al. 2004) on a few 100 m windows of the default
combine path (:func:`graincart.field.synthetic.default_trajectory`, where the nominal
formation collides with the header, so the optimiser has work to do) for

* 8 parameters (order 4, ``fixed_start=1``: the paper's a0 = b0 = 0) and 10 parameters
  (order 4, ``fixed_start=0``), times
* 100 and 1,000 samples per window,

each with one solver per (problem, solver kind) built once and reused. A timed solve is one
call of the planner's window solve (``formation._solve_window``: slot selection, the NLP,
the full-constraint check, extra rounds when samples or a circle pair were missed), from the
same zero start every time, windows taken in turn (repeat-major). CasADi solves a screened
subset of the samples (``PlannerConfig.sample_slots``): ``casadi_rounds_mean`` is its NLP
solves per window solve, ``casadi_samples_max`` the most samples in one NLP and
``casadi_fallbacks`` the window solves that ended on every sample; SLSQP solves every sample.
The first CasADi call (first window) builds the NLP and is not timed: ``build_s`` = that call
minus the steady median on the same window; an untimed solve of each other window builds
the NLP sizes it needs first. A later solve can still need a size new to the solver (its
path depends on the qpOASES hot starts before it; a fallback builds the full NLP): it is
timed, counted in ``casadi_builds_timed`` and left out of the profile. Medians pool every
timed solve over windows and repeats. ``objective_gap`` is the largest
over windows of |J_casadi - J_slsqp| / max(|J_casadi|, |J_slsqp|), J = max dev^2.

Targets (issue 9): the CasADi median <= 5 ms at 100 points, >= 100x faster than SLSQP at an
equal optimum (the paper: 0.9 s with CFSQP for 8 parameters and 100 points), and receding
windows warm-started from the previous window's solution <= 1 ms. The human-readable
mode also breaks the CasADi time down by ``solver.stats()`` (t_wall_*/t_proc_* per window
solve: nlp_hess_l, QP, nlp_jac_fg, nlp_fg, linesearch, ...), plus the rest of the NLP call and
the window-level work around it. Wall times on a loaded machine are noisy (CasADi's CPU time,
``casadi_cpu_median_s``, is steadier); SLSQP's numpy/LAPACK may run several BLAS threads
(its CPU time then exceeds its wall time): for a one-thread comparison run with
``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1``.

Usage::

    .venv/bin/python benchmarks/planner_speed.py          # ~30 s on 2 busy cores (~5 s builds)
    .venv/bin/python benchmarks/planner_speed.py --quick  # ~20 s: 1000 points on 1 window, 1 solve
    .venv/bin/python benchmarks/planner_speed.py --repeats 10 --slsqp-repeats 2 --json
    .venv/bin/python benchmarks/planner_speed.py --points 100 --params 8
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import casadi  # noqa: F401  (imported here so its import is not timed inside a build)
import numpy as np
import scipy.optimize  # noqa: F401  (SlsqpSolver imports it lazily: keep that out of timings)
from tqdm import tqdm

from graincart.field.synthetic import default_trajectory
from graincart.planners import formation as FM
from graincart.vehicles import full_scale

# -- The planner's private API used here: a rename in formation.py is a change on these lines.
solve_window = FM._solve_window
time_of_sigma = FM._time_of_sigma


def casadi_stats(solver: FM.CasadiSolver, previous: dict) -> dict:
    """``stats()`` of the last NLP call of ``solver``. Its NLPs are called through CasADi's
    buffers, whose timers and call counts add up over calls: those are the difference from
    ``previous``, {NLP id: its stats after its previous call} (updated)."""
    nlp = solver.last
    now = dict(nlp.stats())
    before = previous.get(id(nlp), {})
    previous[id(nlp)] = now
    cumulative = ("t_proc_", "t_wall_", "n_call_")
    return {k: v - before.get(k, 0) if k.startswith(cumulative) else v for k, v in now.items()}


def built_nlps(solver: FM.CasadiSolver) -> dict:
    """The NLPs ``solver`` has built: {(fixed coefficients, sample slots): Function}."""
    return {key: nlp.function for key, nlp in solver._solvers.items()}


# --

ORDER = 4
PARAMS = {8: 1, 10: 0}  # n_params -> fixed_start at order 4
WINDOW_STARTS = (0.0, 130.0, 260.0)  # [m] after the path's start; the path is ~366 m long
TARGET_CASADI_S = 0.005  # cold, at 8 parameters and 100 points (issue 9)
TARGET_RATIO = 100.0
TARGET_WARM_S = 0.001  # receding windows warm-started from the previous one
QUICK_POINTS = 1000  # --quick trims problems with at least this many points
GAP_TOL = 1e-4  # objective_gap below which both solvers reached the same optimum
PAPER_CFSQP_S = 0.9  # 8 parameters, 100 points (Hao et al. 2004, section 4)
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass
class Run:
    """Timed window solves of one solver on one problem."""

    wall: dict[int, list[float]] = field(default_factory=dict)  # window -> [s]
    cpu: dict[int, list[float]] = field(default_factory=dict)  # process CPU time [s]
    nlp: dict[int, list[float]] = field(default_factory=dict)  # solver.solve calls only [s]
    objective: dict[int, list[float]] = field(default_factory=dict)
    rounds: list[int] = field(default_factory=list)  # NLP solves per window solve
    samples: list[int] = field(default_factory=list)  # samples in each NLP call
    fallbacks: int = 0  # window solves that solved every sample after screening
    statuses: set[str] = field(default_factory=set)
    violations: int = 0
    first_s: float = float("nan")  # construction + first solve of the first window
    stats: list[dict] = field(default_factory=list)  # CasADi stats of the profiled NLP calls
    nlp_calls: list[tuple[float, float]] = field(default_factory=list)  # (wall, CPU) [s] of them
    profiled: list[tuple[float, float]] = field(default_factory=list)  # their window solves
    builds_timed: int = 0  # timed CasADi window solves that built an NLP (not profiled)
    instructions: dict = field(default_factory=dict)  # CasADi: SX instructions per sample slot

    def pooled(self, attr: str, windows) -> list[float]:
        data = getattr(self, attr)
        return [v for w in windows for v in data.get(w, [])]

    def median(self, attr: str, windows) -> float:
        values = self.pooled(attr, windows)
        return statistics.median(values) if values else float("nan")

    @property
    def feasible(self) -> bool:
        return self.statuses <= {"Solve_Succeeded"} and self.violations == 0


class _Timed:
    """Wraps a planner solver: records wall, CPU time (and CasADi stats) of each NLP call."""

    def __init__(self, inner):
        self.inner = inner
        self.calls: list[tuple[float, float, dict | None, int]] = []
        self._stats: dict = {}  # casadi_stats' previous stats per NLP

    def solve(self, prob):
        tic, cpu = time.perf_counter(), time.process_time()
        out = self.inner.solve(prob)
        wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
        stats = None
        if isinstance(self.inner, FM.CasadiSolver):
            stats = casadi_stats(self.inner, self._stats)
        self.calls.append((wall, cpu, stats, len(prob.samples.tau)))
        return out


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send C-level stdout to stderr (qpOASES prints a banner when an NLP is built)."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


@dataclass(frozen=True)
class Window:
    """One benchmark window: samples, sample times and its nominal (zero-deviation) gap."""

    start_m: float
    samples: FM.WindowSamples
    times: np.ndarray
    nominal_gap_m: float


def make_windows(traj, vehicles, offset, starts, length_m: float, n_points: int) -> list[Window]:
    """Windows of ``length_m`` at ``starts`` [m] after the path start, ``n_points`` samples."""
    s0 = float(traj.sigma(traj.t_start)[0])
    s_end = float(traj.sigma(traj.t_end)[0])
    out = []
    for start in starts:
        a, b = s0 + start, s0 + start + length_m
        if b > s_end + 1e-9:
            raise ValueError(
                f"window at +{start:g} m (+{length_m:g} m) ends past the path ({s_end - s0:.1f} m)"
            )
        samples = FM.WindowSamples.from_trajectory(traj, a, b, n_points)
        poses = FM.formation_poses(np.zeros(2 * (ORDER + 1)), samples, vehicles, offset)
        gaps, _ = FM.pair_gaps(poses, vehicles, vehicles.clearance_margin)
        out.append(Window(start, samples, time_of_sigma(traj, samples.sigma), float(gaps.min())))
    return out


def timed_solve(solver: _Timed, window: Window, cfg: FM.PlannerConfig, vehicles, offset):
    """One window solve from the zero start: (wall, cpu, Window result, violations, calls)."""
    fs = cfg.fixed_start
    fixed = np.zeros((2, fs))
    x0 = np.zeros(2 * (cfg.n_coeffs - fs))
    solver.calls.clear()
    tic, cpu = time.perf_counter(), time.process_time()
    win, bad = solve_window(solver, window.samples, fixed, x0, vehicles, offset, cfg, window.times)
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    return wall, cpu, win, bad, list(solver.calls)


def measure(
    kind: str,
    n_params: int,
    windows: list[Window],
    repeats: int,
    vehicles,
    offset,
    bar: tqdm,
    codegen: bool = False,
) -> Run:
    """Build one solver of ``kind`` and time ``repeats`` solves of every window (repeat-major)."""
    cfg = FM.PlannerConfig(
        order=ORDER,
        fixed_start=PARAMS[n_params],
        n_points=len(windows[0].samples.sigma),
        solver=kind,
        codegen=codegen,
    )
    run = Run()
    tic = time.perf_counter()
    solver = _Timed(FM.SOLVERS[kind](vehicles, offset, cfg))
    construct = time.perf_counter() - tic
    label = f"{n_params}p/{cfg.n_points}pts {kind}"
    if kind == "casadi":  # the first call builds the NLP: untimed
        bar.set_description(f"{label} build + first solve")
        wall, *_ = timed_solve(solver, windows[0], cfg, vehicles, offset)
        run.first_s = construct + wall
        for w in windows[1:]:  # and the NLP sizes the other windows need first
            timed_solve(solver, w, cfg, vehicles, offset)
        bar.update()
    for r in range(repeats):
        for i, w in enumerate(windows):
            bar.set_description(f"{label} rep {r + 1}/{repeats} w{i}")
            n_built = len(built_nlps(solver.inner)) if kind == "casadi" else 0
            wall, cpu, win, bad, calls = timed_solve(solver, w, cfg, vehicles, offset)
            built = kind == "casadi" and len(built_nlps(solver.inner)) > n_built
            if kind != "casadi" and r == 0 and i == 0:
                run.first_s = construct + wall
            run.wall.setdefault(i, []).append(wall)
            run.cpu.setdefault(i, []).append(cpu)
            run.nlp.setdefault(i, []).append(sum(c[0] for c in calls))
            run.objective.setdefault(i, []).append(float(win.objective))
            run.rounds.append(len(calls))
            run.samples += [c[3] for c in calls]
            run.fallbacks += calls[0][3] < cfg.n_points == calls[-1][3]
            run.statuses.add(str(win.status))
            run.violations += len(bad)
            run.builds_timed += built
            if not built:  # a solve that built an NLP (a size new to it) is timed, not profiled
                run.profiled.append((wall, cpu))
                run.nlp_calls += [(c[0], c[1]) for c in calls]
                run.stats += [c[2] for c in calls if c[2] is not None]
            bar.update()
    if kind == "casadi" and not codegen:  # the largest NLP built: size per sample slot
        (_, slots), nlp = max(built_nlps(solver.inner).items(), key=lambda kv: kv[0][1])
        run.instructions = {"slots": slots}
        for name in ("fg", "jac_fg", "hess_l"):
            function = nlp.get_function(f"nlp_{name}")
            # the derivatives map one sample's SX function over the slots
            sample = [f for f in function.find_functions() if f.class_name() == "SXFunction"]
            count = sample[0].n_instructions() if sample else function.n_instructions() / slots
            run.instructions[name] = count
    return run


RECEDING_M = (100.0, 50.0)  # receding windows: length and advance [m], as `graincart plan`


def receding_windows(
    traj, vehicles, offset, n_params: int, n_points: int, repeats: int, bar, codegen: bool
):
    """The receding windows of ``plan_formation`` (``RECEDING_M``) after the first, each
    solved warm (from the previous window's shifted free coefficients, at the continuity the
    plan kept) and cold (zero start), interleaved, with one solver whose NLPs an untimed
    pass builds. Returns (warm, cold: [(wall, CPU)] [s], largest objective gap, warm solves
    that failed).
    """
    length, commit = RECEDING_M
    cfg = FM.PlannerConfig(
        order=ORDER,
        fixed_start=PARAMS[n_params],
        n_points=n_points,
        window_m=length,
        commit_m=commit,
        codegen=codegen,
    )
    problems = receding_problems(traj, vehicles, offset, cfg)
    solver = FM.SOLVERS["casadi"](vehicles, offset, cfg)
    for samples, times, fixed, x0 in problems:  # builds every NLP size needed: untimed
        for start in (x0, np.zeros_like(x0)):
            solve_window(solver, samples, fixed, start, vehicles, offset, cfg, times)
    warm, cold, gap, failed = [], [], 0.0, 0
    for _ in range(repeats):
        for samples, times, fixed, x0 in problems:
            objectives = []
            for start, out in ((x0, warm), (np.zeros_like(x0), cold)):
                tic, cpu = time.perf_counter(), time.process_time()
                win, bad = solve_window(solver, samples, fixed, start, vehicles, offset, cfg, times)
                out.append((time.perf_counter() - tic, time.process_time() - cpu))
                objectives.append(float(win.objective))
                failed += bool(bad) and out is warm
            gap = max(gap, abs(objectives[0] - objectives[1]) / max(*map(abs, objectives), 1e-12))
            bar.update()
    return warm, cold, gap, failed


def receding_problems(traj, vehicles, offset, cfg: FM.PlannerConfig) -> list[tuple]:
    """The receding windows of ``plan_formation`` with ``cfg`` after the first: (samples,
    sample times, fixed coefficients at the continuity the plan kept, warm start from the
    previous window's shifted solution) each."""
    nc = cfg.n_coeffs
    with contextlib.redirect_stdout(sys.stderr):
        plan = FM.plan_formation(traj, vehicles, offset=offset, config=cfg)
    problems = []
    for prev, win in zip(plan.windows[:-1], plan.windows[1:], strict=True):
        span = prev.sigma1 - prev.sigma0
        start, ratio = (win.sigma0 - prev.sigma0) / span, (win.sigma1 - win.sigma0) / span
        shifted = np.stack(
            [FM.shift_polynomial(prev.coeffs[i * nc : (i + 1) * nc], start, ratio) for i in (0, 1)]
        )
        kept = win.continuity + 1
        samples = FM.WindowSamples.from_trajectory(traj, win.sigma0, win.sigma1, cfg.n_points)
        times = time_of_sigma(traj, samples.sigma)
        x0 = FM.warm_start(shifted, kept, (1.0 - start) / ratio)
        problems.append((samples, times, shifted[:, :kept], x0))
    return problems


def objective_gap(a: Run, b: Run, windows) -> float:
    gaps = []
    for w in windows:
        ja, jb = statistics.median(a.objective[w]), statistics.median(b.objective[w])
        gaps.append(abs(ja - jb) / max(abs(ja), abs(jb), 1e-12))
    return max(gaps) if gaps else float("nan")


def profile(run: Run) -> dict:
    """Mean per window solve [s], wall and CPU, of each part of the CasADi solve.

    The parts are ``solver.stats()``'s t_wall_*/t_proc_* entries, except that sqpmethod's
    ``linesearch`` timer encloses the line search's own ``nlp_fg`` calls: it is shown as
    ``linesearch - nlp_fg`` (its own work, a lower bound). ``rest`` is the NLP call's time
    outside the stats (nlpsol argument handling, ``CasadiSolver.solve``'s parameter assembly
    and stdout silencing); ``window`` is ``_solve_window``'s work around the NLP calls (slot
    selection, every-pair collision and constraint check). Timed solves that built an NLP
    (``casadi_builds_timed``) are left out.
    """
    n = len(run.profiled)
    if not run.stats or not n:
        return {}
    keys = sorted({k[len("t_wall_") :] for s in run.stats for k in s if k.startswith("t_wall_")})
    parts: dict[str, dict[str, float]] = {}
    for key in keys:
        wall = sum(float(s.get(f"t_wall_{key}", 0.0)) for s in run.stats) / n
        proc = sum(float(s.get(f"t_proc_{key}", 0.0)) for s in run.stats) / n
        calls = sum(int(s.get(f"n_call_{key}", 0)) for s in run.stats) / n
        if wall or calls:
            parts[key] = {"wall_s": wall, "proc_s": proc, "calls": calls}
    if "linesearch" in parts and "nlp_fg" in parts:
        ls, fg = parts.pop("linesearch"), parts["nlp_fg"]
        parts["linesearch - nlp_fg"] = {
            "wall_s": max(ls["wall_s"] - fg["wall_s"], 0.0),
            "proc_s": max(ls["proc_s"] - fg["proc_s"], 0.0),
            "calls": ls["calls"],
        }
    nlp_wall = sum(c[0] for c in run.nlp_calls) / n
    nlp_cpu = sum(c[1] for c in run.nlp_calls) / n
    window_wall = sum(w for w, _ in run.profiled) / n
    window_cpu = sum(c for _, c in run.profiled) / n
    parts["rest of the NLP call"] = {
        "wall_s": nlp_wall - sum(v["wall_s"] for v in parts.values()),
        "proc_s": nlp_cpu - sum(v["proc_s"] for v in parts.values()),
        "calls": len(run.nlp_calls) / n,
    }
    parts["window: slots + full check"] = {
        "wall_s": window_wall - nlp_wall,
        "proc_s": window_cpu - nlp_cpu,
        "calls": 1.0,
    }
    return {
        "parts": parts,
        "sqp_iterations": sum(int(s.get("iter_count", 0)) for s in run.stats) / n,
        "nlp_solves": len(run.nlp_calls) / n,
        "window_wall_s": window_wall,
        "window_cpu_s": window_cpu,
        "instructions_per_slot": run.instructions,
    }


def summarise(n_params, n_points, windows, runs: dict[str, Run]) -> dict:
    casadi_run, slsqp_run = runs.get("casadi"), runs.get("slsqp")
    common = [i for i in range(len(windows)) if all(i in r.wall for r in runs.values())]
    row: dict = {"n_params": n_params, "n_points": n_points}
    c_med = casadi_run.median("wall", common) if casadi_run else float("nan")
    s_med = slsqp_run.median("wall", common) if slsqp_run else float("nan")
    row["casadi_median_s"] = c_med
    row["slsqp_median_s"] = s_med
    row["ratio"] = s_med / c_med if casadi_run and slsqp_run else float("nan")
    row["objective_gap"] = (
        objective_gap(casadi_run, slsqp_run, common) if casadi_run and slsqp_run else float("nan")
    )
    if casadi_run:
        c_w0 = statistics.median(casadi_run.wall[0]) if 0 in casadi_run.wall else float("nan")
        row["build_s"] = casadi_run.first_s - c_w0
    else:
        row["build_s"] = float("nan")
    row["windows_m"] = [windows[i].start_m for i in common]
    for kind, run in runs.items():
        row[f"{kind}_cpu_median_s"] = run.median("cpu", common)
        row[f"{kind}_nlp_median_s"] = run.median("nlp", common)
        row[f"{kind}_solves"] = len(run.pooled("wall", common))
        row[f"{kind}_rounds_max"] = max(run.rounds) if run.rounds else 0
        row[f"{kind}_rounds_mean"] = statistics.mean(run.rounds) if run.rounds else 0.0
        row[f"{kind}_samples_max"] = max(run.samples) if run.samples else 0
        row[f"{kind}_fallbacks"] = run.fallbacks
        row[f"{kind}_builds_timed"] = run.builds_timed
        row[f"{kind}_feasible"] = run.feasible
        row[f"{kind}_objectives"] = [statistics.median(run.objective[i]) for i in common]
    row["nominal_min_gap_m"] = [windows[i].nominal_gap_m for i in common]
    if casadi_run:
        row["casadi_profile"] = profile(casadi_run)
    return row


def _json_safe(value):
    """``value`` with NaN/inf floats as None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _fmt_s(x: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    return f"{x * 1e3:.1f} ms" if x < 1 else f"{x:.2f} s"


def print_table(rows: list[dict]) -> None:
    head = (
        f"{'n_params':>8} {'n_points':>8} {'casadi_median_s':>16} {'slsqp_median_s':>15} "
        f"{'ratio':>7} {'objective_gap':>13} {'build_s':>9} {'casadi_cpu':>11} "
        f"{'casadi_nlp':>11} {'solves c/s':>10} {'feasible':>9} {'rounds':>6} {'samples':>7} "
        f"{'fallbacks':>9}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        feas = "/".join(
            "yes" if r.get(f"{k}_feasible") else ("no" if f"{k}_feasible" in r else "-")
            for k in ("casadi", "slsqp")
        )
        ratio = f"{r['ratio']:.1f}x" if np.isfinite(r["ratio"]) else "n/a"
        gap = f"{r['objective_gap']:.1e}" if np.isfinite(r["objective_gap"]) else "n/a"
        print(
            f"{r['n_params']:>8} {r['n_points']:>8} {_fmt_s(r['casadi_median_s']):>16} "
            f"{_fmt_s(r['slsqp_median_s']):>15} {ratio:>7} {gap:>13} "
            f"{_fmt_s(r['build_s']):>9} {_fmt_s(r.get('casadi_cpu_median_s', np.nan)):>11} "
            f"{_fmt_s(r.get('casadi_nlp_median_s', np.nan)):>11} "
            f"{r.get('casadi_solves', 0):>4}/{r.get('slsqp_solves', 0):<5} {feas:>9} "
            f"{r.get('casadi_rounds_mean', 0.0):>6.1f} {r.get('casadi_samples_max', 0):>7} "
            f"{r.get('casadi_fallbacks', 0):>9}"
        )


def print_targets(rows: list[dict]) -> None:
    print("\nTargets (CasADi median = the whole window solve, wall clock):")
    for r in rows:
        tag = f"  {r['n_params']:>2} params, {r['n_points']:>4} points:"
        if not np.isfinite(r["casadi_median_s"]):
            print(f"{tag} no CasADi timing")
            continue
        if r["n_points"] == 100:
            ok = r["casadi_median_s"] <= TARGET_CASADI_S
            print(
                f"{tag} CasADi {_fmt_s(r['casadi_median_s'])} <= {TARGET_CASADI_S * 1e3:.0f} ms"
                f" ... {'PASS' if ok else 'FAIL'}"
            )
        if np.isfinite(r["ratio"]):
            same = r["objective_gap"] <= GAP_TOL and r["casadi_feasible"] and r["slsqp_feasible"]
            ok = r["ratio"] >= TARGET_RATIO and same
            print(
                f"{tag} {r['ratio']:.1f}x faster than SLSQP (>= {TARGET_RATIO:.0f}x), "
                f"equal optimum (gap {r['objective_gap']:.1e} <= {GAP_TOL:g}): "
                f"{'yes' if same else 'NO'} ... {'PASS' if ok else 'FAIL'}"
            )
        if "casadi_warm_median_s" in r:
            ok = r["casadi_warm_median_s"] <= TARGET_WARM_S and not r["warm_failed"]
            print(
                f"{tag} receding windows warm {_fmt_s(r['casadi_warm_median_s'])} (CPU "
                f"{_fmt_s(r['casadi_warm_cpu_median_s'])}), cold "
                f"{_fmt_s(r['casadi_receding_cold_median_s'])} (CPU "
                f"{_fmt_s(r['casadi_receding_cold_cpu_median_s'])}), gap "
                f"{r['warm_objective_gap']:.1e}, {r['warm_failed']} failed: warm <= "
                f"{TARGET_WARM_S * 1e3:.0f} ms ... {'PASS' if ok else 'FAIL'}"
            )
        if r["n_params"] == 8 and r["n_points"] == 100:
            print(
                f"{tag} paper (CFSQP, 2004 hardware) {PAPER_CFSQP_S} s -> "
                f"{PAPER_CFSQP_S / r['casadi_median_s']:.0f}x the CasADi median"
            )


def print_profile(rows: list[dict]) -> None:
    for r in rows:
        prof = r.get("casadi_profile")
        if not prof:
            continue
        wall, cpu = prof["window_wall_s"], prof["window_cpu_s"]
        print(
            f"\nWhere the CasADi time goes: {r['n_params']} params, {r['n_points']} points, "
            "mean per window "
            f"solve ({prof['nlp_solves']:.2f} NLP solves, {prof['sqp_iterations']:.1f} SQP "
            "iterations)"
        )
        print(f"  {'part':30s} {'wall':>10} {'share':>6} {'CPU':>10} {'share':>6} {'calls':>6}")
        parts = prof["parts"].items()
        for key, v in sorted(parts, key=lambda kv: -kv[1]["proc_s"]):
            print(
                f"  {key:30s} {_fmt_s(v['wall_s']):>10} {100 * v['wall_s'] / wall:5.1f}% "
                f"{_fmt_s(v['proc_s']):>10} {100 * v['proc_s'] / cpu:5.1f}% {v['calls']:6.1f}"
            )
        print(f"  {'total (window solve)':30s} {_fmt_s(wall):>10} {'':6s} {_fmt_s(cpu):>10}")
        size = prof["instructions_per_slot"]
        if not size:  # --codegen: compiled functions
            continue
        print(
            f"  SX instructions per sample slot (NLP of {size['slots']} slots): constraints "
            f"{size['fg']:.0f}, constraints and Jacobian {size['jac_fg']:.0f}, Lagrangian "
            f"Hessian {size['hess_l']:.0f}"
        )


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed CasADi solves per window (default 3)"
    )
    parser.add_argument(
        "--slsqp-repeats", type=int, default=1, help="timed SLSQP solves per window (default 1)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f">= {QUICK_POINTS} points: the first window only, one timed solve per solver",
    )
    parser.add_argument(
        "--points", type=int, nargs="+", default=[100, 1000], help="samples per window"
    )
    parser.add_argument(
        "--params", type=int, nargs="+", default=[8, 10], choices=sorted(PARAMS), help="n_params"
    )
    parser.add_argument(
        "--windows",
        type=float,
        nargs="+",
        default=list(WINDOW_STARTS),
        help="window starts [m] after the path's start",
    )
    parser.add_argument("--window-m", type=float, default=100.0, help="window length [m]")
    parser.add_argument(
        "--solvers", nargs="+", default=["casadi", "slsqp"], choices=sorted(FM.SOLVERS)
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per problem")
    parser.add_argument(
        "--codegen",
        action="store_true",
        help="CasADi: compiled derivatives and window checks (PlannerConfig.codegen, cached)",
    )
    parser.add_argument(
        "--no-warm", action="store_true", help="skip the warm-started receding windows"
    )
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.slsqp_repeats < 1:
        parser.error("--repeats and --slsqp-repeats must be >= 1")
    if any(n < 5 for n in args.points):
        parser.error("--points must be >= 5")
    if not args.window_m > 0:
        parser.error("--window-m must be positive")

    traj = default_trajectory()
    vehicles = full_scale()
    offset = tuple(float(v) for v in vehicles.nominal_offset())
    plan = []  # (n_params, n_points, windows, repeats per solver)
    for n_points in args.points:
        quick = args.quick and n_points >= QUICK_POINTS
        starts = args.windows[:1] if quick else args.windows
        reps = {"casadi": args.repeats, "slsqp": args.slsqp_repeats}
        if quick:
            reps = dict.fromkeys(reps, 1)
        try:
            windows = make_windows(traj, vehicles, offset, starts, args.window_m, n_points)
        except ValueError as err:
            parser.error(str(err))
        for w in windows:
            if w.nominal_gap_m >= 0:
                print(
                    f"note: window +{w.start_m:g} m: the nominal formation does not collide",
                    file=sys.stderr,
                )
        for n_params in args.params:
            plan.append((n_params, n_points, windows, reps))
    total = sum(len(w) * reps[k] + (k == "casadi") for *_, w, reps in plan for k in args.solvers)
    rows = []
    with _stdout_to_stderr(), tqdm(total=total, file=sys.stderr, unit="solve") as bar:
        for n_params, n_points, windows, reps in plan:
            runs = {
                kind: measure(
                    kind, n_params, windows, reps[kind], vehicles, offset, bar, args.codegen
                )
                for kind in args.solvers
            }
            rows.append(summarise(n_params, n_points, windows, runs))
            if "casadi" in args.solvers and not args.no_warm:
                bar.set_description(f"{n_params}p/{n_points}pts receding windows")
                warm, cold, gap, failed = receding_windows(
                    traj, vehicles, offset, n_params, n_points, reps["casadi"], bar, args.codegen
                )
                for key, runs in (("casadi_warm", warm), ("casadi_receding_cold", cold)):
                    rows[-1][f"{key}_median_s"] = statistics.median(w for w, _ in runs)
                    rows[-1][f"{key}_cpu_median_s"] = statistics.median(c for _, c in runs)
                rows[-1]["warm_objective_gap"] = gap
                rows[-1]["warm_failed"] = failed

    if args.json:
        for row in rows:
            print(json.dumps(_json_safe(row)))
    else:
        print(
            f"Formation planner, eq. 13, order {ORDER}, {args.window_m:g} m windows of the "
            f"default path at +{', +'.join(f'{s:g}' for s in args.windows)} m; "
            f"{args.repeats} CasADi / {args.slsqp_repeats} SLSQP timed solves per window"
            + (
                f" (--quick: >= {QUICK_POINTS} points: the first window, 1 timed solve)"
                if args.quick
                else ""
            )
        )
        threads = {k: os.environ[k] for k in _THREAD_VARS if k in os.environ}
        print(f"{os.cpu_count()} CPUs; BLAS thread settings: {threads or 'defaults'}")
        print_table(rows)
        print_targets(rows)
        print_profile(rows)
    return rows


if __name__ == "__main__":
    main()
