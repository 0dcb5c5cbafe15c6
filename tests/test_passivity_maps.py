"""Passivity maps of the three design steps on the true friction, and the Lemma-1 check.

Step 1 (Lemma 1) holds under (cond1) and its bound is tight (hypothesis finds a violating state
as soon as lambda_delta is below it).  Steps 2 and 3 hold only under extra sign conditions that
the paper's proofs use implicitly; hypothesis finds counterexamples otherwise.
"""

import dataclasses
from pathlib import Path

import flint
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, find, given, settings
from hypothesis import strategies as st
from hypothesis.errors import NoSuchExample
from hypothesis.extra import numpy as hnp

from passivity_cert import load_parameters, parameters_from_dict
from passivity_cert.checks.passivity_maps import (
    actuator_dissipation_slack,
    check_integral_gain,
    check_lemma1_passivity_map,
    friction_term,
    integral_map,
    lemma1_element_margin,
    lemma1_map,
    lemma1_pressure,
    psi_infimum,
)
from passivity_cert.checks.sector import ElementGroup, friction_bounds, mu_area
from passivity_cert.model.friction import Coulomb, LinearSlipWeakening, SlipWeakening
from passivity_cert.results import Status
from passivity_cert.testing import strategies as pst
from passivity_cert.verify.enclosure import box, lower, point, precision

DATA = Path(__file__).parent / "data"
VALID = load_parameters(DATA / "valid_two_block.toml")
# no deadline or generation-time health check: timing varies on a loaded 2-core machine
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# hypothesis.find: the first counterexample is enough (no shrinking, no example database)
FIND = settings(max_examples=5000, deadline=None, database=None, phases=[Phase.generate])


def single_element_state(n, i, x1_i, x3_i):
    x1 = np.zeros(n)
    x3 = np.zeros(n)
    x1[i], x3[i] = x1_i, x3_i
    return x1, x3


def map_scale(params, x1, x3):
    """Sum of the magnitudes of the terms of e2^T y2 (for a rounding tolerance)."""
    p = lemma1_pressure(params, x1, x3)
    force = np.abs(friction_term(params, x1, x3, p)) + 2 * params.equilibrium_friction
    return float(np.sum(np.abs(x3) * (force + params.storage_weight * x1))) + 1e-300


def with_gain_factor(params, factor):
    b = friction_bounds(params)
    return dataclasses.replace(params, lambda_delta=factor * (b.l_delta + params.storage_weight)
                               / b.mu_min)


@st.composite
def tight_systems(draw):
    """Linear slip weakening with mu_d = mu_min: (cond1) is tight at x1 -> D_c (one well/row)."""
    law = draw(pst.friction_laws(kinds=("linear_slip_weakening",)))
    return parameters_from_dict(draw(pst.parameter_dicts(law=law, overlapping=False)))


@SETTINGS
@given(params=tight_systems(), eps=st.floats(1e-6, 0.5))
def test_gain_just_below_cond1_is_caught_with_a_verified_witness(params, eps):
    """The test with teeth: lambda_delta = (1 - eps) x bound must fail, with a real state."""
    below = with_gain_factor(params, 1.0 - eps)
    law = params.friction
    # the violation eps lambda_delta mu_min D_c must be resolvable next to the friction mu_s sigma'
    assume(eps * below.lambda_delta * np.min(law.mu_d) * np.min(law.d_c)
           > 1e-9 * np.max(law.mu_s * params.normal_stress))
    check = check_lemma1_passivity_map(below)
    assert check.status is Status.FAIL
    w = check.witness
    x1, x3 = single_element_state(params.n, w["element"], w["x1"], w["x3"])
    value = lemma1_map(below, x1, x3)
    assert w["violated"] and value < 0 and value == pytest.approx(w["e2_y2"])
    assert w["x1"] >= 0 and w["x3"] > 0


