"""A2, A3, A6 and C_t: rigorous PD verdicts, exact rank, witnesses."""

import dataclasses
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from passivity_cert import load_parameters
from passivity_cert.checks.structural import (
    check_ct_left_inverse,
    check_diffusion_pd,
    check_mass_spd,
    check_relation_matrix,
    check_stiffness_pd,
    check_symmetric,
    check_viscosity_pd,
    left_inverse,
)
from passivity_cert.results import Status
from passivity_cert.testing import strategies as pst

DATA = Path(__file__).parent / "data"
VALID = load_parameters(DATA / "valid_two_block.toml")
# no deadline or generation-time health check: timing varies on a loaded 2-core machine
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_valid_two_block_numbers():
    m = check_mass_spd(VALID)
    lam = np.linalg.eigvalsh(VALID.mass)[0]
    assert m.passed and lam * (1 - 1e-5) < m.margin.absolute < lam
    k = check_stiffness_pd(VALID)
    gen = scipy.linalg.eigh(VALID.stiffness, VALID.mass, eigvals_only=True)[0]
    assert k.passed and 0.99 * gen < k.values["reduced_lambda_min_lower_bound"] < gen
    assert check_viscosity_pd(VALID).passed and check_diffusion_pd(VALID).passed


@SETTINGS
@given(data=st.data(), n=st.integers(1, 6), cond=st.floats(1.0, 1e8))
def test_certified_lower_bounds_are_lower_bounds(data, n, cond):
    mass = data.draw(pst.spd_matrices(n, max_condition=10.0, scale=1e3))
    stiffness = data.draw(pst.spd_matrices(n, max_condition=cond, scale=1e6))
    p = dataclasses.replace(VALID, mass=mass, stiffness=stiffness)
    check = check_stiffness_pd(p)
    assert check.passed
    assert check.margin.absolute <= np.linalg.eigvalsh(stiffness)[0] * (1 + 1e-12)
    gen = scipy.linalg.eigh(stiffness, mass, eigvals_only=True)[0]
    assert check.values["reduced_lambda_min_lower_bound"] <= gen * (1 + 1e-9)


@pytest.mark.parametrize(("mass_exp", "stiff_exp"), [(-300, -306), (300, 306), (-300, 300),
                                                    (0, -320)])
def test_reduced_bound_at_extreme_scales(mass_exp, stiff_exp):
    """Power-of-two scaling: M^-1 K^or > 0 is proved and bounded even near under/overflow."""
    mass = np.array([[2.0, 0.5], [0.5, 1.0]]) * 10.0**mass_exp
    stiffness = np.array([[3.0, -1.0], [-1.0, 2.0]]) * 10.0**stiff_exp
    check = check_stiffness_pd(dataclasses.replace(VALID, mass=mass, stiffness=stiffness))
    gen = scipy.linalg.eigh([[3.0, -1.0], [-1.0, 2.0]], [[2.0, 0.5], [0.5, 1.0]],
                            eigvals_only=True)[0]
    bound = check.values["reduced_lambda_min_lower_bound"]
    assert check.passed and 0 <= bound
    if stiff_exp - mass_exp > 308:                      # true bound ~1e600: the largest float
        assert bound == sys.float_info.max
    else:
        true = gen * 10.0 ** (stiff_exp - mass_exp)
        assert 0.99 * true < bound <= true * (1 + 1e-9)


@SETTINGS
@given(data=st.data(), n=st.integers(2, 6), m=st.floats(1e-3, 1e3), cond=st.floats(1.0, 1e6))
def test_scalar_mass_reduced_bound_from_the_proved_bound(data, n, m, cond):
    """M = m I: c is the largest float with c m <= the proved lambda_min(K^or) bound (exact
    rationals), no second test; a diagonal mass that is not scalar takes that test."""
    stiffness = data.draw(pst.spd_matrices(n, max_condition=cond, scale=1e6))
    check = check_stiffness_pd(dataclasses.replace(VALID, mass=m * np.eye(n),
                                                   stiffness=stiffness))
    lower = check.values["lambda_min_lower_bound"]
    c = check.values["reduced_lambda_min_lower_bound"]
    assert check.passed and "M = m I" in check.method
    up = Fraction(np.nextafter(c, np.inf))
    assert Fraction(c) * Fraction(m) <= Fraction(lower) < up * Fraction(m)
    assert check.values["reduced_lambda_min_estimate"] == check.values["lambda_min_estimate"] / m
    mass = np.diag(np.linspace(m, 2 * m, n))
    other = check_stiffness_pd(dataclasses.replace(VALID, mass=mass, stiffness=stiffness))
    assert other.passed and "by the same test" in other.method


