"""Experiments: each verdict decided on simulated trajectories, the CLI, the cache.

The quick variants run in the default suite (a shared cache under pytest's base temp lets
tests/test_figures.py reuse them); the full runs are ``slow``.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from experiments import analysis, cache, registry, verdicts
from experiments.__main__ import main as experiments_main
from experiments.runner import jsonable, run
from experiments.uncontrolled import growth_rate
from passivity_cert.model.parameters import load_parameters

# Mean slip of the uncontrolled earthquake, measured on 2026-12-14 with the full variant
# (`python -m experiments uncontrolled`: event-driven Radau, rtol 1e-8, 60 s): 0.237044 m.
# The research group's own model gives 0.237 m (issue 5).  The slow test recomputes it.
CONVERGED_MEAN_SLIP = 0.237044



@pytest.fixture(scope="session")
def shared_cache():
    """Content-hash cache shared with tests/test_figures.py (and later sessions): an entry is
    reused only for identical parameters, options and code."""
    return cache.temp_cache_root()


@pytest.fixture(scope="session")
def quick(shared_cache, tmp_path_factory):
    """Run (once per session) the quick variant of an experiment."""
    done = {}

    def get(name):
        if name not in done:
            out = tmp_path_factory.mktemp(name)
            done[name] = run(registry.get(name), quick=True, out=out, cache_root=shared_cache)
        return done[name]

    return get


@pytest.fixture(scope="module")
def paper():
    return load_parameters()


# ------------------------------------------------------------------ helpers on known arrays
def test_released_state_overloads_every_element_by_the_same_fraction(paper):
    _, u, v = analysis.released_state(paper, 1e-5)
    np.testing.assert_array_equal(v, 0.0)
    force = -paper.stiffness @ u
    np.testing.assert_allclose(force / paper.equilibrium_friction, 1 + 1e-5, rtol=1e-9)
    with pytest.raises(ValueError, match="perturbation"):
        analysis.released_state(paper, 0.0)


def test_growth_rate_and_window_on_an_exponential():
    t = np.linspace(0.0, 10.0, 41)
    v = 1e-7 * np.exp(1.5 * t)[:, None] * np.ones((1, 3))
    assert growth_rate(t, v) == pytest.approx(1.5, rel=1e-12)
    w = analysis.event_window(t, v, rate=1e-3)
    assert w.onset_s == pytest.approx(np.log(1e4) / 1.5, rel=1e-12)


def test_moment_magnitude_closed_form():
    m0, mw = analysis.moment_magnitude(np.full(100, 0.2), area=9e4, shear=3e10)
    assert m0 == pytest.approx(3e10 * 0.2 * 9e6)
    assert mw == pytest.approx(2 / 3 * (np.log10(5.4e16) - 9.1))


def test_paper_fault_element_area_and_growth_rate(paper):
    assert analysis.element_area(paper) == pytest.approx(3000.0 * 3000.0 / 100)
    assert analysis.shear_modulus(paper) == pytest.approx(30e9)
    assert analysis.linear_growth_rate(paper) > 0  # the paper fault is unstable (six modes)


def test_mirror_split_antisymmetric_part_is_invisible_to_the_sensor(paper):
    rng = np.random.default_rng(1)
    values = rng.normal(size=(3, paper.n))
    sym, anti = analysis.mirror_split(paper, values)
    np.testing.assert_allclose(sym + anti, values)
    np.testing.assert_allclose(anti @ paper.output.T, 0.0, atol=1e-15)
    np.testing.assert_allclose(analysis.mirror_split(paper, sym)[1], 0.0, atol=1e-15)
    assert np.linalg.norm(anti) > 0.1 * np.linalg.norm(values)


def test_verdict_helpers_catch_violations():
    t = np.arange(5.0)
    ok = verdicts.non_increasing(t, np.array([4.0, 3.0, 3.0, 1.0, 0.5]), 1e-9, "V")
    bad = verdicts.non_increasing(t, np.array([4.0, 3.0, 3.5, 1.0, 0.5]), 1e-9, "V")
    assert ok["verdict"] == "confirmed" and bad["verdict"] == "not confirmed"
    assert bad["max_rise"] == pytest.approx(0.5) and bad["max_rise_time_s"] == 2.0
    neg = verdicts.nonnegative(t, np.array([0.0, 1.0, -1e-3, 2.0, 0.0]), np.ones(5), 1e-6, "p")
    assert neg["verdict"] == "not confirmed" and neg["points_negative"] == 1
    u = np.column_stack([2e-8 * t, 1e-8 * t])
    tr = verdicts.tracking(t, u, np.array([[0.5, 0.5]]), 1.5e-8, 0.5, 1e-6, "track")
    assert tr["verdict"] == "confirmed"
    assert tr["tracking_error_max"] == pytest.approx(0.0, abs=1e-20)


def test_cache_key_changes_with_parameters_and_options(paper):
    base = cache.content_key("x", paper, {"t_end": 1.0})
    assert base == cache.content_key("x", load_parameters(), {"t_end": 1.0})
    assert base != cache.content_key("x", paper, {"t_end": 2.0})
    other = load_parameters("experiments/data/paper_gains_as_si.toml")
    assert cache.parameter_digest(other) != cache.parameter_digest(paper)


def test_code_version_covers_the_numbers_not_the_drawing(monkeypatch, tmp_path):
    """Editing a computing module changes the key; the drawing-only helpers do not."""
    assert "experiments/figures.py" in cache.DRAWING_ONLY
    package = tmp_path / "fake_results_pkg"
    package.mkdir()
    for name in ("__init__.py", "model.py", "figures.py"):
        (package / name).write_text("x = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cache, "DRAWING_ONLY", frozenset({"fake_results_pkg/figures.py"}))
    before = cache.code_version(("fake_results_pkg",))
    (package / "figures.py").write_text("x = 2\n")
    assert cache.code_version(("fake_results_pkg",)) == before
    (package / "model.py").write_text("x = 2\n")
    assert cache.code_version(("fake_results_pkg",)) != before


def test_default_cache_root_is_per_user_and_overridable(monkeypatch, tmp_path):
    """Not ./results/.cache of the working directory: $EXPERIMENTS_CACHE, else
    $XDG_CACHE_HOME/passivity-cert (an absolute one), else ~/.cache/passivity-cert."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.chdir(tmp_path)
    assert cache.default_cache_root() == tmp_path / "home" / ".cache" / "passivity-cert"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")
    assert cache.default_cache_root() == tmp_path / "home" / ".cache" / "passivity-cert"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.default_cache_root() == tmp_path / "xdg" / "passivity-cert"
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "mine"))
    assert cache.default_cache_root() == tmp_path / "mine"
    assert cache.cache_dir_for("k") == tmp_path / "mine" / "k"