@SETTINGS
@given(params=tight_systems(), eps=st.floats(1e-6, 0.5))
def test_gain_just_above_cond1_passes(params, eps):
    check = check_lemma1_passivity_map(with_gain_factor(params, 1.0 + eps))
    assert check.passed and check.margin.absolute > 0 and check.witness is None


def test_hypothesis_itself_finds_the_violating_state_below_the_bound():
    """No search of ours: hypothesis draws states of a one-element system until e2^T y2 < 0."""
    raw = {
        "plant": {"mass": [[1e3]], "stiffness": [[1e6]], "viscosity": [[1e5]]},
        "friction": {"law": "linear_slip_weakening", "mu_s": 0.6, "mu_d": 0.5, "d_c": 0.1,
                     "normal_stress": 1e6},
        "actuation": {"relation_matrix": [[1.0]], "diffusion": [[1e-6]]},
        "control": {"lambda_delta": 1.0, "lambda_v": 1.0, "lambda_xi": 1.0},
        "reference": {"d_max": 0.5, "t_op": 1e6},
        "observer": {"output": [[1.0]], "epsilon": 0.1},
    }
    bound = (1e6 + 1.0) / 0.5                      # (l_delta + w) / mu_min
    below = with_gain_factor(parameters_from_dict(raw), 0.95)
    assert below.lambda_delta == pytest.approx(0.95 * bound)
    # (beyond rounding: at x1 ~ 1e-19 the lambda_delta x1 term is lost next to sigma')
    x1, x3 = find(pst.states(1, max_slip=0.3, max_rate=1e-3),
                  lambda s: bool(lemma1_map(below, *s) < -1e-9 * map_scale(below, *s)),
                  settings=FIND)
    # the violating slips lie in (x*, 0.105): mu(x*) lambda_delta = l_delta + w, past D_c the
    # chord 1e5/x1 still exceeds 0.5 lambda_delta - w
    assert 0.0737 < x1[0] < 0.1053 and x3[0] > 0
    above = with_gain_factor(parameters_from_dict(raw), 1.01)
    with pytest.raises(NoSuchExample):
        find(pst.states(1, max_slip=0.3, max_rate=1e-3),
             lambda s: bool(lemma1_map(above, *s) < -1e-9 * map_scale(above, *s)),
             settings=settings(max_examples=500, deadline=None, database=None))


@SETTINGS
@given(params=pst.parameter_sets(cond1=True), data=st.data())
def test_step1_passive_on_random_systems_satisfying_cond1(params, data):
    x1, x3 = data.draw(pst.states(params.n, max_slip=2.0))
    value = lemma1_map(params, x1, x3)
    assert value >= -1e-9 * map_scale(params, x1, x3)
    assert check_lemma1_passivity_map(params).passed


@SETTINGS
@given(params=pst.parameter_sets(cond1=True), x1_i=st.floats(1e-6, 2.0),
       s=st.floats(1e-6, 1.0), data=st.data())
def test_single_element_identity_behind_the_reduction(params, x1_i, s, data):
    """e2^T y2 = s x1 psi_i(x1) + s^2 c_ii lambda_v mu A for one forward-moving element."""
    i = data.draw(st.integers(0, params.n - 1))
    x1, x3 = single_element_state(params.n, i, x1_i, s)
    psi = lemma1_element_margin(params, np.full(params.n, x1_i))[i]
    c_ii = np.sum(params.relation_matrix[i] ** 2)
    expected = s * x1_i * psi + s**2 * c_ii * params.lambda_v * mu_area(params, x1_i)[i]
    assert lemma1_map(params, x1, x3) == pytest.approx(expected, rel=1e-7,
                                                       abs=1e-9 * map_scale(params, x1, x3))


@SETTINGS
@given(params=pst.parameter_sets(cond1=False, n=2), data=st.data())
def test_check_is_at_least_as_strong_as_brute_force(params, data):
    """Oracle: single-element states on a grid, through the full map; any negative => FAIL."""
    grid = np.linspace(0.0, 4.0, 401)[1:]
    worst = min(lemma1_map(params, *single_element_state(2, i, x, 1e-9))
                for i in range(2) for x in grid)
    check = check_lemma1_passivity_map(params)
    if worst < 0:
        assert check.status is Status.FAIL and check.witness["violated"]


