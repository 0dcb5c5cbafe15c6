"""pressure_feasibility on the mirror halves (passivity_cert/checks/feasibility_mirror.py)
against the whole-Jacobian route at 10 x 10 and 12 x 12: the same verdict, enclosures that
intersect segment by segment (both contain the true path), the halves refused for a set that
is not mirror symmetric, and the antisymmetric test stopping the walk at the symmetry-breaking
bifurcation the determinant of J_A shows."""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path

import numpy as np
import pytest

from passivity_cert.checks import (
    feasibility,
    feasibility_enclosure,
    feasibility_equilibrium,
    feasibility_mirror,
)
from passivity_cert.checks.feasibility_equilibrium import equilibrium_data, float_jacobian
from passivity_cert.checks.feasibility_mirror import MirrorHalves, mirror_halves
from passivity_cert.results import Status

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from fault_cases import fault_parameters


@functools.cache
def _params(nx: int):
    return fault_parameters(nx, nx)


@functools.cache
def _routes(nx: int):
    """(dense segments, mirror segments, dense check, mirror check) on the paper's fault."""
    p = _params(nx)
    data = equilibrium_data(p)
    halves = mirror_halves(p)
    assert isinstance(halves, MirrorHalves)
    dense = feasibility.prove_path(data, feasibility.PATH_POINTS)
    mirror = feasibility.prove_path(data, feasibility.PATH_POINTS, halves)
    return (dense, mirror, feasibility.path_check(data, feasibility.PATH_POINTS),
            feasibility.path_check(data, feasibility.PATH_POINTS, halves=halves))


def _overlapping(a, b):
    return max(a.s_lo, b.s_lo) < min(a.s_hi, b.s_hi)


@pytest.mark.parametrize("nx", [10, 12])
def test_mirror_route_agrees_with_the_dense_route(nx):
    """Same status (not proved, near the same r: 1 %), the same smallest stress to 1e-7,
    and on every pair of overlapping segments the stress and well-pressure enclosures of the
    two routes intersect for every element and well (a wrong lift, partner or sign breaks
    it: both must contain the true values)."""
    dense, mirror, c_dense, c_mirror = _routes(nx)
    assert c_dense.status == c_mirror.status == Status.FAIL
    assert dense.failure["status"] == mirror.failure["status"] == "not proved"
    r_dense = c_dense.values["path_to_reference_slip_m"]
    r_mirror = c_mirror.values["path_to_reference_slip_m"]
    assert r_mirror == pytest.approx(r_dense, rel=1e-2)
    assert c_mirror.values["min_effective_stress_Pa"] == pytest.approx(
        c_dense.values["min_effective_stress_Pa"], rel=1e-7)
    assert c_mirror.values["at_element"] == c_dense.values["at_element"]
    pairs = 0
    for a in dense.segments:
        for b in mirror.segments:
            if not _overlapping(a, b):
                continue
            pairs += 1
            assert np.all(np.maximum(a.stress_lo, b.stress_lo)
                          <= np.minimum(a.stress_hi, b.stress_hi))
            assert np.all(np.maximum(a.well_lo, b.well_lo) <= np.minimum(a.well_hi, b.well_hi))
    assert pairs >= len(mirror.segments)
    assert "symmetric half of the along-strike mirror" in c_mirror.method


def _antisymmetric_sign_change(nx: int) -> float:
    """The first r (floating point, along the quasi-static path) where det J_A changes sign:
    a symmetry-breaking bifurcation of the symmetric branch."""
    p = _params(nx)
    halves = mirror_halves(p)
    path = feasibility.quasi_static_path(p, 801)
    sign = None
    for k, r in enumerate(path.reference):
        z = np.concatenate([path.slip[k][halves.elements], path.pressure[k][halves.wells]])
        s = np.linalg.slogdet(float_jacobian(halves.symmetric, z,
                                             halves.antisymmetric).dense())[0]
        if sign is not None and s != sign:
            return float(r)
        sign = s
    raise AssertionError("no sign change of det J_A")