def test_jsonable_handles_numpy_and_nonfinite():
    out = jsonable({"a": np.float64(1.5), "b": np.arange(2), "c": float("nan"),
                    "d": np.bool_(True)})
    assert json.loads(json.dumps(out)) == {"a": 1.5, "b": [0, 1], "c": None, "d": True}


# ---------------------------------------------------------------------------------- the CLI
def test_cli_rejects_bad_input(tmp_path, capsys):
    assert experiments_main(["earthquake"]) == 2
    assert "unknown name 'earthquake'" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert experiments_main(["uncontrolled", "--params", str(bad), "--out",
                             str(tmp_path / "o")]) == 2
    assert "name: expected a string" in capsys.readouterr().err
    assert experiments_main(["uncontrolled", "--params", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert experiments_main(["controlled", "--quick", "--param", "observer.eps=0.1"]) == 2
    assert "observer.eps: unknown key" in capsys.readouterr().err
    assert experiments_main(["controlled", "--quick", "--param", "observer.epsilon=0"]) == 2
    assert "observer.epsilon: expected a positive number" in capsys.readouterr().err
    assert experiments_main(["controlled", "--quick", "--set", "observer"]) == 2
    assert "--set: expected KEY=VALUE" in capsys.readouterr().err


# ------------------------------------------------------------------------------ uncontrolled
def test_uncontrolled_quick_earthquake(quick, paper):
    out = quick("uncontrolled")
    s = out.summary
    assert s["status"] == "success" and s["all_confirmed"]
    # within 10 % of the model's converged mean slip (see CONVERGED_MEAN_SLIP)
    assert s["mean_slip"] == pytest.approx(CONVERGED_MEAN_SLIP, rel=0.10)
    # instability onset: the nucleation grows at the linearised rate (within 10 %)
    nuc = s["verdicts"]["nucleation_rate"]
    assert nuc["measured_per_s"] == pytest.approx(analysis.linear_growth_rate(paper), rel=0.10)
    # seismic: peak element rate about 0.12 m/s, three orders above the aseismic bound
    assert 0.05 < s["peak_element_slip_rate"] < 0.3
    assert s["event"]["onset_s"] < 15.0 and s["event"]["end_s"] < 30.0
    assert 4.9 < s["moment_magnitude"] < 5.4
    saved = json.loads((out.out_dir / "summary.json").read_text())
    assert saved["mean_slip"] == pytest.approx(s["mean_slip"])
    assert (out.out_dir / "earthquake.npz").exists()


def test_uncontrolled_cache_is_reused(quick, shared_cache, tmp_path, monkeypatch):
    from sim.result import SimulationResult

    first = quick("uncontrolled")
    saved = []
    save = SimulationResult.save
    monkeypatch.setattr(SimulationResult, "save",
                        lambda self, path: saved.append(path) or save(self, path))
    again = run(registry.get("uncontrolled"), quick=True, out=tmp_path, cache_root=shared_cache,
                write_figures=False)
    assert again.cached
    np.testing.assert_array_equal(again.results["earthquake"].slip,
                                  first.results["earthquake"].slip)
    # the output's result files are the cache entry's, copied (a large trajectory is not
    # compressed a second time), and they load
    assert saved == []
    entry = cache.cache_dir_for(again.summary["cache_key"], shared_cache)
    for suffix in (".npz", ".json"):
        assert ((tmp_path / f"earthquake{suffix}").read_bytes()
                == (entry / f"earthquake{suffix}").read_bytes())
    np.testing.assert_array_equal(SimulationResult.load(tmp_path / "earthquake.npz").slip,
                                  first.results["earthquake"].slip)


@pytest.mark.slow
def test_uncontrolled_converged_mean_slip(quick, tmp_path):
    """The quick event against a tighter, longer run of the same model (rtol 1e-10, 60 s)."""
    from experiments.runner import integrate
    from sim.system import FrictionSystem

    p = load_parameters()
    tight = integrate(FrictionSystem.from_parameters(p), (0.0, 60.0),
                      analysis.released_state(p), method="events", rtol=1e-10, atol=1e-13)
    converged = float(np.mean(tight.slip[-1] - tight.slip[0]))
    assert quick("uncontrolled").summary["mean_slip"] == pytest.approx(converged, rel=0.10)
    assert converged == pytest.approx(CONVERGED_MEAN_SLIP, rel=1e-3)


# ---------------------------------------------------------------------------- stabilization
def test_stabilization_quick_confirms_theorem1(quick, paper):
    out = quick("stabilization")
    s = out.summary
    assert s["status"] == "success"
    for name in ("storage_non_increasing", "passivity_map_nonnegative", "domain_E_reached",
                 "applied_pressure_is_eq_p"):
        assert s["verdicts"][name]["verdict"] == "confirmed", name
    # V(0) in closed form: x1 = x3 = 0, x2 = 1e-5 u*, so V(0) = 1/2 1e-10 u*^T K u*
    u_star = analysis.equilibrium_displacement(paper)
    v0 = 0.5 * 1e-10 * u_star @ paper.stiffness @ u_star
    assert s["verdicts"]["storage_non_increasing"]["initial"] == pytest.approx(v0, rel=1e-9)
    # the control holds the fault: slip rates stay six orders below the earthquake's
    assert s["max_slip_rate"] < 1e-6 and s["final_mean_slip"] < 1e-6


# -------------------------------------------------------------------- certify_then_simulate
def test_certify_then_simulate_shows_what_goes_wrong(quick):
    s = quick("certify_then_simulate").summary
    assert s["parameters"]["name"] == "paper_gains_as_si"
    assert not s["certified"]
    assert "cond1_lambda_delta" in [c["id"] for c in s["failed_checks"]]
    claims = s["claims"]
    assert not claims["lemma1_passivity_map"]["certified"]
    assert not claims["lemma1_passivity_map"]["held"]  # e2^T y2 < 0 on the trajectory
    assert not claims["no_earthquake"]["held"]
    assert s["peak_slip_rate"] > 0.05  # the earthquake happens anyway
    assert s["trajectory"]["passivity_map_nonnegative"]["points_negative"] > 0
    assert s["verdicts"]["certificate_consistent"]["verdict"] == "confirmed"


# ------------------------------------------------------------------------------- regulation
def test_regulation_quick_residual_is_the_ramp_error(quick, paper):
    """Theorem 2 under a constant r3: the error stays bounded but does not go to zero; it is
    the integral action's ramp error r3 lambda_delta / (lambda_xi + lambda_delta)."""
    s = quick("regulation").summary
    assert s["status"] == "success"
    assert s["r3_m_per_s"] == pytest.approx(1.875 * paper.d_max / paper.t_op)
    assert s["r3_relative_variation"] < 1e-7
    v = s["verdicts"]
    assert v["tracking_bounded"]["verdict"] == "confirmed"
    assert v["residual_error_explained"]["verdict"] == "confirmed"
    assert v["tracking_to_zero"]["verdict"] == "not confirmed"
    rel = paper.lambda_delta / (paper.lambda_xi + paper.lambda_delta)
    assert v["tracking_bounded"]["tracking_error_relative"] == pytest.approx(rel, rel=0.05)
    assert s["max_slip_rate"] < 1e-4  # aseismic


# ------------------------------------------------------------------------------- controlled
def _controlled_window_checks(s):
    assert s["status"] == "success"
    assert s["verdicts"]["aseismic"]["verdict"] == "confirmed"
    assert s["max_slip_rate"] < 1e-4
    assert s["final_reference_m"] > 0
    assert s["final_mean_slip"] > 0.5 * s["final_reference_m"]  # tracking has started
    assert abs(s["final_mean_slip_error_m"]) < 0.5 * s["final_reference_m"]
    assert s["stress_clamped_steps"] == 0


def test_controlled_quick_window_full_state(tmp_path):
    """The first two days of the paper's loop (actuator, integral action, eqs. pinfnom + pinf)
    fed by the true state: the fault starts to follow r(t) and stays aseismic."""
    out = run(registry.get("controlled"), quick=True, out=tmp_path, write_figures=False,
              cache_root=cache.temp_cache_root(), overrides={"observer": False})
    assert out.summary["feedback"] == "full state (no observer)"
    _controlled_window_checks(out.summary)


def test_controlled_quick_window_with_observer(quick):
    """The same two days with the high-gain observer (the paper's loop, default epsilon)."""
    s = quick("controlled").summary
    assert s["feedback"] == "high-gain observer"
    _controlled_window_checks(s)
    assert s["final_mean_slip_estimate_m"] == pytest.approx(s["final_mean_slip"], rel=0.01)


def test_paper_epsilon_lets_the_estimate_slide_while_the_fault_stays_stuck(paper, tmp_path):
    """docs/paper_notes.md #26: with the paper's epsilon = 0.1 the estimate follows r(t) on its
    own while the real fault does not move (20 days); the default epsilon tracks."""
    eps = dataclasses.replace(paper, epsilon=0.1)
    s = run(registry.get("controlled"), eps, quick=True, out=tmp_path, write_figures=False,
            cache_root=cache.temp_cache_root(), overrides={"t_end_days": 20.0}).summary
    r = s["final_reference_m"]
    assert r == pytest.approx(7.875e-4, rel=1e-3)
    assert s["final_mean_slip_estimate_m"] == pytest.approx(r, rel=0.02)
    assert s["final_mean_slip"] < 1e-3 * r
    assert s["verdicts"]["tracking"]["verdict"] == "not confirmed"
    assert s["verdicts"]["observer_error"]["verdict"] == "not confirmed"


def test_controlled_full_run_paper_result(tmp_path):
    """The 360-day run of the paper's design (not certified): the mean slip reaches d_max =
    0.5 m with no seismic slip, while the whole-run verdicts show what the certificate said
    (docs/experiments.md, "Whole-run observer verdict"): the estimate loses the fault in slip
    (0.111 m at day 96) and the mean slip leaves its predicted lag (0.60 mm at day 108)."""
    s = run(registry.get("controlled"), out=tmp_path, write_figures=False).summary
    assert s["status"] == "success"
    assert s["feedback"] == "high-gain observer"
    assert s["verdicts"]["aseismic"]["verdict"] == "confirmed"
    observer = s["verdicts"]["observer_error"]
    assert observer["verdict"] == "not confirmed"
    assert observer["slip_rate_envelope"]["verdict"] == "not confirmed"
    assert observer["max_slip_error_m"] > 10 * observer["slip_error_bound_m"]
    assert 80 < observer["max_slip_error_day"] < 110
    tracking = s["verdicts"]["tracking"]
    assert tracking["verdict"] == "not confirmed"
    assert tracking["max_deviation_m"] > tracking["tolerance_m"]
    assert s["final_mean_slip"] == pytest.approx(0.5, rel=0.02)
    assert 1e6 < s["max_fault_pressure_Pa"] < 2e7  # a few MPa
