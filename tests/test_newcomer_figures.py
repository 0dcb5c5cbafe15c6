"""Figures a new user can read (issue 19, D6 and the figure notes), checked through their
data: V_p on a log axis fitted to the data, the notes of fig_x, sweep axis labels with units,
captions of quick runs."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from experiments import controlled, figures
from experiments.sweep import figures as sweep_figures
from experiments.sweep.spec import load_spec
from passivity_cert.model.fault import FaultSpec
from passivity_cert.model.parameters import SECTIONS

DAY = 86400.0


@pytest.fixture
def drawn(monkeypatch):
    """The figures passed to ``save`` (kept open for inspection)."""
    kept: list[plt.Figure] = []

    def keep(fig, out_dir, stem):
        kept.append(fig)
        return [Path(out_dir) / f"{stem}.png"]

    monkeypatch.setattr(controlled, "save", keep)
    monkeypatch.setattr(figures, "save", keep)
    yield kept
    for fig in kept:
        plt.close(fig)


def _loop(t: np.ndarray, ptilde: np.ndarray):
    """A two-well run whose p - p_bar is ``ptilde`` (C_h = I / s: V_p = |p~|^2 / 2)."""
    q = ptilde.shape[1]
    zeros = np.zeros((t.size, 2))
    s = {"p": ptilde, "p_bar": np.zeros_like(ptilde), "rdot": np.zeros(t.size),
         "x2": zeros, "c_t": np.ones((q, 2))}
    verdict = {"verdict": "confirmed"}
    summary = {"options": {"observer": True},
               "verdicts": {"pressure_error": verdict, "tracking": verdict, "aseismic": verdict}}
    return SimpleNamespace(diffusion=np.eye(q)), SimpleNamespace(t=t), s, summary


def test_theorem3_v_p_is_drawn_as_it_is_on_the_log_axis(drawn, tmp_path):
    """D6: a 1e25 spike at the end does not flatten V_p to a floor; the unit is on the axis."""
    t = np.linspace(0.0, 360.0, 361) * DAY
    ptilde = np.zeros((t.size, 2))
    ptilde[1:, 0] = 1e-3 * np.exp(np.linspace(0.0, 5.0, t.size - 1))   # V_p from 5e-7
    ptilde[-1, 0] = 5e12                                                 # V_p 1.25e25
    params, res, s, summary = _loop(t, ptilde)
    controlled.theorem3_figure(params, res, s, summary, tmp_path)
    ax = drawn[0].axes[0]
    line = ax.lines[0]
    v_p = 0.5 * ptilde[:, 0] ** 2
    np.testing.assert_allclose(np.asarray(line.get_ydata())[1:], v_p[1:], rtol=1e-12)
    assert np.isnan(line.get_ydata()[0])                # V_p(0) = 0: left out, and said so
    assert ax.get_ylim()[0] <= v_p[1] and ax.get_ylim()[1] >= v_p[-1]
    assert "Pa$^2$ s" in ax.get_ylabel()
    assert "V_p <= 0 at 1 of 361 samples" in ax.get_title()


def test_fig_x_says_which_verdicts_were_not_confirmed():
    summary = {"verdicts": {
        "aseismic": {"verdict": "confirmed"},
        "assumption_effective_stress": {"verdict": "not confirmed",
                                        "first_violation_day": 206.04},
        "assumption_friction_positive": {"verdict": "not confirmed",
                                         "first_violation_day": 212.7},
        "pressure_error": {"verdict": "not confirmed"}}}
    assert figures.unconfirmed_note(summary) == (
        "NOT confirmed on this run (3): effective_stress (day 206), the fault opens "
        "(friction_positive) (day 212.7), pressure_error")
    assert figures.unconfirmed_note({"verdicts": {"a": {"verdict": "confirmed"}}}) == ""


def test_displacement_panel_does_not_repeat_the_slip(drawn, tmp_path):
    from passivity_cert.model.parameters import load_parameters

    params = load_parameters(Path(__file__).parent / "data" / "valid_two_block.toml")
    t = np.linspace(0.0, 10.0, 11)
    slip = np.outer(t, [1e-3, 2e-3]) + params.initial_slip
    u_star = np.linalg.solve(-params.stiffness, params.equilibrium_friction)
    same = SimpleNamespace(t=t, slip=slip, displacement=u_star + slip - params.initial_slip,
                           velocity=np.ones_like(slip) * 1e-3)
    figures.plot_states(params, same, tmp_path, "fig")
    middle = drawn[-1].axes[1]
    assert not middle.lines and "$x_2 = x_1$ to" in middle.texts[0].get_text()
    apart = SimpleNamespace(t=t, slip=slip, displacement=same.displacement + 1e-3,
                            velocity=same.velocity)
    figures.plot_states(params, apart, tmp_path, "fig")
    assert len(drawn[-1].axes[1].lines) == 2 and not drawn[-1].axes[1].texts


def test_every_sweepable_key_has_a_unit_and_the_figure_shows_it(tmp_path, monkeypatch):
    from experiments.sweep.units import UNITS, axis_label

    keys = {f"{s}.{k}" for s, ks in SECTIONS.items() for k in ks}
    keys |= {f"fault.{f.name}" for f in fields(FaultSpec)}
    assert keys == set(UNITS)
    assert axis_label("friction.d_c") == "friction.d_c [m]"
    assert axis_label("fault.nx") == "fault.nx"
    spec_path = tmp_path / "s.toml"
    spec_path.write_text('[axes]\n"friction.d_c" = [0.1, 0.2]\n'
                         '"fault.normal_stress_gradient" = [20e3, 30e3]\n'
                         '[run]\nexperiments = [{name = "uncontrolled", quick = true}]\n')
    spec = load_spec(spec_path)
    table = pd.DataFrame({"index": range(4), "status": ["ok"] * 4, "certified": [True] * 4,
                          "param.friction.d_c": [0.1, 0.1, 0.2, 0.2],
                          "param.fault.normal_stress_gradient": [20e3, 30e3] * 2,
                          "uncontrolled.seismic": [True, False, True, False]})
    kept = []
    monkeypatch.setattr(plt, "close", kept.append)
    sweep_figures.pair_figures(table, spec, tmp_path)
    ax = kept[0].axes[0]
    assert ax.get_xlabel() == "friction.d_c [m]"
    assert ax.get_ylabel() == "fault.normal_stress_gradient [Pa/m]"
    assert "never a counterexample" in ax.get_title()
    matplotlib.pyplot.close("all")


def test_quick_run_captions_give_the_quick_span():
    from paper_figs.build import caption

    assert "over 2 days" in caption("x", 2 * DAY, quick=True)
    assert "360 days" not in caption("x", 2 * DAY, quick=True)
    assert caption("x", 2 * DAY, quick=True).endswith("Quick run: 2 days simulated.")
    assert "over 360 days" in caption("x", 360 * DAY, quick=False)
    assert "Quick run" not in caption("x", 360 * DAY, quick=False)
    assert "run over 2 days" in caption("patch_sensors", 2 * DAY, quick=True)
    assert caption("Fr", None, quick=True).startswith("Fig. Fr")


def test_many_curves_are_rasterised_in_vector_output_few_stay_vector(tmp_path, monkeypatch):
    fig, (small, large) = plt.subplots(1, 2)
    values = np.arange(12.0).reshape(4, 3)
    figures.plot_series(small, np.arange(4.0), values, ["k"] * 3)
    monkeypatch.setattr(figures, "RASTER_VERTICES", values.size - 1)
    figures.plot_series(large, np.arange(4.0), values, ["k"] * 3)
    assert len(small.lines) == len(large.lines) == 3
    assert not any(line.get_rasterized() for line in small.lines)
    assert all(line.get_rasterized() for line in large.lines)
    fig.savefig(tmp_path / "mixed.pdf")
    plt.close(fig)