def test_static_drop_fails_whatever_the_gain():
    p = load_parameters(DATA / "failing_static_drop.toml")
    for gain in (1e7, 1e12):
        check = check_lemma1_passivity_map(dataclasses.replace(p, lambda_delta=gain))
        assert check.status is Status.FAIL and check.margin.absolute == -np.inf
        assert check.witness["x1"] == 0.0 and check.witness["e2_y2"] < 0


def test_paper_fault_step1_margin_and_si_gain_failure():
    p = load_parameters()
    check = check_lemma1_passivity_map(p)
    assert check.passed and 0.5 < check.margin.relative < 1.0
    weak = check_lemma1_passivity_map(dataclasses.replace(p, lambda_delta=40.0))
    assert weak.status is Status.FAIL and weak.witness["e2_y2"] < 0


# --- step 2 (Theorem 2): the integral output's map xi_e^T C_p^T L(C_p xi_e) ---------------

@SETTINGS
@given(params=pst.parameter_sets(overlapping=False), data=st.data())
def test_step2_nonnegative_when_velocities_share_a_sign(params, data):
    """One well per element and no element moving backward: the paper's inequality holds."""
    x1, x3 = data.draw(pst.states(params.n))
    xi = data.draw(hnp.arrays(float, params.q, elements=st.floats(-1e3, 1e3)))
    value = integral_map(params, x1, np.abs(x3), xi)
    scale = params.lambda_xi * 2.0 * params.n**2 * float(np.sum(xi**2)) + 1e-300
    assert value >= -1e-12 * scale


def test_step2_counterexample_with_opposite_velocities_in_one_well():
    """Theorem 2's proof replaces mu A by mu_min inside an indefinite form: not valid.

    Three elements under one well, friction 1.0 -> 0.05: two weakened elements moving forward,
    one fresh element moving backward make xi^T C_p^T L < 0.
    """
    raw = {
        "plant": {"mass": np.eye(3).tolist(), "stiffness": (2 * np.eye(3)).tolist(),
                  "viscosity": np.eye(3).tolist()},
        "friction": {"law": "slip_weakening", "mu_res": 0.05, "dmu": -0.95, "d_c": 0.01,
                     "normal_stress": 1e6},
        "actuation": {"relation_matrix": [[1.0], [1.0], [1.0]], "diffusion": [[1e-6]]},
        "control": {"lambda_delta": 1e9, "lambda_v": 1.0, "lambda_xi": 1.0},
        "reference": {"d_max": 0.5, "t_op": 1e6},
        "observer": {"output": [[1 / 3, 1 / 3, 1 / 3]], "epsilon": 0.1},
    }
    p = parameters_from_dict(raw)
    x1, x3 = find(pst.states(3, max_slip=1.0),
                  lambda s: bool(integral_map(p, s[0], s[1], np.ones(1)) < -1e-3),
                  settings=FIND)
    assert np.any(x3 > 0) and np.any(x3 < 0)
    # the closed form of this counterexample: (sum_i d_i s_i)(sum_j s_j), d = mu A, s = sign
    d, s = mu_area(p, x1), np.sign(x3)
    assert integral_map(p, x1, x3, np.ones(1)) == pytest.approx(np.sum(d * s) * np.sum(s))


# --- step 3 (Theorem 3): dV_p/dt <= e1^T y1 - ptilde^T ptilde ------------------------------

