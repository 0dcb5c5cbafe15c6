"""Closed-loop components: actuator, integral state, reference, laws, observer, joint runs."""

import numpy as np
import pytest
from scipy.linalg import expm

from passivity_cert import parameters_from_dict
from passivity_cert.model.errors import ParameterError
from sim.closed_loop import Actuator, IntegralAction, PlantState
from sim.controllers import build_closed_loop, filippov_sign, passivity_controller, reference
from sim.system import FrictionSystem, shifted_origin
from sim.timestepping import integrate

LAM = (4.0, 2.0, 50.0)


def params2(mu: float = 0.5, sigma=(2.0, 3.0), diffusion: float = 0.5):
    """A 2-element, 1-well system (numbers small enough to check laws by hand)."""
    raw = {
        "name": "two",
        "plant": {"mass": [[1.0, 0.0], [0.0, 1.0]], "stiffness": [[3.0, -1.0], [-1.0, 3.0]],
                  "viscosity": [[0.4, 0.0], [0.0, 0.4]]},
        "friction": {"law": "coulomb", "mu": mu, "normal_stress": list(sigma),
                     "initial_slip": [0.0, 0.0]},
        "actuation": {"relation_matrix": [[1.0], [1.0]], "diffusion": [[diffusion]]},
        "control": {"lambda_delta": LAM[0], "lambda_v": LAM[1], "lambda_xi": LAM[2],
                    "mu_min": 0.5},
        "reference": {"d_max": 0.2, "t_op": 20.0},
        "observer": {"output": [[0.5, 0.5]], "epsilon": 0.5, "L1": [[0.0], [0.0]],
                     "L2": [[1.0], [1.0]]},
    }
    return parameters_from_dict(raw)


def test_actuator_step_is_the_exact_exponential():
    ch = np.array([[0.7, 0.2], [0.2, 0.4]])
    act = Actuator(ch)
    p0, p_inf = np.array([1.0, -2.0]), np.array([0.5, 3.0])
    exact = p_inf + expm(-ch * 2.5) @ (p0 - p_inf)
    np.testing.assert_allclose(act.step(p0, p_inf, 2.5), exact, atol=1e-14)
    p = p0
    for _ in range(10):
        p = act.step(p, p_inf, 0.25)
    np.testing.assert_allclose(p, exact, atol=1e-13)
    np.testing.assert_allclose(act.derivative(p0, p_inf), ch @ (p_inf - p0))


def test_integral_action_uses_left_pseudo_inverse_and_exact_reference():
    cp = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    ia = IntegralAction.from_relation_matrix(cp)
    np.testing.assert_allclose(ia.output_matrix @ cp, np.eye(2), atol=1e-15)   # eq. (Ct)
    np.testing.assert_allclose(ia.output_matrix, [[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]])
    xi = ia.step(np.zeros(2), 0.3, np.array([0.1, 0.3, 0.2]), 2.0)
    np.testing.assert_allclose(xi, [0.3 - 2 * 0.2, 0.3 - 2 * 0.2])


def test_reference_eq_ref():
    d, t_op = 0.5, 100.0
    assert reference(0.0, d, t_op) == (0.0, 0.0, 0.0)
    r, rdot, rddot = reference(50.0, d, t_op)
    assert r == pytest.approx(d / 2) and rdot == pytest.approx(30 / 16 * d / t_op)
    assert rddot == pytest.approx(0.0, abs=1e-15)
    h = 1e-4
    r1, rd1, _ = reference(30.0 + h, d, t_op)
    r0, rd0, _ = reference(30.0 - h, d, t_op)
    assert (r1 - r0) / (2 * h) == pytest.approx(reference(30.0, d, t_op)[1], rel=1e-7)
    assert (rd1 - rd0) / (2 * h) == pytest.approx(reference(30.0, d, t_op)[2], rel=1e-6)
    assert reference(150.0, d, t_op) == (d, 0.0, 0.0)


def test_filippov_sign_selection():
    np.testing.assert_array_equal(filippov_sign(np.array([0.0, -2.0, 0.0, 3.0]),
                                                np.array([-1.0, 1.0, 1.0, 1.0])),
                                  [-1.0, -1.0, 1.0, 1.0])
    np.testing.assert_array_equal(filippov_sign(np.array([0.0]), None), [1.0])


