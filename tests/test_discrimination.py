"""Runs that tell a certified observer from an uncertified one (issue 21, item 4)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import perturbations, verdicts
from experiments.analysis import mirror_permutation
from experiments.monitors import estimate_error_stop
from passivity_cert.model.parameters import load_parameters


@pytest.fixture(scope="module")
def paper():
    return load_parameters("paper_fault.toml")


def test_initial_error_is_antisymmetric_on_the_paper_sensor(paper):
    err = perturbations.initial_estimate(paper, 1e-6)
    n = paper.n
    x1, x2, x3 = err.error[:n], err.error[n:2 * n], err.error[2 * n:]
    mirror = mirror_permutation(paper)
    assert np.max(np.abs(x1)) == pytest.approx(1e-6, rel=1e-12)
    assert np.max(np.abs(x1 + x1[mirror])) <= 1e-12 * 1e-6      # x1(mirror) = -x1
    np.testing.assert_array_equal(x2, x1)
    np.testing.assert_array_equal(x3, np.zeros(n))
    assert err.pbh_measure < 1e-10                  # the averaged sensor cannot see it
    assert err.antisymmetric_share == pytest.approx(1.0, abs=1e-9)
    assert err.growth_rate == pytest.approx(0.96, abs=0.01)
    np.testing.assert_array_equal(err.estimate(), -err.error)


def test_initial_error_ranked_by_other_sensors(paper):
    patches = load_parameters("paper_fault_patch_sensors.toml")
    own = perturbations.initial_estimate(patches, 1e-6)
    common = perturbations.initial_estimate(patches, 1e-6, sensors=paper)
    assert own.antisymmetric_share < 1e-6           # the patches' weakest mode is symmetric
    assert common.antisymmetric_share == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(ValueError, match="initial_estimate_error"):
        perturbations.initial_estimate(paper, -1.0)


@pytest.mark.parametrize("size", [0.05, 0.2])
def test_asymmetry_breaks_the_mirror_by_its_size(paper, size):
    p = perturbations.asymmetric_parameters(paper, size, seed=3)
    mirror = mirror_permutation(paper)
    d_c = np.asarray(p.friction.d_c)
    for values in (p.normal_stress, d_c):
        relative = (values - values[mirror]) / (values + values[mirror])
        assert np.max(np.abs(relative)) == pytest.approx(size, rel=1e-12)
    # the unperturbed fault is exactly symmetric, the rest of the set unchanged
    assert np.max(np.abs(paper.normal_stress - paper.normal_stress[mirror])) == 0.0
    np.testing.assert_array_equal(p.stiffness, paper.stiffness)
    again = perturbations.asymmetric_parameters(paper, size, seed=3)
    np.testing.assert_array_equal(again.normal_stress, p.normal_stress)
    other = perturbations.asymmetric_parameters(paper, size, seed=4)
    assert not np.array_equal(other.normal_stress, p.normal_stress)


def test_asymmetry_rejects_bad_sizes(paper):
    assert perturbations.asymmetric_parameters(paper, 0.0, seed=0) is paper
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="asymmetry"):
            perturbations.asymmetric_parameters(paper, bad, seed=0)


def test_sensor_noise_is_seeded_smooth_and_of_its_size():
    std = np.array([1e-11, 3e-11])
    noise = perturbations.sensor_noise(std, seed=1)
    t = np.linspace(0.0, 200 * 86400.0, 20001)
    samples = np.array([noise(x) for x in t])
    np.testing.assert_array_equal(noise(123.0), perturbations.sensor_noise(std, 1)(123.0))
    assert not np.array_equal(noise(123.0), perturbations.sensor_noise(std, 2)(123.0))
    np.testing.assert_allclose(samples.std(axis=0), std, rtol=0.3)
    # smooth: a step of 1 s changes it by far less than its size
    assert np.max(np.abs(noise(1000.0) - noise(1001.0)) / std) < 1e-2


def test_noise_std_reads_the_sensor_entries(paper):
    np.testing.assert_array_equal(perturbations.noise_std(paper),
                                  [perturbations.DEFAULT_NOISE_STD])
    gnss = load_parameters("paper_fault_boreholes.toml")
    np.testing.assert_array_equal(perturbations.noise_std(gnss), gnss.output_noise)
    assert not np.allclose(gnss.output_noise, perturbations.DEFAULT_NOISE_STD, rtol=0.1, atol=0)


def test_asymmetry_keeps_sensor_built_outputs():
    """A set whose C_m comes from [[observer.sensors]] re-parses with its sensors."""
    gnss = load_parameters("paper_fault_boreholes.toml")
    p = perturbations.asymmetric_parameters(gnss, 0.01, seed=0)
    np.testing.assert_array_equal(p.output, gnss.output)
    assert len(p.sensors) == len(gnss.sensors)


def test_envelope_fails_a_growing_error_and_passes_a_decaying_one():
    t = np.linspace(0.0, 100.0, 201)
    alpha, e0, floor = 0.06, 1e-6, 1e-10
    decaying = 0.8 * e0 * np.exp(-0.07 * t) + 0.5 * floor
    growing = e0 * np.exp(0.02 * t)
    good = verdicts.decay_envelope(t, decaying, e0, alpha, 1.0, floor, "decays")
    bad = verdicts.decay_envelope(t, growing, e0, alpha, 1.0, floor, "decays")
    assert good["verdict"] == "confirmed"
    assert good["fitted_decay_rate"] == pytest.approx(0.07, rel=0.05)
    assert bad["verdict"] == "not confirmed"
    assert bad["first_exceeds_time_s"] == pytest.approx(t[1])
    # decaying, but slower than the certified rate: outside the envelope
    slow = verdicts.decay_envelope(t, 0.9 * e0 * np.exp(-0.01 * t), e0, alpha, 1.0, floor, "")
    assert slow["verdict"] == "not confirmed"
    # no certified rate: the envelope stays at c e(0) + floor
    flat = verdicts.decay_envelope(t, 0.9 * e0 * np.exp(-0.01 * t), e0, 0.0, 1.0, floor, "")
    assert flat["verdict"] == "confirmed"


def test_ramp_tracking_against_the_predicted_lag():
    t = np.linspace(0.0, 30 * 86400.0, 301)
    r = 1e-3 * (t / t[-1]) ** 3
    rho = 0.0079
    xi = np.full(4, rho * r[-1])
    good = verdicts.ramp_tracking(t, (1 - rho) * r, r, xi, rho, 0.1, "lag")
    assert good["verdict"] == "confirmed"
    assert good["max_deviation_m"] == pytest.approx(0.0, abs=1e-15)
    late = verdicts.ramp_tracking(t, (1 - 1.2 * rho) * r, r, xi, rho, 0.1, "lag")
    assert late["verdict"] == "not confirmed"
    exact = verdicts.ramp_tracking(t, r, r, xi, rho, 0.1, "lag")   # no lag: not the loop
    assert exact["verdict"] == "not confirmed"
    wrong_xi = verdicts.ramp_tracking(t, (1 - rho) * r, r, 2 * xi, rho, 0.1, "lag")
    assert wrong_xi["verdict"] == "not confirmed"
    w = np.array([0.5, 0.75, 1.25, 1.5])            # per-well references: xi_i = rho w_i r
    weighted = verdicts.ramp_tracking(t, (1 - rho) * r, r, w * xi, rho, 0.1, "lag",
                                      well_weights=w)
    assert weighted["verdict"] == "confirmed"
    assert verdicts.ramp_tracking(t, (1 - rho) * r, r, xi, rho, 0.1, "lag",
                                  well_weights=w)["verdict"] == "not confirmed"


def test_stop_monitor(paper):
    stop = estimate_error_stop(paper, 1e-3)
    n = paper.n
    z = np.zeros(3 * n + 10)
    slip = paper.initial_slip.copy()
    assert stop(0.0, slip, slip, slip, z) is None
    slip[7] += 2e-3
    reason = stop(86400.0, slip, slip, slip, z)
    assert "element 7" in reason and "0.002" in reason


def test_controller_starts_from_the_given_estimate(paper):
    from sim.controllers import build_closed_loop

    err = perturbations.initial_estimate(paper, 1e-6)
    loop = build_closed_loop(paper, "actuated", observer=True, initial_estimate=err.estimate())
    z = loop.controller.initial_state()
    np.testing.assert_array_equal(z[:3 * paper.n], err.estimate())
    with pytest.raises(ValueError, match="only an observer-fed law"):
        build_closed_loop(paper, "actuated", initial_estimate=err.estimate())


@pytest.mark.parametrize("option", ["asymmetry=1.5", "initial_estimate_error=-1e-6"])
def test_bad_perturbation_exits_2(tmp_path, capsys, option):
    from experiments.__main__ import main

    code = main(["controlled", "--set", option, "--out", str(tmp_path / "o"), "--no-cache",
                 "--no-figures"])
    assert code == 2
    assert option.split("=")[0] in capsys.readouterr().err


def test_help_lists_the_perturbations(capsys):
    from experiments.__main__ import main

    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for key in ("initial_estimate_error", "asymmetry", "sensor_noise", "stop_slip_error"):
        assert key in out


def test_stop_threshold_ends_the_run(paper):
    """A start error above the stop threshold ends the run after its first step (25 noisy
    sensors: the noise of each enters the verdict's floors)."""
    from experiments import controlled
    from experiments.runner import RunContext

    patches = load_parameters("paper_fault_patch_sensors.toml")

    opts = controlled.options(quick=True)
    opts.update({"t_end_days": 1.0, "initial_estimate_error": 1e-6, "asymmetry": 0.05,
                 "stop_slip_error": 1e-6, "sensor_noise": True})
    res, extras = controlled.closed_loop(patches, opts, RunContext(), sensors=paper)
    assert res.status == "stopped"
    assert "passed the stop threshold" in res.message
    assert res.t[-1] < 86400.0
    assert extras["initial_estimate"]["mode_antisymmetric_share"] > 0.99
    assert len(extras["sensor_noise_std"]) == patches.m
    summary = controlled.summarize(patches, {"closed_loop": res}, extras, opts)
    observer = summary["verdicts"]["observer_error"]
    assert observer["initial_slip_error_m"] == pytest.approx(1e-6)
    assert observer["slip_rate_envelope"]["floor"] > 3 * perturbations.DEFAULT_NOISE_STD


def test_discrimination_quick_confirms_every_prediction(tmp_path):
    """End to end (about a minute): the paper's design stops, the certified one holds."""
    from experiments import registry
    from experiments.runner import run

    out = run(registry.get("observer_discrimination"), None, out=tmp_path / "d", quick=True,
              use_cache=False, write_figures=True)
    v = out.summary["verdicts"]
    assert v["prediction_paper_fault"]["status"] == "stopped"
    assert v["prediction_paper_fault_patch_sensors"]["status"] == "success"
    assert out.confirmed
    assert (tmp_path / "d" / "fig_discrimination.png").exists()


def test_asymmetry_refuses_a_set_changed_behind_its_document():
    """The perturbed set is re-parsed from params.raw: a dataclasses.replace change would be
    lost without a word, so it is refused, naming the field."""
    import dataclasses

    gnss = load_parameters("paper_fault_boreholes.toml")
    changed = dataclasses.replace(gnss, diffusion=2.0 * gnss.diffusion)
    with pytest.raises(ValueError, match="diffusion differs from its document"):
        perturbations.asymmetric_parameters(changed, 0.01, seed=0)
    assert perturbations.asymmetric_parameters(changed, 0.0, seed=0) is changed