@SETTINGS
@given(params=pst.parameter_sets(), data=st.data())
def test_step3_holds_when_pressure_error_is_nonpositive(params, data):
    x1, x3 = data.draw(pst.states(params.n))
    ptilde = -data.draw(hnp.arrays(float, params.q, elements=st.floats(0.0, 1e6)))
    mu_min = friction_bounds(params).mu_min
    slack = actuator_dissipation_slack(params, x1, x3, ptilde, mu_min)
    scale = float(ptilde @ ptilde + np.abs(x3) @ np.abs(params.relation_matrix @ ptilde))
    # rounding is relative down to the normal range and absolute (multiples of the smallest
    # subnormal) below it: a hypothesis example with terms of 1e-323 gave a slack of -1e-323
    assert slack >= -1e-12 * scale - 64 * np.finfo(float).smallest_subnormal


@SETTINGS
@given(params=pst.parameter_sets(), data=st.data())
def test_step3_slack_is_zero_for_uniform_coulomb_at_mu_min(params, data):
    p = dataclasses.replace(params, friction=Coulomb(0.4))
    x1, x3 = data.draw(pst.states(p.n))
    ptilde = data.draw(hnp.arrays(float, p.q, elements=st.floats(-1e6, 1e6)))
    scale = float(ptilde @ ptilde + np.abs(x3) @ np.abs(p.relation_matrix @ ptilde)) + 1e-300
    assert actuator_dissipation_slack(p, x1, x3, ptilde, 0.4) == pytest.approx(0.0,
                                                                             abs=1e-12 * scale)


def test_step3_counterexample_with_positive_pressure_error():
    """Theorem 3's proof needs |x3|^T (mu A - mu_min) C_p ptilde <= 0: false for ptilde > 0."""
    p = dataclasses.replace(VALID, friction=SlipWeakening(0.5, -0.1, 0.1))
    ptilde_x = find(st.tuples(pst.states(2), hnp.arrays(float, 1, elements=st.floats(-10, 10))),
                    lambda s: bool(actuator_dissipation_slack(p, *s[0], s[1], 0.25) < -1e-6),
                    settings=FIND)
    (x1, x3), ptilde = ptilde_x
    assert ptilde[0] > 0
    expected = np.abs(x3) @ ((0.25 - mu_area(p, x1)) * (p.relation_matrix @ ptilde))
    assert actuator_dissipation_slack(p, x1, x3, ptilde, 0.25) == pytest.approx(expected)


def test_lemma1_map_matches_the_paper_expansion():
    """e2^T y2 = -w x1^T|x3| + x3^T g + |x3|^T mu A C_p C_p^T (lambda_delta x1 + lambda_v |x3|)."""
    p = dataclasses.replace(VALID, friction=LinearSlipWeakening(0.7, 0.4, 0.2),
                            storage_weight=3.0)
    x1, x3 = np.array([0.05, 0.3]), np.array([0.2, -0.1])
    mu_a = mu_area(p, x1)
    g = np.sign(x3) * mu_a * p.normal_stress - p.equilibrium_friction
    cc = p.relation_matrix @ p.relation_matrix.T
    expected = (-3.0 * x1 @ np.abs(x3) + x3 @ g
                + np.abs(x3) @ (mu_a * (cc @ (p.lambda_delta * x1 + p.lambda_v * np.abs(x3)))))
    assert lemma1_map(p, x1, x3) == pytest.approx(expected, rel=1e-12)


def test_negative_normal_stress_fails_lemma1_with_a_backward_witness():
    p = dataclasses.replace(VALID, normal_stress=np.array([2e6, -1e5]))
    check = check_lemma1_passivity_map(p)
    assert check.status is Status.FAIL
    w = check.witness
    x1, x3 = single_element_state(2, w["element"], w["x1"], w["x3"])
    assert w["x3"] < 0 and lemma1_map(p, x1, x3) < 0


def test_negative_relation_entry_is_never_passed_and_has_a_full_state_witness():
    """C_p = [1, -1]^T: C_p C_p^T has a -1, the per-element reduction does not apply, and
    pressure driven by element 0's slip unloads element 1 (e2^T y2 < 0 with x3 on element 1)."""
    p = dataclasses.replace(VALID, relation_matrix=np.array([[1.0], [-1.0]]))
    check = check_lemma1_passivity_map(p)
    assert check.status is Status.FAIL and "proves nothing here" in check.detail
    w = check.witness
    assert w["violated"] and w["e2_y2"] < 0
    assert float(lemma1_map(p, np.array(w["x1"]), np.array(w["x3"]))) == w["e2_y2"]


