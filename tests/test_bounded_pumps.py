"""The buildable design's pumps hold their bounds from a perturbed start (issue 21, item 5).

``paper_fault_boreholes.toml`` puts its wells 150 m from the fault (C_h = 0.648 m^2/s over
(150 m)^2 = 2.88e-5 1/s).  With the paper's 1.5 km (C_h = 2.88e-7, 40 days) the law's
feed-forward C_h^-1 dp_bar/dt of eq. (pinfnom) asks the upper wells for -24 MPa in the
observer's first step (bounds -3 MPa): the same first day of the same perturbed start tells the
two actuators apart.
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments import controlled
from experiments.runner import RunContext
from passivity_cert.model.parameters import apply_overrides, load_parameters, parameters_from_dict

PERTURBED = {"initial_estimate_error": 1e-9, "asymmetry": 0.01}
"""The perturbed start of the README's command (seed 0)."""

PAPER_DIFFUSION = 2.88e-7
"""The paper's C_h (1/s): injection 1.5 km from the fault."""


def _first_day(params):
    opts = controlled.options(quick=False)
    opts.update({**PERTURBED, "t_end_days": 1.0})
    res, extras = controlled.closed_loop(params, opts, RunContext())
    assert res.status == "success", res.message
    return controlled.summarize(params, {"closed_loop": res}, extras, opts)["verdicts"]


@pytest.fixture(scope="module")
def boreholes():
    return load_parameters("paper_fault_boreholes.toml")


def test_wells_150_m_from_the_fault(boreholes):
    np.testing.assert_allclose(boreholes.diffusion, 0.648 / 150.0**2 * np.eye(boreholes.q),
                               rtol=1e-15, atol=0)


def test_the_shipped_actuator_holds_the_pumps(boreholes):
    wells = _first_day(boreholes)["assumption_well_pressure_bounds"]
    assert wells["verdict"] == "confirmed", wells
    assert wells["violations"] == 0
    assert wells["min_Pa"] >= np.min(boreholes.well_pressure_min)


def test_the_papers_40_day_actuator_breaks_them(boreholes):
    # through the document, as --param does: the perturbed set is re-parsed from it
    raw = apply_overrides(boreholes.raw, {
        "actuation.diffusion": (PAPER_DIFFUSION * np.eye(boreholes.q)).tolist()})
    slow = parameters_from_dict(raw, boreholes.source)
    wells = _first_day(slow)["assumption_well_pressure_bounds"]
    assert wells["verdict"] == "not confirmed"
    assert wells["first_violation_day"] < 1e-4
    assert wells["min_Pa"] < -2e7


def test_readme_perturbed_run_confirms_every_verdict(tmp_path):
    """Item 5's command end to end: 360 days from the perturbed start, exit 0."""
    from experiments.__main__ import main

    code = main(["controlled", "--params", "paper_fault_boreholes.toml",
                 "--set", "initial_estimate_error=1e-9", "--set", "asymmetry=0.01",
                 "--out", str(tmp_path / "o"), "--no-cache", "--no-figures"])
    assert code == 0
