"""The assumption monitors of the controlled runs, on hand-made trajectories."""

from types import SimpleNamespace

import numpy as np
import pytest

from experiments.monitors import assumption_monitors
from passivity_cert.model.parameters import parameters_from_dict

DAY = 86400.0


def params(margin=1e5, bounds=(-1e6, 2e6)):
    return parameters_from_dict({
        "plant": {"mass": np.eye(2).tolist(), "stiffness": (2e6 * np.eye(2)).tolist(),
                  "viscosity": (1e4 * np.eye(2)).tolist()},
        "friction": {"law": "slip_weakening", "mu_res": 0.5, "dmu": -0.1, "d_c": 0.1,
                     "normal_stress": [1e6, 3e6]},
        "actuation": {"relation_matrix": [[1.0], [1.0]], "diffusion": [[1e-6]],
                      "well_pressure_min": bounds[0], "well_pressure_max": bounds[1],
                      "effective_stress_margin": margin},
        "control": {"lambda_delta": 1e8, "lambda_v": 1e3, "lambda_xi": 1e4, "mu_min": 0.25},
        "reference": {"d_max": 0.1, "t_op": 10 * DAY},
        "observer": {"output": [[0.5, 0.5]], "L1": 0.0, "L2": 1.0, "epsilon": 1.0},
    })


def trajectory(p, *, pressure, velocity, estimate=None):
    """Saved points one day apart; x1 = integral of |x3|, p_inf = p (held)."""
    t = np.arange(len(pressure)) * DAY
    x3 = np.asarray(velocity, dtype=float)
    x1 = np.vstack([np.zeros(2), np.cumsum(np.abs(x3[1:]) * DAY, axis=0)])
    pressure = np.asarray(pressure, dtype=float)[:, None]
    series = {"sigma_eff_unclamped": p.normal_stress[None, :] - pressure @ p.relation_matrix.T,
              "x1": x1, "x3": x3, "xhat3": x3 if estimate is None else np.asarray(estimate),
              "p_inf": pressure.copy(), "rdot": np.full(t.size, 1e-8)}
    return SimpleNamespace(t=t), series


def test_a_trajectory_inside_every_assumption_is_confirmed():
    p = params()
    res, s = trajectory(p, pressure=[0.0, 1e5, 2e5, 3e5], velocity=np.full((4, 2), 1e-9))
    out = assumption_monitors(p, res, s, observer=False)
    assert {k: v["verdict"] for k, v in out.items()} == dict.fromkeys(
        ("effective_stress", "friction_positive", "well_pressure_bounds", "forward_motion",
         "friction_bound_A4"), "confirmed")


def test_first_violation_is_reported_with_time_element_and_value():
    p = params(margin=1e5)
    # element 0 (sigma' = 1 MPa) keeps 0.15 MPa at day 2, 0.05 MPa at day 3 (< margin), then
    # -0.1 MPa at day 4 (open: friction vanishes); the well leaves its 2 MPa bound at day 5
    res, s = trajectory(p, pressure=[0.0, 5e5, 8.5e5, 9.5e5, 1.1e6, 2.5e6],
                        velocity=np.full((6, 2), 1e-9))
    out = assumption_monitors(p, res, s, observer=False)
    stress = out["effective_stress"]
    assert stress["verdict"] == "not confirmed"
    assert stress["first_violation_day"] == 3.0 and stress["first_violation_element"] == 0
    assert stress["first_violation_value"] == pytest.approx(5e4)
    positive = out["friction_positive"]
    assert positive["verdict"] == "not confirmed" and positive["first_violation_day"] == 4.0
    wells = out["well_pressure_bounds"]
    assert wells["verdict"] == "not confirmed" and wells["first_violation_day"] == 5.0
    assert wells["first_violation_value"] == pytest.approx(2.5e6)


def test_backward_estimate_breaks_the_domain_even_when_the_fault_moves_forward():
    p = params()
    v = np.full((4, 2), 1e-9)
    est = v.copy()
    est[2, 1] = -1e-11
    res, s = trajectory(p, pressure=np.zeros(4), velocity=v, estimate=est)
    full_state = assumption_monitors(p, res, s, observer=False)["forward_motion"]
    assert full_state["verdict"] == "confirmed"
    fed = assumption_monitors(p, res, s, observer=True)["forward_motion"]
    assert fed["verdict"] == "not confirmed"
    assert fed["estimate_first_violation_day"] == 2.0
    assert fed["estimate_first_violation_index"] == 1
    assert fed["estimate_first_violation_value"] == -1e-11
    assert fed["element_violations"] == 0
    # flat details: the run's report prints "key = value", never a nested dict
    assert not any(isinstance(value, dict) for value in fed.values())