# --- the rigorous infimum of psi_i: at the exact Lemma-1 threshold, and at tiny slips -----

def one_block(friction, lambda_delta, storage_weight, normal_stress=1e6):
    return parameters_from_dict({
        "plant": {"mass": [[1e3]], "stiffness": [[1e6]], "viscosity": [[1e5]]},
        "friction": {**friction, "normal_stress": normal_stress},
        "actuation": {"relation_matrix": [[1.0]], "diffusion": [[1e-6]]},
        "control": {"lambda_delta": lambda_delta, "lambda_v": 1.0, "lambda_xi": 1.0,
                    "storage_weight": storage_weight},
        "reference": {"d_max": 0.5, "t_op": 1e6},
        "observer": {"output": [[1.0]], "epsilon": 0.1}})


def exact_threshold(mu_res, dmu, d_c, sigma, w):
    """sup over x1 > 0 of (w + chord(x1)) / mu(x1) for mu = mu_res - dmu e^{-x1/d_c}, at 300
    bits by golden-section search on a bracket from a grid (an oracle written here)."""
    saved = flint.ctx.prec
    flint.ctx.prec = 300
    try:
        def g(x):
            x = flint.arb(x)
            e = (-x / d_c).exp()
            chord = -flint.arb(dmu) * (1 - e) * sigma / x
            return (w + chord) / (mu_res - flint.arb(dmu) * e)
        grid = [d_c * 10.0**k for k in np.linspace(-6, 3, 2000)]
        k = max(range(len(grid)), key=lambda j: float(g(grid[j]).mid()))
        a, b = flint.arb(grid[max(k - 1, 0)]), flint.arb(grid[min(k + 1, len(grid) - 1)])
        ratio = (flint.arb(5).sqrt() - 1) / 2
        for _ in range(400):
            c, d = b - ratio * (b - a), a + ratio * (b - a)
            if g(c.mid()).mid() > g(d.mid()).mid():
                b = d
            else:
                a = c
        at_zero = (w - flint.arb(dmu) * sigma / d_c) / (mu_res - flint.arb(dmu))   # x1 -> 0+
        return g(((a + b) / 2).mid()).max(at_zero).max(w / flint.arb(mu_res))
    finally:
        flint.ctx.prec = saved


@pytest.mark.parametrize(("sigma", "interior"), [(1e6, True), (4.275e7, False)])
def test_lemma1_decided_at_1e_12_of_the_exact_threshold(sigma, interior):
    """The paper's law: lambda_delta* (1 -+ 1e-12) fail / pass, with the worst slip interior
    (sigma' = 1 MPa) or at x1 -> 0+ (sigma' = 42.75 MPa, the deepest paper element)."""
    law = {"law": "slip_weakening", "mu_res": 0.5, "dmu": -0.1, "d_c": 0.1}
    star = exact_threshold(0.5, -0.1, 0.1, sigma, 1e7)
    below = check_lemma1_passivity_map(one_block(law, float(star * (1 - 1e-12)), 1e7, sigma))
    above = check_lemma1_passivity_map(one_block(law, float(star * (1 + 1e-12)), 1e7, sigma))
    assert above.passed and above.values["psi_min_enclosure"][0] >= 0
    assert below.status is Status.FAIL and below.witness["violated"]
    assert (0.1 < below.witness["x1"] < 1.0) is interior and below.witness["x3"] > 0