def test_control_laws_by_hand():
    params = params2()
    g = passivity_controller(params, "tracking").gains
    x1, x3, xi = np.array([0.1, 0.3]), np.array([0.02, 0.0]), np.array([0.05])
    ld, lv, lx = LAM
    # eq. (p): -ld (x1a + x1b) - lv (|x3a| + |x3b|)
    assert g.regulation(x1, x3)[0] == pytest.approx(-ld * 0.4 - lv * 0.02)
    t = 10.0
    r3s, dr3s = g.r3(t)
    assert np.all(r3s == r3s[0]) and np.all(dr3s == dr3s[0])   # one reference: g = 1
    r3, dr3 = r3s[0], dr3s[0]
    assert r3 == pytest.approx(30 / 16 * 0.2 / 20.0)
    sign3 = filippov_sign(x3, None)                  # stuck element counts +1
    pt = -ld * 0.4 - lv * (abs(0.02 - r3) + abs(0.0 - r3)) - lv * 2 * r3 + lx * (1 + 1) * 0.05
    assert g.tracking(t, x1, x3, xi, sign3)[0] == pytest.approx(pt)
    dx3 = np.array([0.1, -0.2])
    ch = 0.5
    rate = (-ld * 0.02 - lv * (np.sign(0.02 - r3) * (0.1 - dr3) + np.sign(-r3) * (-0.2 - dr3))
            - lv * 2 * dr3 + lx * 2 * (r3 - 0.01))    # C_t (r3 - x3) = r3 - mean(x3)
    p_inf = pt + rate / ch - 0.5 * 0.02
    assert g.well_pressure(t, x1, x3, xi, dx3, sign3)[0] == pytest.approx(p_inf)


def _two_wells(weights):
    """params2 with one well per element (C_p = I, C_t = I) and per-well references."""
    raw = dict(params2().raw)
    raw["actuation"] = {"relation_matrix": [[1.0, 0.0], [0.0, 1.0]],
                        "diffusion": [[0.5, 0.0], [0.0, 0.5]]}
    raw["observer"] = {**raw["observer"], "L1": [[0.0], [0.0]], "L2": [[1.0], [1.0]]}
    raw["reference"] = {**raw["reference"], "well_weights": list(weights)}
    return parameters_from_dict(raw)


def test_per_well_references_by_hand():
    """r3_i = w_i rdot in eqs. (pt), (pinfnom) and the integral action, with C_p = C_t = I."""
    w = np.array([0.5, 1.5])
    params = _two_wells(w)
    np.testing.assert_array_equal(params.element_reference, w)
    g = passivity_controller(params, "tracking").gains
    ld, lv, lx = LAM
    t, x1, x3, xi = 10.0, np.array([0.1, 0.3]), np.array([0.02, 0.0]), np.array([0.05, -0.01])
    rdot = 30 / 16 * 0.2 / 20.0
    r3, _ = g.r3(t)
    np.testing.assert_allclose(r3, w * rdot, rtol=1e-15)
    sign3 = filippov_sign(x3, None)
    pt = -ld * x1 - lv * np.abs(x3 - w * rdot) - lv * w * rdot + lx * sign3 * xi
    np.testing.assert_allclose(g.tracking(t, x1, x3, xi, sign3), pt, rtol=1e-14)
    np.testing.assert_allclose(g.integral.derivative(r3, x3), w * rdot - x3, rtol=1e-14)
    inc = g.reference_increment(2.0, 10.0)
    rise = 0.2 * np.array([s**3 * (10 - 15 * s + 6 * s**2) for s in (0.5, 0.1)])
    np.testing.assert_allclose(inc, w * (rise[0] - rise[1]), rtol=1e-14)
    np.testing.assert_allclose(g.integral.step(xi, inc, x3, 8.0), xi + inc - 8.0 * x3,
                               rtol=1e-14)


@pytest.mark.parametrize("weights, message", [((1.0, -1.0), "positive"),
                                              ((1.0, 2.0), "element mean"),
                                              ((1.0, 1.0, 1.0), "length 2")])
def test_bad_well_weights(weights, message):
    with pytest.raises(ParameterError, match=message) as err:
        _two_wells(weights)
    assert err.value.key == "reference.well_weights"


def test_closed_loop_is_built_from_the_parameter_set_in_one_pass(monkeypatch):
    """Plant, nominal model and shifted origin each built once and shared (issue 20 item 5)."""
    calls = []
    for name, fn in (("from_parameters", FrictionSystem.from_parameters.__func__),
                     ("shifted_origin", shifted_origin)):
        def counted(*args, _fn=fn, _name=name, **kwargs):
            calls.append(_name)
            return _fn(*args, **kwargs)
        if name == "from_parameters":
            monkeypatch.setattr(FrictionSystem, name, classmethod(counted))
        else:
            monkeypatch.setattr("sim.controllers.shifted_origin", counted)
    params = params2()
    loop = build_closed_loop(params, "actuated", observer=True)
    assert sorted(calls) == ["from_parameters", "from_parameters", "shifted_origin"]
    ctrl = loop.controller
    assert ctrl.nominal is loop.estimate and ctrl.observer.nominal is loop.estimate
    assert ctrl.origin is loop.initial_state and loop.actuator is ctrl.gains.actuator
    assert loop.plant.name == "two" and loop.estimate.name == "two (nominal)"
    np.testing.assert_array_equal(loop.initial_state[1], shifted_origin(params)[1])