def test_pressure_error_names_the_reversal_that_moved_p_away_from_p_bar():
    from experiments.controlled import _pressure_error

    t = np.arange(5) * DAY
    ptilde = np.array([[0.0], [1e-7], [1e-7], [5e8], [4e8]])
    x3 = np.full((5, 2), 1e-9)
    x3[3, 1] = -1e-11
    explained = _pressure_error(t, ptilde, 1e7, {"x3": x3, "xhat3": x3}, observer=True)
    assert explained["verdict"] == "not confirmed" and explained["first_exceeds_day"] == 3.0
    assert "estimate (1) reversed at day 3" in explained["explanation"]
    plain = _pressure_error(t, ptilde, 1e7, {"x3": np.abs(x3), "xhat3": np.abs(x3)},
                            observer=False)
    assert plain["explanation"].endswith("unexplained")
    assert _pressure_error(t, ptilde * 1e-9, 1e7, {"x3": x3}, observer=False)["verdict"] == \
        "confirmed"


def _frozen_run(p, slips, pressure=0.0):
    """Saved points one day apart with uniform slips and a constant pressure."""
    slips = np.asarray(slips, dtype=float)
    t = np.arange(slips.shape[0]) * DAY
    slip = p.initial_slip[None, :] + (slips if slips.ndim == 2 else slips[:, None])
    stress = np.broadcast_to(p.normal_stress - pressure, slip.shape).copy()
    return t, slip, stress


def test_frozen_energy_route_classifies_every_point_as_the_eigenvalues_do():
    # B(W) Hurwitz <=> K0 + W > 0 (L1 = 0): the two routes agree point by point, on random
    # slips either side of the onset's instability (K0 = 2e6, W down to -3e6 Pa/m)
    from experiments.monitors import _frozen_by_energy, _frozen_sliding_error

    p = params()
    rng = np.random.default_rng(3)
    verdicts = []
    for slips in rng.uniform(0.0, 0.3, size=(40, 2)):
        t, slip, stress = _frozen_run(p, slips[None, :])
        w = p.friction.slope(slip[0]) * p.area * stress[0]
        if np.min(np.abs(2e6 + w)) < 1e3:
            continue                                  # too close to the boundary to compare
        eig = _frozen_sliding_error(p, t, slip, stress)
        energy = _frozen_by_energy(p, t, slip, stress, np.array([0]))
        assert "max_abscissa" in eig and energy["route"].startswith("error energy")
        assert energy["verdict"] == eig["verdict"], slips
        verdicts.append(eig["verdict"])
    assert {"confirmed", "not confirmed"} <= set(verdicts)


def test_frozen_energy_route_proves_every_saved_point_or_names_the_first_violation():
    from experiments.monitors import _frozen_by_energy, _frozen_sliding_error

    p = params()
    # weakened from the start (slip >= 0.2 m): the whole run at once, every saved point
    t, slip, stress = _frozen_run(p, np.linspace(0.2, 0.5, 90))
    out = _frozen_by_energy(p, t, slip, stress, np.array([0, 45, 89]))
    assert out["verdict"] == "confirmed" and out["samples"] == 90
    assert out["min_stiffness_lower_bound_Pa_m"] > 0
    # from the onset (slip 0: K0 + W0 = diag(1e6, -1e6)) to weakened: not confirmed, with the
    # same unstable samples and first violation as the eigenvalues
    t, slip, stress = _frozen_run(p, np.linspace(0.0, 0.5, 90))
    picks = np.unique(np.linspace(0, 89, 60).astype(int))
    out = _frozen_by_energy(p, t, slip, stress, picks)
    eig = _frozen_sliding_error(p, t, slip, stress)
    assert out["verdict"] == eig["verdict"] == "not confirmed"
    assert out["unstable_samples"] == eig["unstable_samples"] > 0
    assert out["first_violation_day"] == eig["first_violation_day"] == 0.0
    assert out["first_violation_stiffness_Pa_m"] == pytest.approx(-1e6, rel=1e-9)


def test_frozen_monitor_takes_the_energy_route_above_the_dense_limit(monkeypatch):
    from experiments import monitors
    from experiments.monitors import _frozen_sliding_error

    p = params()
    t, slip, stress = _frozen_run(p, np.linspace(0.0, 0.5, 10))
    assert "max_abscissa" in _frozen_sliding_error(p, t, slip, stress)
    monkeypatch.setattr(monitors, "FROZEN_EIGENVALUE_LIMIT", 2)
    out = _frozen_sliding_error(p, t, slip, stress)
    assert out["verdict"] == "not confirmed" and "route" in out
    # a position injection (L1 != 0) breaks the structure: back to the eigenvalues
    q = params()
    object.__setattr__(q, "L1", np.ones((2, 1)))
    assert "max_abscissa" in _frozen_sliding_error(q, t, slip, stress)
