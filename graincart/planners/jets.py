"""Derivative jets: a value and its derivatives along one parameter, with exact arithmetic.

A *scalar jet* is a list ``[f, f', f'', ...]`` of equally shaped arrays; a *planar jet* is a
pair ``(X, Y)`` of scalar jets. Products, quotients and square roots follow the Leibniz
rule, so every derivative is exact to rounding. The entries may be numpy arrays or CasADi
SX/MX/DM column vectors: the same code builds the numeric flatness maps and the symbolic
constraints of the formation optimiser. The result of an operation has the order of its
lowest-order operand.
"""

from __future__ import annotations

from math import comb, perm

import numpy as np

try:  # CasADi is a core dependency; imported here only to dispatch elementary functions.
    import casadi as ca
except ImportError:  # pragma: no cover - casadi is required by pyproject
    ca = None

Jet = list
PlanarJet = tuple


def is_symbolic(x) -> bool:
    """True for CasADi symbolic/numeric matrices, False for numpy arrays and floats."""
    return ca is not None and isinstance(x, ca.SX | ca.MX | ca.DM)


def sqrt(x):
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def atan(x):
    return ca.atan(x) if is_symbolic(x) else np.arctan(x)


def atan2(y, x):
    return ca.atan2(y, x) if is_symbolic(y) or is_symbolic(x) else np.arctan2(y, x)


def sin(x):
    return ca.sin(x) if is_symbolic(x) else np.sin(x)


def cos(x):
    return ca.cos(x) if is_symbolic(x) else np.cos(x)


def order(*jets) -> int:
    """Highest derivative order available in all of ``jets``."""
    return min(len(j) for j in jets) - 1


def add(a: Jet, b: Jet) -> Jet:
    return [ai + bi for ai, bi in zip(a, b, strict=False)]


def sub(a: Jet, b: Jet) -> Jet:
    return [ai - bi for ai, bi in zip(a, b, strict=False)]


def scale(a: Jet, k) -> Jet:
    """Jet times a constant (or a parameter-free array)."""
    return [k * ai for ai in a]


def _times(k: int, x):
    """``k * x`` for a binomial coefficient ``k``, without the product when k == 1 (the
    Leibniz sums below round exactly as ``sum(comb(k, j) * a[j] * b[k - j])``)."""
    return x if k == 1 else k * x


def mul(a: Jet, b: Jet) -> Jet:
    n = order(a, b)
    out: Jet = []
    for k in range(n + 1):
        acc = a[0] * b[k]
        for j in range(1, k + 1):
            acc = acc + _times(comb(k, j), a[j]) * b[k - j]
        out.append(acc)
    return out


def div(a: Jet, b: Jet) -> Jet:
    """a / b; b[0] must not vanish."""
    n = order(a, b)
    c: Jet = []
    for k in range(n + 1):
        acc = a[k]
        for j in range(1, k + 1):
            acc = acc - _times(comb(k, j), b[j]) * c[k - j]
        c.append(acc / b[0])
    return c


def jsqrt(a: Jet) -> Jet:
    """sqrt(a); a[0] must be positive."""
    s: Jet = [sqrt(a[0])]
    twice = 2.0 * s[0]
    for k in range(1, len(a)):
        acc = a[k]
        for j in range(1, k):
            acc = acc - _times(comb(k, j), s[j]) * s[k - j]
        s.append(acc / twice)
    return s


def jatan(a: Jet) -> Jet:
    """atan(a): (atan a)' = a' / (1 + a^2)."""
    one_plus_sq = mul(a, a)
    one_plus_sq[0] = one_plus_sq[0] + 1.0
    return [atan(a[0]), *div(derivative(a), one_plus_sq)]


def derivative(a: Jet) -> Jet:
    """The jet of a'."""
    return a[1:]


def truncate(a: Jet, n: int) -> Jet:
    return a[: n + 1]


# -- planar jets ------------------------------------------------------------------------


def pderivative(p: PlanarJet) -> PlanarJet:
    return (p[0][1:], p[1][1:])


def padd(p: PlanarJet, q: PlanarJet) -> PlanarJet:
    return (add(p[0], q[0]), add(p[1], q[1]))


def pscale(p: PlanarJet, s: Jet) -> PlanarJet:
    """Planar jet times a scalar jet."""
    return (mul(p[0], s), mul(p[1], s))


def dot(p: PlanarJet, q: PlanarJet) -> Jet:
    return add(mul(p[0], q[0]), mul(p[1], q[1]))


def cross(p: PlanarJet, q: PlanarJet) -> Jet:
    """z-component of p x q."""
    return sub(mul(p[0], q[1]), mul(p[1], q[0]))


def normal(e: PlanarJet) -> PlanarJet:
    """e rotated by +90 degrees (to the left)."""
    return ([-x for x in e[1]], e[0])


def unit_tangent(p: PlanarJet) -> PlanarJet:
    """e = p' / |p'| (order of p minus one); |p'| must not vanish (eq. 25)."""
    v = pderivative(p)
    inv_speed = div([1.0] + [0.0] * order(*v), jsqrt(dot(v, v)))
    return pscale(v, inv_speed)


def turn_rate(p: PlanarJet) -> Jet:
    """theta' = (p' x p'') / |p'|^2, the heading's derivative (order of p minus two)."""
    v = pderivative(p)
    return div(cross(v, pderivative(v)), dot(v, v))


def heading(p: PlanarJet):
    """theta = atan2(y', x') (eq. 20), the value only."""
    return atan2(p[1][1], p[0][1])


def offset_point(p: PlanarJet, e: PlanarJet, qx: Jet, qy: Jet) -> PlanarJet:
    """p + qx e + qy n: the point at body-frame offset (qx, qy) from p with heading e."""
    n = normal(e)
    k = order(*p, *e, qx, qy)
    return (
        add(add(truncate(p[0], k), mul(qx, e[0])), mul(qy, n[0])),
        add(add(truncate(p[1], k), mul(qx, e[1])), mul(qy, n[1])),
    )


def constant(value, like, n: int) -> Jet:
    """The jet of a constant ``value`` with ``n`` derivatives, shaped like ``like``."""
    zero = 0.0 * like
    return [zero + value] + [zero] * n


def from_stack(stack) -> PlanarJet:
    """A planar jet from an array of shape (order+1, N, 2) (e.g. Trajectory.derivatives)."""
    stack = np.asarray(stack, dtype=float)
    return ([s[:, 0] for s in stack], [s[:, 1] for s in stack])


def polynomial(coeffs, tau, scale_: float = 1.0, n: int = 4) -> Jet:
    """Jet of sum_k coeffs[k] tau^k with respect to s = tau * scale_ (tau' = 1/scale_).

    ``coeffs`` may be floats or CasADi symbols; ``tau`` a numpy array or a CasADi column.
    """
    if not is_symbolic(tau):
        tau = np.asarray(tau, dtype=float)
    powers = [tau**j for j in range(len(coeffs))]  # each tau ** j once
    out: Jet = []
    for d in range(n + 1):
        acc = 0.0 * tau
        for k in range(d, len(coeffs)):
            falling = float(perm(k, d))  # k! / (k - d)!
            acc = acc + coeffs[k] * (falling * powers[k - d])
        out.append(acc / scale_**d)
    return out