@pytest.mark.parametrize(("m", "expected"), [(1e-300, sys.float_info.max), (1e300, None)])
def test_scalar_mass_reduced_bound_out_of_range(m, expected):
    """lower / m overflows: the largest float; underflows: a subnormal or 0, still <= lower/m."""
    stiffness = np.array([[3.0, -1.0], [-1.0, 2.0]]) * 1e10
    check = check_stiffness_pd(dataclasses.replace(VALID, mass=m * np.eye(2),
                                                   stiffness=stiffness))
    c = check.values["reduced_lambda_min_lower_bound"]
    assert check.passed and 0 <= c
    if expected is not None:
        assert c == expected
    else:
        assert Fraction(c) * Fraction(m) <= Fraction(check.values["lambda_min_lower_bound"])


def test_singular_integer_matrix_is_never_accepted():
    """[[1, 1], [1, 1]] is exactly singular: lambda_min = 0, not > 0."""
    p = dataclasses.replace(VALID, stiffness=np.array([[1.0, 1.0], [1.0, 1.0]]))
    check = check_stiffness_pd(p)
    assert check.status is Status.FAIL
    assert check.witness is not None and check.witness["rayleigh_quotient"] == pytest.approx(0.0)


def test_nearly_singular_but_definite_and_tiny_negative():
    eps = 2.0**-40
    pos = np.array([[1.0, 1.0 - eps], [1.0 - eps, 1.0]])     # lambda_min = eps > 0 exactly
    neg = np.array([[1.0, 1.0 + eps], [1.0 + eps, 1.0]])     # lambda_min = -eps
    assert check_diffusion_pd(dataclasses.replace(VALID, diffusion=neg)).status is Status.FAIL
    ok = check_diffusion_pd(dataclasses.replace(VALID, diffusion=pos))
    assert ok.passed and 0 < ok.margin.absolute <= eps      # Rump's c ~ 1e-15 << eps


def test_indefinite_mass_has_eigenvector_witness():
    p = dataclasses.replace(VALID, mass=np.array([[1.0, 2.0], [2.0, 1.0]]))
    check = check_mass_spd(p)
    assert check.status is Status.FAIL and check.margin.absolute == pytest.approx(-1.0)
    v = np.asarray(check.witness["eigenvector"])
    assert v @ p.mass @ v < 0 and check.witness["disproved"]


def test_asymmetric_mass_fails_symmetry_with_entry():
    mass = np.array([[2000.0, 500.0], [500.001, 1000.0]])
    check = check_mass_spd(dataclasses.replace(VALID, mass=mass))
    assert check.status is Status.FAIL and check.witness["entry"] in ([0, 1], [1, 0])


@pytest.mark.parametrize("scale", [1e-13, 1e-9])
def test_symmetry_tolerance(scale):
    a = np.array([[3.0, 1.0], [1.0 + scale, 2.0]])
    check = check_symmetric("A3_stiffness_symmetric", a, "K^or")
    expected = bool(scale / np.sqrt(6.0) <= 1e-12)    # per pair: relative to sqrt(a_00 a_11)
    assert check.passed is expected
    assert check.values["relative_asymmetry"] == pytest.approx(scale / np.sqrt(6.0), rel=1e-3)


def test_small_entries_cannot_hide_behind_a_large_one():
    """The issue's M: the asymmetry 0.999 is 1e-12 of max|M| but 1e-6 of sqrt(M_00 M_11)."""
    p = dataclasses.replace(VALID, mass=np.array([[1e12, 0.0], [0.999, 1.0]]))
    check = check_mass_spd(p)
    assert check.status is Status.FAIL and check.witness["entry"] in ([0, 1], [1, 0])
    assert check.values["relative_asymmetry"] == pytest.approx(0.999e-6)


