"""CasADi codegen with an on-disk cache (planners/codegen.py)."""

import shutil

import casadi as ca
import numpy as np
import pytest

from graincart.planners import codegen


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GRAINCART_CACHE", str(tmp_path))
    return tmp_path / "codegen"


def _function():
    x = ca.SX.sym("x", 2)
    return ca.Function(
        "rosen_hess", [x], [ca.hessian((1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2, x)[0]]
    )


@pytest.mark.skipif(shutil.which(codegen.CC) is None, reason=f"no C compiler {codegen.CC!r}")
def test_compiled_function_agrees_and_compiles_once(cache, monkeypatch):
    f = _function()
    g = codegen.compiled(f)
    assert g is not None
    x = np.array([0.3, -1.2])
    assert np.asarray(g(x)) == pytest.approx(np.asarray(f(x)), rel=1e-14)
    libraries = sorted(cache.glob("*.so"))
    assert len(libraries) == 1
    calls = []
    monkeypatch.setattr(codegen.subprocess, "run", lambda *a, **k: calls.append(a))
    assert codegen.compiled(_function()) is not None  # same source: loaded from the cache
    assert calls == [] and sorted(cache.glob("*.so")) == libraries


def test_no_compiler_falls_back_to_none_with_one_warning(cache, monkeypatch):
    monkeypatch.setattr(codegen, "CC", "no-such-compiler-graincart")
    codegen._warn_no_compiler.cache_clear()
    with pytest.warns(UserWarning, match="no C compiler") as record:
        assert codegen.compiled(_function()) is None
        assert codegen.compiled(_function()) is None  # a second function: no second warning
    assert len([w for w in record if "no C compiler" in str(w.message)]) == 1
    assert not cache.exists() or not list(cache.glob("*.so"))


@pytest.mark.skipif(shutil.which(codegen.CC) is None, reason=f"no C compiler {codegen.CC!r}")
@pytest.mark.parametrize("n_fixed", [0, 2])
def test_compiled_window_data_agree_with_the_numpy_chain(cache, n_fixed):
    """The compiled affine maps, screening terms and per-sample check (PlannerConfig.codegen)
    are the numpy chain's values at a deviation that moves every vehicle: same maths, to
    rounding."""
    from graincart.field.synthetic import default_trajectory
    from graincart.planners import formation as FM
    from graincart.vehicles import full_scale

    traj, vehicles = default_trajectory(), full_scale()
    offset = tuple(float(v) for v in vehicles.nominal_offset())
    s0 = float(traj.sigma(traj.t_start)[0]) + 130.0
    samples = FM.WindowSamples.from_trajectory(traj, s0, s0 + 100.0, 40)
    fixed = np.array([[0.3, -0.1], [-0.2, 0.05]])[:, :n_fixed]
    numpy_cols = FM._affine_columns(samples, fixed, 5, offset)
    compiled_cols = FM._affine_columns(samples, fixed, 5, offset, codegen=True)
    np.testing.assert_allclose(compiled_cols, numpy_cols, rtol=1e-12, atol=1e-11)
    x = np.random.default_rng(1).normal(scale=0.3, size=2 * (5 - n_fixed))
    plain, fast = FM.PlannerConfig(), FM.PlannerConfig(codegen=True)
    terms, gaps, _ = FM._evaluate_affine(numpy_cols, x, samples, vehicles, plain)
    fast_terms, fast_gaps, _ = FM._evaluate_affine(numpy_cols, x, samples, vehicles, fast)
    assert set(fast_terms) == {"dev_sq", *FM._G_ORDER}
    for key, value in fast_terms.items():
        np.testing.assert_allclose(value, terms[key], rtol=1e-12, atol=1e-12)
    assert gaps.min() < 0  # the check covers colliding pairs
    np.testing.assert_allclose(fast_gaps, gaps, rtol=1e-12, atol=1e-11)
    coeffs = np.asarray(FM._split(x, fixed, 5))  # the whole chain from the coefficients
    terms, gaps, _ = FM._evaluate(coeffs, samples, vehicles, offset, plain)
    fast_terms, fast_gaps, _ = FM._evaluate(coeffs, samples, vehicles, offset, plain, True)
    for key, value in fast_terms.items():
        np.testing.assert_allclose(value, terms[key], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast_gaps, gaps, rtol=1e-12, atol=1e-11)


@pytest.mark.skipif(shutil.which(codegen.CC) is None, reason=f"no C compiler {codegen.CC!r}")
@pytest.mark.parametrize("mount", ["kingpin", "off_axle"])
def test_compiled_plan_is_the_interpreted_plan(cache, window, window_plan, mount):
    """PlannerConfig.codegen changes how the planner computes, not what: the same feasible
    plan (objective and coefficients) as the interpreted solve, for both hitch mounts."""
    from graincart.planners import formation as FM
    from graincart.vehicles import full_scale

    plain = window_plan(mount)
    fast = FM.plan_formation(window, full_scale(mount=mount), config=FM.PlannerConfig(codegen=True))
    assert plain.feasible and fast.feasible, [str(v) for v in fast.violations]
    assert sorted(cache.glob("*.so"))  # it did compile
    a, b = plain.windows[0], fast.windows[0]
    assert b.objective == pytest.approx(a.objective, rel=1e-9)
    np.testing.assert_allclose(b.coeffs, a.coeffs, rtol=1e-6, atol=1e-9)