def test_violation_only_at_slips_below_1e_12_m_is_found_and_proved():
    """psi(0+) = -1e-6 Pa/m and psi' = 1e5 Pa/m per unit x1/d_c: psi < 0 only for
    x1 < 1e-12 m, below any slip grid; the enclosure of the infimum sees it."""
    law = {"law": "slip_weakening", "mu_res": 0.5, "dmu": -0.1, "d_c": 0.1}
    # psi(0+) = 0.6 lambda_delta - w - |dmu| sigma' / d_c = 2.4e6 - w - 1e6
    check = check_lemma1_passivity_map(one_block(law, 4e6, 1.4e6 + 1e-6))
    assert check.status is Status.FAIL
    assert check.values["psi_min_enclosure"][1] < 0
    w = check.witness
    assert w["violated"] and 0 < w["x1"] < 1e-12 and w["e2_y2_enclosure"][1] < 0
    ok = check_lemma1_passivity_map(one_block(law, 4e6, 1.4e6 - 1e-6))
    assert ok.passed


def test_psi_infimum_of_a_d_c_box_bounds_every_point_of_it():
    """Issue 13's use: the same function on a box d_c in [0.05, 0.3] (the paper's law) gives a
    lower bound of inf psi for every d_c in the box, and the point case is tight."""
    law = SlipWeakening(0.5, -0.1, 0.1)
    with precision():
        group = ElementGroup(first=0, prm={"mu_res": point(0.5), "dmu": point(-0.1),
                                           "d_c": box(0.05, 0.3)},
                             delta0=point(0.0), area=point(1.0), stress=point(4.275e7),
                             extra=(1.0,))
        boxed = psi_infimum(law, group, flint.arb(1), point(4e8), point(1e7))
    for d_c in (0.05, 0.1, 0.2, 0.3):
        raw_law = {"law": "slip_weakening", "mu_res": 0.5, "dmu": -0.1, "d_c": d_c}
        check = check_lemma1_passivity_map(one_block(raw_law, 4e8, 1e7, 4.275e7))
        assert check.values["psi_min_enclosure"][0] >= lower(boxed.value)


# --- Theorems 2 and 3's gain condition lambda_xi > 0 ---------------------------------------

@pytest.mark.parametrize("gain, status", [(5e3, Status.PASS), (5e-324, Status.PASS),
                                          (0.0, Status.FAIL), (-0.0, Status.FAIL),
                                          (-1e4, Status.FAIL)])
def test_integral_gain_condition_is_exact(gain, status):
    """theorem2_lambda_xi passes exactly for lambda_xi > 0; a negative gain's witness is a
    state where Step 2's map is negative, a zero gain says the integral action is off, and
    the certificate of such a set is not certified."""
    from passivity_cert.certify import certify

    p = dataclasses.replace(VALID, lambda_xi=gain)
    check = check_integral_gain(p)
    assert check.status is status and check.margin.absolute == gain
    if gain < 0:
        assert check.witness["integral_map"] < 0
        assert integral_map(p, np.zeros(p.n), np.ones(p.n), np.ones(p.q)) < 0
    elif gain == 0:
        assert check.witness == {"lambda_xi": 0.0} and "vanishes" in check.detail
    cert = certify(p, checks=["theorem2_lambda_xi", "cond1_lambda_v"])
    assert cert.certified is (status is Status.PASS)


def test_integral_gain_condition_over_a_box():
    """Over a box the condition holds when the gain's lower end is > 0; a box reaching 0 or
    below fails at the vertex with the point check's witness."""
    from passivity_cert.box.certify import READS, certify_box
    from passivity_cert.box.keys import BoxAxis, ParameterBox

    assert READS["theorem2_lambda_xi"] == frozenset({"lambda_xi"})
    path = DATA / "valid_two_block.toml"
    good = certify_box(path, ParameterBox((BoxAxis("control.lambda_xi", 1e3, 1e4),)),
                       checks=["theorem2_lambda_xi"])
    assert good.certified
    for low, high in ((-1e4, 1e4), (0.0, 8192.0)):  # [0, 2^13]: a ball whose lower end is 0
        bad = certify_box(path, ParameterBox((BoxAxis("control.lambda_xi", low, high),)),
                          checks=["theorem2_lambda_xi"])
        assert not bad.certified