def exact_symmetric_within_tolerance(a):
    """Oracle: every pair |a_ij - a_ji| <= 1e-12 sqrt(|a_ii a_jj|), squared, in rationals."""
    tol = Fraction(1e-12)
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            d = Fraction(float(a[i, j])) - Fraction(float(a[j, i]))
            sq = abs(Fraction(float(a[i, i])) * Fraction(float(a[j, j])))
            own = max(abs(Fraction(float(a[i, j]))), abs(Fraction(float(a[j, i]))))
            if (d * d > tol * tol * sq) if sq else (abs(d) > tol * own):
                return False
    return True


@pytest.mark.parametrize(("diag", "ulps"), [((1.0, 1.0), 0), ((1.0, 1.0), 1), ((2.0, 3.0), -1),
                                            ((2.0, 3.0), 0), ((2.0, 3.0), 1), ((0.0, 5.0), 0)])
def test_symmetry_at_the_tolerance_is_decided_exactly(diag, ulps):
    """|a_01 - a_10| = fl(1e-12 sqrt(a_00 a_11)) +- ulps: the verdict is the exact one."""
    gap = 1e-12 * np.sqrt(diag[0] * diag[1]) if diag[0] else 1e-12
    for _ in range(abs(ulps)):
        gap = float(np.nextafter(gap, np.inf if ulps > 0 else -np.inf))
    a = np.array([[diag[0], 0.0 if diag[0] else 1.0], [gap if diag[0] else 1.0 + gap, diag[1]]])
    check = check_symmetric("A3_diffusion_symmetric", a, "C_h")
    assert check.passed is exact_symmetric_within_tolerance(a)


@SETTINGS
@given(data=st.data(), n=st.integers(2, 4), exponent=st.floats(-14.0, -10.0),
       spread=st.floats(0.0, 12.0))
def test_symmetry_verdict_matches_exact_oracle(data, n, exponent, spread):
    diag = 10.0 ** np.array(data.draw(st.lists(st.floats(-spread, spread), min_size=n,
                                               max_size=n)))
    a = data.draw(pst.spd_matrices(n, max_condition=10.0)) * np.sqrt(np.outer(diag, diag))
    i, j = data.draw(st.sampled_from([(p, q) for p in range(n) for q in range(n) if p != q]))
    a[i, j] += 10.0**exponent * np.sqrt(diag[i] * diag[j]) * data.draw(st.floats(0.5, 2.0))
    check = check_symmetric("A2_mass_spd", a, "M")
    assert check.passed is exact_symmetric_within_tolerance(a)


def test_nonsymmetric_stiffness_pd_uses_symmetric_part():
    k = np.array([[3e6, -2e6], [0.0, 2e6]])                 # sym part PD
    check = check_stiffness_pd(dataclasses.replace(VALID, stiffness=k))
    assert check.passed and "sym(K^or)" in check.detail


@SETTINGS
@given(data=st.data(), n=st.integers(1, 8))
def test_relation_matrices_strategy_passes_a6_and_ct(data, n):
    q = data.draw(st.integers(1, n))
    c = data.draw(pst.relation_matrices(n, q))
    p = dataclasses.replace(VALID, relation_matrix=c)
    assert check_relation_matrix(p).passed
    ct = check_ct_left_inverse(p)
    assert ct.passed and ct.values["residual_bound"] < 1e-12
    np.testing.assert_allclose(left_inverse(c) @ c, np.eye(q), atol=1e-12)


@SETTINGS
@given(c=hnp.arrays(float, (5, 3), elements=st.sampled_from([0.0, 1.0])))
def test_a6_verdict_matches_exact_oracle(c):
    """Oracle: rank by exact integer determinant of the Gram minors (small binary matrices)."""
    p = dataclasses.replace(VALID, relation_matrix=c)
    check = check_relation_matrix(p)
    gram = (c.T @ c).astype(int).tolist()
    det = (gram[0][0] * (gram[1][1] * gram[2][2] - gram[1][2] * gram[2][1])
           - gram[0][1] * (gram[1][0] * gram[2][2] - gram[1][2] * gram[2][0])
           + gram[0][2] * (gram[1][0] * gram[2][1] - gram[1][1] * gram[2][0]))
    expected = det != 0 and bool(np.all(c.any(axis=1)))
    assert check.passed is expected
    if not check.passed and "null_vector" in check.witness:
        v = np.array(check.witness["null_vector"], dtype=np.int64)
        assert np.any(v) and not np.any(c.astype(np.int64) @ v)     # exact integer null vector