def test_observer_converges_on_frictionless_linear_plant():
    # mu = 1e-12: effectively frictionless (the loader refuses a zero coefficient)
    params = params2(mu=1e-12)
    plant = FrictionSystem.from_parameters(params)
    ctrl = passivity_controller(params, "regulation", observer=True)
    delta0, u0, _ = shifted_origin(params)
    x0 = (delta0, u0 + np.array([0.3, -0.1]), np.array([0.2, 0.5]))
    res = integrate(plant, (0.0, 25.0), x0, ctrl, rtol=1e-5, atol=1e-7, theta=0.5)
    assert res.status == "success"
    n = 2
    est_u = res.controller_state[:, n:2 * n] + u0
    est_v = res.controller_state[:, 2 * n:]
    err0 = np.abs(np.r_[est_u[0] - res.displacement[0], est_v[0] - res.velocity[0]]).max()
    err = np.abs(np.r_[est_u[-1] - res.displacement[-1], est_v[-1] - res.velocity[-1]]).max()
    assert err0 > 0.1 and err < 1e-2 * err0


def test_regulation_law_stops_the_motion():
    """Theorem 1: x3 -> 0 under eq. (p), starting from a slipping state."""
    params = params2()
    plant = FrictionSystem.from_parameters(params)
    ctrl = passivity_controller(params, "regulation")
    delta0, u0, _ = shifted_origin(params)
    res = integrate(plant, (0.0, 30.0), (delta0, u0, np.array([0.5, 0.2])), ctrl, rtol=1e-5,
                    atol=1e-8)
    assert res.status == "success"
    assert np.all(res.velocity[-1] == 0.0) and np.all(res.modes[-1] == 0)
    x1 = res.slip[-1] - delta0
    # the applied pressure is the law's to the joint-step Newton tolerance (newton_tol 1e-7
    # times max sigma')
    np.testing.assert_allclose(res.pressure[-1], ctrl.gains.regulation(x1, np.zeros(2)),
                               rtol=0, atol=1e-7 * max(params.normal_stress))


def test_tracking_law_releases_the_fault_slowly():
    """Theorem 2 with sign(0) := +1: the integral term starts the motion from rest."""
    params = params2()
    plant = FrictionSystem.from_parameters(params)
    ctrl = passivity_controller(params, "tracking")
    x0 = shifted_origin(params)
    res = integrate(plant, (0.0, 10.0), x0, ctrl, rtol=1e-4, atol=1e-6)
    assert res.status == "success"
    ct = ctrl.gains.integral.output_matrix
    tracked = ((res.displacement - x0[1]) @ ct.T)[-1, 0]
    r_end = reference(10.0, 0.2, 20.0)[0]
    assert 0.5 * r_end < tracked < 1.5 * r_end
    assert np.all(np.diff(res.slip, axis=0) >= 0)


def test_implicit_step_matches_state_derivative_for_small_h():
    params = params2()
    ctrl = passivity_controller(params, "actuated")
    delta0, u0, _ = shifted_origin(params)
    z0 = np.array([0.01, 2.0, 1.0, 1.0])       # xi, p, the sign selection of both elements
    slip, u, v = delta0 + 0.01, u0 + 0.001, np.array([0.03, 0.01])
    h = 1e-7
    p0 = PlantState(5.0, slip, u, v, np.ones(2), np.zeros(2))
    p1 = PlantState(5.0 + h, slip + h * np.abs(v), u + h * v, v, np.ones(2), np.zeros(2))
    z1, _ = ctrl.implicit_step(5.0, h, 1.0, z0, p0, p1, z0[1:2])
    deriv = ctrl.state_derivative(5.0 + h, p1.slip, p1.u, v, z1)
    # same acceleration (zero) in both: compare the integral and actuator rates
    ctrl_rate = (z1 - z0) / h
    assert ctrl_rate[0] == pytest.approx(deriv[0], rel=1e-6)


def _tracking_error(res, ctrl, params):
    """max over saved times and wells of |C_t (u - u*) - r|, the tracked quantity of eq. (pt)."""
    x0 = shifted_origin(params)
    ct = ctrl.gains.integral.output_matrix
    ref = np.array([reference(t, params.d_max, params.t_op)[0] for t in res.t])
    return float(np.max(np.abs((res.displacement - x0[1]) @ ct.T - ref[:, None])))