def test_the_walk_stops_before_the_symmetry_breaking_bifurcation(monkeypatch):
    """At 10 x 10 det J_A changes sign at r ~ 5.04 mm: the mirror route must not prove the
    path past it (the dense route stops there too); without the antisymmetric test the
    symmetric half alone would."""
    r_star = _antisymmetric_sign_change(10)
    _, mirror, _, c_mirror = _routes(10)
    assert "antisymmetric half" in mirror.failure["what"]
    assert c_mirror.values["path_to_reference_slip_m"] <= r_star
    monkeypatch.setattr(feasibility_mirror.AntisymmetricTest, "__call__", lambda self, t: None)
    p = _params(10)
    blind = feasibility.prove_path(equilibrium_data(p), feasibility.PATH_POINTS,
                                   mirror_halves(p))
    assert blind.segments[-1].r_hi > r_star


def test_halves_rounding_is_bounded():
    """K_S = fl(K_rr + K_rp) is within HALF_ROUNDING |K_S| of the exact sum, which differs
    from it (the radius is needed), and the halves carry that radius."""
    from fractions import Fraction

    p = _params(10)
    halves = mirror_halves(p)
    k = np.asarray(p.stiffness)
    rows, partners = halves.elements, halves.partners
    k_s = halves.symmetric.stiffness
    worst, rounded = Fraction(0), 0
    for i in range(0, rows.size, 7):
        for j in range(rows.size):
            exact = Fraction(k[rows[i], rows[j]]) + Fraction(k[rows[i], partners[j]])
            gap = abs(exact - Fraction(k_s[i, j]))
            rounded += gap > 0
            if k_s[i, j]:
                worst = max(worst, gap / abs(Fraction(k_s[i, j])))
    assert rounded > 0
    assert worst <= Fraction(feasibility_mirror.HALF_ROUNDING)
    assert halves.symmetric.stiffness_rel_rad == feasibility_mirror.HALF_ROUNDING


def _with(p, **changes):
    return dataclasses.replace(p, **changes)


def test_sets_without_the_symmetry_are_refused():
    """An element whose sigma' differs from its partner's, K^or perturbed off the mirror, a
    well not paired, or no element centres: no halves (a reason), and the check then takes
    the whole-Jacobian route."""
    p = _params(10)
    sigma = np.array(np.broadcast_to(p.normal_stress, (p.n,)))
    sigma[3] *= 1.0 + 1e-15
    assert "differ between mirror partners" in mirror_halves(_with(p, normal_stress=sigma))
    k = np.array(p.stiffness)
    k[0, 5] = k[5, 0] = np.nextafter(k[0, 5], np.inf)
    assert "commute" in mirror_halves(_with(p, stiffness=k))
    cp = np.array(p.relation_matrix)
    cp[np.flatnonzero(cp[:, 0])[0], 0] *= 0.5
    assert "mirror pairs" in mirror_halves(_with(p, relation_matrix=cp))
    assert "no along-strike mirror" in mirror_halves(_with(p, element_x=None))


def test_check_uses_the_halves_from_mirror_size(monkeypatch):
    """check_pressure_feasibility takes the halves at n >= MIRROR_SIZE on a symmetric set."""
    p = _params(10)
    seen = []
    real = feasibility.path_check

    def spy(data, points, over=None, halves=None):
        seen.append(halves)
        return real(data, 3, over, halves)

    monkeypatch.setattr(feasibility, "path_check", spy)
    monkeypatch.setattr(feasibility, "MIRROR_SIZE", 100)
    feasibility.check_pressure_feasibility(p)
    monkeypatch.setattr(feasibility, "MIRROR_SIZE", 101)
    feasibility.check_pressure_feasibility(p)
    assert isinstance(seen[0], MirrorHalves) and seen[1] is None