def test_a6_witnesses():
    half = dataclasses.replace(VALID, relation_matrix=np.array([[1.0], [0.5]]))
    check = check_relation_matrix(half)
    assert not check.passed and check.witness == {"entry": [1, 0], "value": 0.5}
    zero = dataclasses.replace(VALID, relation_matrix=np.array([[1.0], [0.0]]))
    check = check_relation_matrix(zero)
    assert not check.passed and check.witness["row"] == 1
    dup = dataclasses.replace(VALID, relation_matrix=np.array([[1.0, 1.0], [1.0, 1.0]]))
    check = check_relation_matrix(dup)
    assert not check.passed and check.witness["rank"] == 1
    assert check.witness["null_vector"] in ([-1, 1], [1, -1])
    assert check_ct_left_inverse(dup).status is Status.FAIL


def test_paper_fault_structure():
    p = load_parameters()
    a6 = check_relation_matrix(p)
    assert a6.passed and a6.values["q"] == 4 and a6.values["underactuated"]
    assert a6.margin.absolute == pytest.approx(5.0)     # sqrt(25 elements per well)
    ct = check_ct_left_inverse(p)
    assert ct.passed and ct.values["outer_min_diagonal"] == 1.0
    np.testing.assert_allclose(left_inverse(p.relation_matrix), p.relation_matrix.T / 25.0,
                               rtol=1e-15)
    k = check_stiffness_pd(p)
    assert k.passed and k.values["reduced_lambda_min_lower_bound"] > 0


@SETTINGS
@given(data=st.data(), n=st.integers(1, 6), cond=st.floats(1.0, 1e6),
       scale=st.floats(1e-3, 1e6))
def test_spd_strategy_respects_size_and_condition(data, n, cond, scale):
    a = data.draw(pst.spd_matrices(n, max_condition=cond, scale=scale))
    w = np.linalg.eigvalsh(a)
    assert a.shape == (n, n) and np.array_equal(a, a.T)
    assert w[0] >= scale * (1 - 1e-6) and w[-1] <= scale * cond * (1 + 1e-6)


def test_ct_witness_names_the_entry_that_breaks_lemma1s_use_of_cp_cpt():
    neg = check_ct_left_inverse(dataclasses.replace(VALID, relation_matrix=np.array([[1.0],
                                                                                      [-1.0]])))
    assert neg.status is Status.FAIL and neg.witness["outer_negative_entry"] in ([0, 1], [1, 0])
    half = check_ct_left_inverse(dataclasses.replace(VALID, relation_matrix=np.array([[1.0],
                                                                                       [0.5]])))
    assert half.status is Status.FAIL and half.witness["outer_small_diagonal_entry"] == [1, 1]
    assert half.witness["outer_min_diagonal"] == 0.25


@pytest.mark.parametrize("rows", [2, 256])
def test_unit_scaling_is_exact_or_refused_in_any_row_block(rows, monkeypatch):
    """2^k a with max |2^k a| in [1/2, 1) bit for bit as ldexp's; an entry that the scaling
    would push below the normal range (in the last row block) refuses it: (0, a)."""
    from passivity_cert.checks import structural

    monkeypatch.setattr(structural, "_SCALING_ROWS", rows)
    rng = np.random.default_rng(2)
    a = rng.standard_normal((7, 7)) * 1e300
    k, scaled = structural._unit_scaled(a)
    assert np.array_equal(scaled, np.ldexp(a, k)) and 0.5 <= np.max(np.abs(scaled)) < 1.0
    a[6, 3] = 3e-20                                       # 3e-20 * 2^-997: subnormal
    assert structural._unit_scaled(a)[0] == 0 and structural._unit_scaled(a)[1] is a