def test_paper_fault_two_days_tracking_with_embedded_d_c():
    """eq. (pt) on the embedded paper fault (d_c = 0.1 m, six unstable modes uncontrolled).

    The joint plant-controller step must take large steps through the creep along the stuck
    set (about 20 steps for two days; the step collapsed to ~1 s with the Broyden Newton).
    """
    from passivity_cert import load_parameters

    params = load_parameters()
    plant = FrictionSystem.from_parameters(params)
    ctrl = passivity_controller(params, "tracking")
    x0 = shifted_origin(params)
    t1 = 2 * 86400.0
    res = integrate(plant, (0.0, t1), x0, ctrl, rtol=1e-3, atol=1e-6, h0=1.0, max_steps=200)
    assert res.status == "success", res.message
    assert res.counters["steps"] < 100
    r_end = reference(t1, params.d_max, params.t_op)[0]          # 8.5e-7 m
    assert np.mean(res.slip[-1] - x0[0]) == pytest.approx(r_end, rel=0.05)
    assert _tracking_error(res, ctrl, params) < 0.05 * r_end
    assert np.max(np.abs(res.velocity)) < 1e-8


@pytest.mark.slow
def test_paper_fault_360_days_tracking_with_embedded_d_c():
    """eq. (pt), 360 days at d_c = 0.1 m: the mean slip reaches d_max, error of mm order."""
    from passivity_cert import load_parameters

    params = load_parameters()
    plant = FrictionSystem.from_parameters(params)
    ctrl = passivity_controller(params, "tracking")
    x0 = shifted_origin(params)
    res = integrate(plant, (0.0, params.t_op), x0, ctrl, rtol=1e-3, atol=1e-6, h0=1.0,
                    max_steps=3000)
    assert res.status == "success", res.message
    assert np.mean(res.slip[-1] - x0[0]) == pytest.approx(params.d_max, abs=1e-2)
    assert _tracking_error(res, ctrl, params) < 1e-2
    k = np.searchsorted(res.t, 3600.0)
    assert np.max(np.abs(res.velocity[k:])) < 1e-4


@pytest.mark.slow
def test_paper_fault_360_days_observer_actuator_integral_with_printed_d_c():
    """The paper's main run (eqs. pinfnom + pinf, actuator, integral, observer) over 360 days.

    With the paper's printed d_c = 10 m (the embedded TOML uses 0.1 m, see the report): the
    time-stepping run takes about 500 steps and the tracking error stays below 5 mm.
    """
    import dataclasses

    from passivity_cert import SlipWeakening, load_parameters

    params = load_parameters()
    params = dataclasses.replace(params, friction=SlipWeakening(0.5, -0.1, 10.0))
    plant = FrictionSystem.from_parameters(params)
    ctrl = passivity_controller(params, "actuated", observer=True)
    x0 = shifted_origin(params)
    res = integrate(plant, (0.0, params.t_op), x0, ctrl, rtol=1e-3, atol=1e-6, h0=1.0)
    assert res.status == "success"
    ct = ctrl.gains.integral.output_matrix
    ref = np.array([reference(t, params.d_max, params.t_op)[0] for t in res.t])
    error = np.abs((res.displacement - x0[1]) @ ct.T - ref[:, None])
    assert error.max() < 5e-3
    assert np.mean(res.slip[-1] - x0[0]) == pytest.approx(params.d_max, abs=5e-3)
    assert res.counters["steps"] < 2000


class _Relay:
    """dz/dt = -sign(z - 0.5) from z = 1, p = 0: backward Euler has no solution once z
    reaches 0.5 with a step that would overshoot (no implicit_step, so the generic Newton
    fallback runs)."""

    n_states = 1

    def initial_state(self):
        return np.array([1.0])

    def pressure(self, t, slip, u, v, z):
        return np.zeros(1)

    def state_derivative(self, t, slip, u, v, z):
        return -np.sign(np.asarray(z) - 0.5)


def test_controller_newton_failure_is_a_rejected_step_not_a_traceback():
    p = params2()
    system = FrictionSystem.from_parameters(p)
    res = integrate(system, (0.0, 2.0), shifted_origin(p), controller=_Relay(), h0=0.1,
                    h_min=1e-6)
    # the run ends cleanly where z meets the relay surface, with the controller named
    assert res.status == "failed" and "controller state" in res.message
    assert res.t[-1] == pytest.approx(0.5, abs=1e-6)
    assert res.controller_state[:, 0].min() >= 0.5 - 1e-6
    assert res.counters["rejected"] > 0