@pytest.mark.parametrize("nx", [10, 12])
def test_halves_block_diagonalise_the_jacobian(nx):
    """At a symmetric point the whole Jacobian J, split into the (R, P R) blocks of elements
    and wells, has J[R, R] = J[PR, PR], J[R, PR] = J[PR, R], and J[R, R] +- J[R, PR] are the
    halves' J_S and J_A (to one rounding of K_rr +- K_rp)."""
    p = _params(nx)
    halves = mirror_halves(p)
    rng = np.random.default_rng(nx)
    z_half = np.concatenate([0.01 * rng.random(halves.symmetric.n),
                             1e5 * rng.standard_normal(halves.symmetric.q)])
    n = p.n
    z = np.empty(n + p.q)
    z[halves.elements], z[halves.partners] = z_half[:n // 2], z_half[:n // 2]
    z[n + halves.wells], z[n + halves.well_partners] = z_half[n // 2:], z_half[n // 2:]
    jac = feasibility._residual(feasibility._equilibrium(p), z, 0.0)[1]
    rep = np.concatenate([halves.elements, n + halves.wells])
    par = np.concatenate([halves.partners, n + halves.well_partners])
    j_rr, j_rp = jac[np.ix_(rep, rep)], jac[np.ix_(rep, par)]
    # row scales: forces (K^or) in the element rows, C_t's in the well rows
    scale = np.where(np.arange(rep.size) < n // 2, np.max(np.abs(jac[:n])),
                     np.max(np.abs(jac[n:])))[:, None]
    assert np.all(np.abs(jac[np.ix_(par, par)] - j_rr) <= 1e-14 * scale)
    assert np.all(np.abs(jac[np.ix_(par, rep)] - j_rp) <= 1e-14 * scale)
    for other, sign in ((None, 1.0), (halves.antisymmetric, -1.0)):
        half = float_jacobian(halves.symmetric, z_half, other).dense()
        # the well rows: the half's own left inverse of C_p,S or C_p,A against C_t's blocks
        assert np.all(np.abs(half - (j_rr + sign * j_rp)) <= 1e-12 * scale)


def test_half_residual_carries_the_stiffness_radius():
    """The symmetric half's residual enclosure is at least HALF_ROUNDING |K_S| |x| wide in
    the element rows (the exact K_rr + K_rp is not the float K_S)."""
    halves = mirror_halves(_params(10))
    data = halves.symmetric
    rng = np.random.default_rng(3)
    z = np.concatenate([0.01 * rng.random(data.n), 1e5 * rng.standard_normal(data.q)])
    r = feasibility_enclosure.reference_slip(data, 0.1)
    _, rad = feasibility_equilibrium.residual(data, z, r)
    _, rad_exact_k = feasibility_equilibrium.residual(
        dataclasses.replace(data, stiffness_rel_rad=0.0), z, r)
    need = feasibility_mirror.HALF_ROUNDING * (data.abs_stiffness @ np.abs(z[:data.n]))
    assert np.all(rad[:data.n] - rad_exact_k[:data.n] >= 0.99 * need)


def test_per_element_law_is_restricted_to_the_representatives():
    """A law with one d_c per element (by depth: mirror symmetric) splits, its half holding
    the representatives' values; one that differs across the mirror does not."""
    p = _params(10)
    depth_row = np.arange(p.n) // 10
    d_c = 0.1 + 0.01 * depth_row
    law = dataclasses.replace(p.friction, d_c=d_c)
    halves = mirror_halves(_with(p, friction=law))
    assert isinstance(halves, MirrorHalves)
    assert np.array_equal(halves.symmetric.guide.friction.d_c, d_c[halves.elements])
    assert [float(prm["d_c"].mid()) for prm in halves.symmetric.prm] == list(
        d_c[halves.elements])
    d_c = d_c.copy()
    d_c[0] *= 1.5
    assert "friction law" in mirror_halves(_with(p, friction=dataclasses.replace(law, d_c=d_c)))


class _Bound:
    """An iteration matrix's |M| w bound given by a nonnegative matrix (rounds counted)."""

    def __init__(self, matrix):
        self.matrix, self.rounds = np.asarray(matrix, dtype=float), 0

    def abs_times(self, w):
        self.rounds += 1
        return self.matrix @ w


@pytest.mark.parametrize("seed", range(4))
def test_antisymmetric_search_proves_only_spectral_radius_below_one(seed):
    """The search for w with |M| w < w succeeds for rho(|M|) = 0.9 and never for 1 or 1.05
    (no such w exists); where |M| w >= w everywhere it gives up after that round."""
    rng = np.random.default_rng(seed)
    test = object.__new__(feasibility_mirror.AntisymmetricTest)
    test.floor = np.full(6, 1e-6)
    base = rng.random((6, 6))
    base /= np.max(np.abs(np.linalg.eigvals(base)))
    assert test._contracts(_Bound(0.9 * base))
    for rho in (1.0, 1.05):
        assert not test._contracts(_Bound(rho * base))
    growth = _Bound(np.eye(6) + base)
    assert not test._contracts(growth) and growth.rounds == 1
