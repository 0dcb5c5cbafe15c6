"""The preconditioner linear in r of pressure_feasibility (passivity_cert/checks/
feasibility_drift.py) against exact arithmetic: Delta's enclosure contains J(z) - J0 - s J'
computed in mpmath at points of a tube, |I - Y(r) J(z)| v and Y(r) g stay within their bounds,
and the walk makes fewer preconditioners with it."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import mpmath
import numpy as np
import pytest
from flint import arb

from passivity_cert.checks import feasibility, feasibility_enclosure
from passivity_cert.checks.feasibility_drift import (
    LinearIteration,
    law_balls,
    linear_iteration,
    residual_enclosure,
    second_derivative,
)
from passivity_cert.checks.feasibility_enclosure import reference_slip
from passivity_cert.checks.feasibility_equilibrium import (
    equilibrium_data,
    float_jacobian,
    interval_jacobian,
    jacobian_terms,
    stress_interval,
)
from passivity_cert.checks.feasibility_linear import Preconditioner, ends, mid_rad, rounded

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from fault_cases import fault_parameters

mpmath.mp.dps = 40


@pytest.fixture(scope="module")
def fault():
    """The paper's fault on 6 x 6 elements: the equilibrium data and float roots at
    s = 0.02, 0.0225 (the preconditioner's point and the centre of the next segment's tube
    of the walk's grid halved, s-length 0.0025)."""
    params = fault_parameters(6, 6)
    data = equilibrium_data(params)
    guide = feasibility._guides(params)
    z0 = guide(np.zeros(data.n + data.q), 0.0, 0.02)
    z1 = guide(z0, 0.02, 0.0225)
    return params, data, z0, z1


def _r(data, s):
    return float(reference_slip(data, s).mid())


def _setup(data, z0, z1, width=1e-3):
    """A preconditioner made at z0 and the tube around z1 (its s-segment [0.02125,
    0.02375]) with the drift's iteration."""
    n, q = data.n, data.q
    unit = np.concatenate([np.zeros(n), np.ones(q)])
    r0, r_c = _r(data, 0.02), _r(data, 0.0225)
    rho = 0.5 * (_r(data, 0.02375) - _r(data, 0.02125))
    pre = Preconditioner(float_jacobian(data, z0), z0)
    drift = feasibility_enclosure.drift_at(data, z0, r0, pre.solve(unit))
    tangent = np.linalg.solve(float_jacobian(data, z1).dense(), unit)
    radius = width * np.abs(tangent) * rho + feasibility_enclosure.floors(data)
    lo, hi = feasibility_enclosure._box_ends(z1, radius + np.abs(tangent) * rho)
    terms = jacobian_terms(data, lo, hi)
    jac = interval_jacobian(terms, data.stiffness, data.abs_stiffness, data.relation,
                            data.ct, data.stiffness_rel_rad)
    tube = feasibility_enclosure.drift_slice(data, drift, z1, tangent, np.zeros_like(tangent),
                                             r_c, rho, radius, terms)
    return (pre, drift, linear_iteration(pre, drift, jac, tube),
            (z1, tangent, r_c, rho, radius), jac)


def _samples(tube, count=6, seed=1):
    """Points (r, z) of the tube: both ends and the centre in r, w at random corners."""
    centre, tangent, r_c, rho, radius = tube
    rng = np.random.default_rng(seed)
    for k in range(count):
        r = r_c + rho * (-1.0, 1.0, 0.0)[k % 3]
        w = radius * rng.choice([-1.0, 1.0], size=radius.size)
        yield r, centre + tangent * (r - r_c) + w


def _exact_terms(params, z, sigma=None):
    """d(z) and a(x) = mu A per element in mpmath (exponential slip weakening), with the
    normal stresses ``sigma`` (mpf per element) instead of the set's when given."""
    n = params.n
    law = params.friction
    cols = law.parameter_columns(n)
    d, a = [], []
    for i in range(n):
        delta = mpmath.mpf(float(params.initial_slip if np.ndim(params.initial_slip) == 0
                                 else params.initial_slip[i])) + mpmath.mpf(float(z[i]))
        dmu, d_c, mu_res = (mpmath.mpf(float(cols[k][i])) for k in ("dmu", "d_c", "mu_res"))
        area = mpmath.mpf(float(np.broadcast_to(params.area, (n,))[i]))
        normal = (mpmath.mpf(float(np.broadcast_to(params.normal_stress, (n,))[i]))
                  if sigma is None else sigma[i])
        stress = normal - mpmath.fsum(
            mpmath.mpf(float(params.relation_matrix[i, k])) * mpmath.mpf(float(z[n + k]))
            for k in range(params.q))
        e = mpmath.exp(-delta / d_c)
        d.append(dmu / d_c * e * area * stress)
        a.append((mu_res - dmu * e) * area)
    return d, a


def _inside(value, mid, rad):
    lo, hi = ends(np.atleast_1d(mid), np.atleast_1d(rad))
    return mpmath.mpf(float(lo[0])) <= value <= mpmath.mpf(float(hi[0]))


def test_delta_enclosure_contains_the_exact_change(fault):
    """Delta = J(z) - J0 - s J' in mpmath at sampled points of a tube three segments past the
    preconditioner lies inside the enclosure (diagonal and the n x q block), and that
    enclosure is second order: far narrower than the plain J(Z) - J0."""
    params, data, z0, z1 = fault
    pre, drift, iteration, tube, _ = _setup(data, z0, z1)
    n, q = data.n, data.q
    dd, db = iteration.constant.dd, iteration.constant.db
    ref = pre.ref
    for r, z in _samples(tube):
        s = mpmath.mpf(r) - mpmath.mpf(drift.r0)
        d, a = _exact_terms(params, z)
        for i in range(n):
            exact = (mpmath.mpf(float(data.stiffness[i, i])) + d[i]
                     - mpmath.mpf(float(pre.ref_diag[i])) - s * mpmath.mpf(float(drift.j[i])))
            assert _inside(exact, dd[0][i], dd[1][i]), (i, exact, dd[0][i], dd[1][i])
            for k in range(q):
                cp = mpmath.mpf(float(data.relation[i, k]))
                exact_b = (-a[i] * cp - mpmath.mpf(float(ref.b[0][i, k]))
                           + s * mpmath.mpf(float(drift.beta[i])) * cp)
                assert _inside(exact_b, db[0][i, k], db[1][i, k])
    plain = pre.iteration(interval_jacobian(
        jacobian_terms(data, *feasibility_enclosure._box_ends(
            tube[0], tube[4] + np.abs(tube[1]) * tube[3])), data.stiffness,
        data.abs_stiffness, data.relation, data.ct, data.stiffness_rel_rad))
    assert np.max(np.abs(dd[0]) + dd[1]) < 0.2 * np.max(np.abs(plain.dd[0]) + plain.dd[1])


def test_delta_enclosure_covers_a_box_of_parameters(fault):
    """On a box of parameters (every sigma' widened by 1e-4 of itself, so that d(z0) at the
    preconditioner's point has a real width, as on ``check --box``) Delta's diagonal holds
    J(z) - J0 - s J' of the sets at the box's corners."""
    params, data, z0, z1 = fault
    widen = 1e-4
    box = dataclasses.replace(data, stress=tuple(
        arb(float(b.mid()), abs(float(b.mid())) * widen) for b in data.stress))
    pre, drift, iteration, tube, _ = _setup(box, z0, z1)
    dd = iteration.constant.dd
    assert np.max(drift.d0[1] / np.abs(drift.d0[0])) > 0.5 * widen
    rng = np.random.default_rng(3)
    for r, z in _samples(tube, count=3):
        s = mpmath.mpf(r) - mpmath.mpf(drift.r0)
        for corner in (-1.0, 1.0, None):
            signs = rng.choice([-1.0, 1.0], box.n) if corner is None else np.full(box.n, corner)
            sigma = [mpmath.mpf(float(b.mid())) * (1 + sign * mpmath.mpf(widen))
                     for b, sign in zip(data.stress, signs, strict=True)]
            d, _ = _exact_terms(params, z, sigma)
            for i in range(box.n):
                exact = (mpmath.mpf(float(box.stiffness[i, i])) + d[i]
                         - mpmath.mpf(float(pre.ref_diag[i]))
                         - s * mpmath.mpf(float(drift.j[i])))
                assert _inside(exact, dd[0][i], dd[1][i]), (i, corner, exact, dd[0][i])


def _dense_drift(drift, size):
    n = drift.n
    jp = np.zeros((size, size))
    jp[np.arange(n), np.arange(n)] = drift.j
    jp[:n, n:] = -drift.beta[:, None] * drift.relation
    return jp


def test_iteration_bound_holds_at_points_of_the_tube(fault):
    """|I - Y(r) J(z)| v <= the bound and Y(r) g inside its enclosure, with Y(r) = Y0 - s Y0
    J' Y0 and J(z) formed densely at sampled (r, z) of the tube, for random v >= 0 and g.
    On the unknowns' scales w = |t| + floor the linear Y is better than the constant one,
    at the points (measured 0.064 against 0.82) and in the bounds (0.25 against 0.84)."""
    _, data, z0, z1 = fault
    pre, drift, iteration, tube, jac = _setup(data, z0, z1)
    assert isinstance(iteration, LinearIteration)
    size = data.n + data.q
    jp = _dense_drift(drift, size)
    rng = np.random.default_rng(7)
    scale = np.abs(tube[1]) + feasibility_enclosure.floors(data)
    vs = [np.abs(rng.standard_normal(size)) * scale for _ in range(3)] + [scale]
    g = rng.standard_normal(size) * np.abs(tube[1])
    apply_mid, apply_rad = iteration.apply(g)
    worst_linear = worst_constant = 0.0
    for r, z in _samples(tube):
        s = r - drift.r0
        y_r = pre.y - s * pre.y @ jp @ pre.y
        jz = float_jacobian(data, z).dense()
        m = np.eye(size) - y_r @ jz
        for v in vs:
            bound = iteration.abs_times(v)
            assert np.all(np.abs(m) @ v <= bound * (1 + 1e-9)), np.max(np.abs(m) @ v / bound)
        assert np.all(np.abs(y_r @ g - apply_mid) <= apply_rad * (1 + 1e-9) + 1e-300)
        at_r = LinearIteration(iteration.constant, drift, (s, 0.0)).apply(g)
        assert np.all(np.abs(y_r @ g - at_r[0]) <= at_r[1] * (1 + 1e-9) + 1e-300)
        assert np.max(at_r[1]) < 1e-6 * np.max(np.abs(y_r @ g - pre.y @ g))
        w = vs[-1]
        worst_linear = max(worst_linear, float(np.max(np.abs(m) @ w / w)))
        worst_constant = max(worst_constant, float(np.max(
            np.abs(np.eye(size) - pre.y @ jz) @ w / w)))
    assert worst_linear < 0.2 * worst_constant
    constant = pre.iteration(jac)
    assert np.max(iteration.abs_times(scale) / scale) \
        < 0.5 * np.max(constant.abs_times(scale) / scale)


def test_the_walk_makes_fewer_preconditioners_with_the_drift(monkeypatch):
    """On the paper's fault at 8 x 8 with reuse forced: the same verdict and the path to the
    same place as one preconditioner per segment, with fewer fresh preconditioners than
    with a constant Y (the drift dropped)."""
    params = fault_parameters(8, 8)
    fresh = feasibility.check_pressure_feasibility(params)
    monkeypatch.setattr(feasibility_enclosure, "REUSE_SIZE", 0)
    made = []
    real = feasibility_enclosure._Preconditioners.at

    def counted(self, data, centre, r_c):
        made.append(1)
        return real(self, data, centre, r_c)

    monkeypatch.setattr(feasibility_enclosure._Preconditioners, "at", counted)
    linear = feasibility.check_pressure_feasibility(params)
    with_drift = len(made)
    made.clear()

    def constant(self, data, centre, r_c):
        pre = counted(self, data, centre, r_c)
        self.drift = None
        return pre

    monkeypatch.setattr(feasibility_enclosure._Preconditioners, "at", constant)
    flat = feasibility.check_pressure_feasibility(params)
    assert linear.status == fresh.status == flat.status
    for check in (linear, flat):
        assert abs(check.values["path_to_reference_slip_m"]
                   - fresh.values["path_to_reference_slip_m"]) \
            <= 1e-3 * fresh.values["path_to_reference_slip_m"]
    assert with_drift < len(made), (with_drift, len(made))


def _exact_residual(params, data, z, r):
    """F(z, r) in mpmath: K x + mu(delta_0 + x) A (sigma' - C_p p) - mu(delta_0) A sigma' and
    C_t x - r, C_t = (C_p^T C_p)^-1 C_p^T exactly."""
    n, q = params.n, params.q
    zs = [mpmath.mpf(float(v)) for v in z]
    cp = mpmath.matrix([[mpmath.mpf(float(v)) for v in row] for row in params.relation_matrix])
    ct = (cp.T * cp) ** -1 * cp.T
    zero = np.zeros(n + q)
    _, a = _exact_terms(params, z)
    _, a0 = _exact_terms(params, zero)
    sig = np.broadcast_to(params.normal_stress, (n,))
    top = []
    for i in range(n):
        kx = mpmath.fsum(mpmath.mpf(float(data.stiffness[i, j])) * zs[j] for j in range(n))
        stress = mpmath.mpf(float(sig[i])) - mpmath.fsum(cp[i, k] * zs[n + k] for k in range(q))
        top.append(kx + a[i] * stress - a0[i] * mpmath.mpf(float(sig[i])))
    bottom = [mpmath.fsum(ct[k, j] * zs[j] for j in range(n)) - mpmath.mpf(r) for k in range(q)]
    return top + bottom


def test_the_quadratic_predictors_residual_is_enclosed_and_third_order(fault):
    """G(0, r) = F(c + t d + a d^2, r_c + d) in mpmath at d = -rho, 0, rho/2, rho lies inside the
    enclosure of the Krawczyk test, and on the fault's slips that enclosure is far tighter
    than the linear predictor's mean-value one (measured 20x)."""
    params, data, _, z1 = fault
    n, q = data.n, data.q
    unit = np.concatenate([np.zeros(n), np.ones(q)])
    r_c = _r(data, 0.0225)
    rho = 0.5 * (_r(data, 0.02375) - _r(data, 0.02125))
    pre = Preconditioner(float_jacobian(data, z1), z1)
    tangent = pre.solve(unit)
    curve, moving = feasibility_enclosure._curve(data, pre, z1, tangent)
    radius = feasibility_enclosure.floors(data)
    lo, hi = feasibility_enclosure._box_ends(
        z1, radius + feasibility_enclosure._spread(tangent, curve, rho))
    terms = jacobian_terms(data, lo, hi)
    jac = interval_jacobian(terms, data.stiffness, data.abs_stiffness, data.relation, data.ct,
                            data.stiffness_rel_rad)
    jt_mid, jt_rad = jac.times(tangent)
    moving_box = jt_mid - unit
    a1, g1, smooth = law_balls(data.law.name, data.prm, data.delta0, data.area_mid_rad,
                               lo[:n], hi[:n])
    stress = stress_interval(data, *mid_rad(lo[n:], hi[n:]))
    velocity = (tangent, 2.0 * np.abs(curve) * rho * (1 + 1e-12))
    f = feasibility_enclosure.residual(data, z1, feasibility_enclosure.point(r_c))
    g_mid, g_rad = residual_enclosure(
        f, moving, (moving_box, rounded(moving_box, jt_rad)), jac.times(curve),
        second_derivative(g1, a1, smooth, stress, data.relation, velocity, q), rho)
    for frac in (-1.0, 0.0, 0.5, 1.0):
        d = frac * rho
        exact = _exact_residual(params, data, z1 + tangent * d + curve * d * d, r_c + d)
        for i, value in enumerate(exact):
            assert _inside(value, g_mid[i], g_rad[i]), (frac, i, value, g_mid[i], g_rad[i])
    first = rounded(f[0], f[1] + (np.abs(moving_box) + jt_rad) * rho)
    assert np.max(g_rad[:n]) < 0.1 * np.max(first[:n])
