"""Saturating pumps (``actuation.saturate``): the delivered well pressure is the law's command
clipped to the pumps' bounds, and the ``well_pressure_bounds`` monitor admits saturation only
during the high-gain observer's peaking transient (docs/experiments.md)."""

from types import SimpleNamespace

import numpy as np
import pytest

from experiments.controlled import ATOL, controller_series
from experiments.monitors import assumption_monitors
from experiments.verdicts import envelope_transient_end
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.parameters import parameters_from_dict
from sim.controllers import ControlGains, passivity_controller
from sim.system import FrictionSystem, shifted_origin
from sim.timestepping import integrate
from tests.test_sampled_feedforward import small_loop

DAY = 86400.0


def with_pumps(params, low, high, saturate=True):
    raw = {k: dict(v) if isinstance(v, dict) else v for k, v in params.raw.items()}
    raw["actuation"].update(well_pressure_min=low, well_pressure_max=high, saturate=saturate)
    return parameters_from_dict(raw)


def run(params, t_end=4.0e6):
    ctrl = passivity_controller(params, "actuated")
    res = integrate(FrictionSystem.from_parameters(params), (0.0, t_end),
                    shifted_origin(params), controller=ctrl, rtol=1e-3, atol=ATOL, h0=1.0,
                    h_max=2e4)
    assert res.status == "success", res.message
    return res, controller_series(params, res, observer=False)


@pytest.fixture(scope="module")
def free_run():
    """The small loop with the paper's unsaturated law (run once for the module)."""
    return run(small_loop())


def test_saturation_needs_both_bounds_and_a_boolean():
    raw = dict(small_loop().raw)
    raw["actuation"] = {**raw["actuation"], "saturate": True}
    with pytest.raises(ParameterError, match=r"actuation\.saturate"):
        parameters_from_dict(raw)
    raw["actuation"] = {**raw["actuation"], "well_pressure_min": -1e6,
                        "well_pressure_max": 1e6, "saturate": "yes"}
    with pytest.raises(ParameterError, match=r"actuation\.saturate: expected true or false"):
        parameters_from_dict(raw)


def test_pumped_clips_only_when_the_pumps_saturate():
    cmd = np.array([-5e6, 0.0, 5e6])
    free = ControlGains.from_parameters(with_pumps(small_loop(), -1e6, 2e6, saturate=False))
    assert free.pumped(cmd) is cmd
    pumps = ControlGains.from_parameters(with_pumps(small_loop(), -1e6, 2e6))
    np.testing.assert_array_equal(pumps.pumped(cmd), [-1e6, 0.0, 2e6])


def test_the_rebuilt_law_command_is_the_delivered_one_without_saturation(free_run):
    """p_inf_law (from the estimate) and p_inf (from the actuator state) agree to rounding."""
    _, s = free_run
    ok = np.isfinite(s["p_inf"][:, 0])
    assert ok.sum() > 10
    scale = float(np.nanmax(np.abs(s["p_inf"])))
    np.testing.assert_allclose(s["p_inf_law"][ok], s["p_inf"][ok], atol=1e-9 * scale)


@pytest.mark.slow
def test_saturating_pumps_deliver_their_bound_and_the_monitor_sees_the_law_exceed_it(free_run):
    res_free, s_free = free_run
    early = res_free.t <= 1.0e6
    high = 0.9 * float(np.nanmax(s_free["p_inf"][early]))  # below the law's peak until 1e6 s
    params = with_pumps(small_loop(), -1e9, high)
    res, s = run(params, t_end=1.0e6)
    delivered = s["p_inf"][np.isfinite(s["p_inf"][:, 0])]
    assert np.max(delivered) <= high * (1 + 1e-9)
    assert np.nanmax(s["p_inf_law"]) > high               # the law asked for more
    out = assumption_monitors(params, res, s, observer=False)["well_pressure_bounds"]
    assert out["verdict"] == "not confirmed"              # no peaking window: t_peak = 0
    assert out["saturated_steps"] > 0 and out["max_Pa"] <= high * (1 + 1e-9)
    window = assumption_monitors(params, res, s, observer=False,
                                 peaking_window_s=float(res.t[-1]))["well_pressure_bounds"]
    assert window["verdict"] == "confirmed"


def monitor_case(saturate, law_rows, window):
    """Two wells of a hand-made series: delivered p_inf inside, the law's command given."""
    params = parameters_from_dict({
        "plant": {"mass": np.eye(2).tolist(), "stiffness": (2e6 * np.eye(2)).tolist(),
                  "viscosity": (1e4 * np.eye(2)).tolist()},
        "friction": {"law": "coulomb", "mu": 0.5, "normal_stress": [1e7, 1e7]},
        "actuation": {"relation_matrix": np.eye(2).tolist(), "diffusion": np.eye(2).tolist(),
                      "well_pressure_min": -1e6, "well_pressure_max": 1e6,
                      "saturate": saturate},
        "control": {"lambda_delta": 1e8, "lambda_v": 1e3, "lambda_xi": 1e4, "mu_min": 0.25},
        "reference": {"d_max": 0.1, "t_op": 10 * DAY},
        "observer": {"output": [[0.5, 0.5]], "L1": 0.0, "L2": 1.0, "epsilon": 1.0},
    })
    law = np.asarray(law_rows, dtype=float)
    series = {"sigma_eff_unclamped": np.full((law.shape[0], 2), 1e7),
              "x1": np.zeros((law.shape[0], 2)), "x3": np.full((law.shape[0], 2), 1e-9),
              "xhat3": np.full((law.shape[0], 2), 1e-9), "rdot": np.full(law.shape[0], 1e-8),
              "p_inf": np.clip(law, -1e6, 1e6) if saturate else law, "p_inf_law": law}
    res = SimpleNamespace(t=np.arange(law.shape[0]) * 10.0)
    return assumption_monitors(params, res, series, observer=False,
                               peaking_window_s=window)["well_pressure_bounds"]


@pytest.mark.parametrize("rows, window, expected", [
    ([[0, 0], [-5e6, 0], [0, 0], [0, 0]], 15.0, "confirmed"),       # inside the window
    ([[0, 0], [-5e6, 0], [0, 0], [0, 0]], 5.0, "not confirmed"),    # t = 10 s > 5 s
    ([[0, 0], [0, 0], [0, 0], [0, 2e6]], 15.0, "not confirmed"),    # late saturation
    ([[0, 0], [0, 0], [0, 0], [0, 0.9e6]], 0.0, "confirmed"),       # never saturated
])
def test_the_monitor_admits_saturation_only_in_the_peaking_window(rows, window, expected):
    out = monitor_case(True, rows, window)
    assert out["verdict"] == expected
    if expected == "not confirmed":
        assert out["violations"] >= 1 and "first_violation_well" in out


def test_unsaturated_pumps_are_judged_on_the_delivered_command_as_before():
    out = monitor_case(False, [[0, 0], [-5e6, 0], [0, 0]], 1e9)
    assert out["verdict"] == "not confirmed" and out["first_violation_well"] == 0
    assert "peaking_window_s" not in out


def test_envelope_transient_end_closed_form():
    assert envelope_transient_end(2e-9, 0.5, 1.0, 1e-9) == pytest.approx(np.log(2.0) / 0.5)
    assert envelope_transient_end(1e-9, 0.5, 1.0, 1e-9) == 0.0     # starts at the floor
    assert envelope_transient_end(1e-6, 0.0, 1.0, 1e-9) == 0.0     # no decay certified
