"""Cross-check of the two exact integrators on short windows of the paper fault (issue 4).

The event-driven Radau run (tight tolerances) is the reference; the Moreau-Jean time-stepping
run is compared with it at the event-driven output times by the functions of
``benchmarks/bench_cross_check.py`` (the benchmark prints the same comparison on the full
windows).  The bounds are the measured differences with a margin of about 3, and each test
also checks that the compared quantity moved by far more than its bound.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from bench_cross_check import EVENTS_CONTROL, compare_control, compare_earthquake

from passivity_cert import load_parameters


@pytest.fixture(scope="module")
def params():
    return load_parameters()


def test_earthquake_nucleation_agrees_and_converges(params):
    """First 5 s of the uncontrolled earthquake from u(0) = (1 + 1e-5) u*.

    Measured (event-driven rtol 1e-8; its own error against rtol 1e-10 is ~1e-12 m): the
    largest element slip at 5 s is 8.2e-3 m, peak slip rate 1.1e-2 m/s.  Time-stepping at
    rtol 1e-4: max |slip difference| 3.4e-4 m, mean 2.1e-5 m, mean-slip difference at 5 s
    1.1e-4 m, max velocity difference 4.4e-4 m/s; at rtol 1e-3: 1.1e-3 m max slip difference.
    The scheme is first order and step doubling makes h ~ sqrt(rtol), so the difference shrinks
    by about sqrt(10) = 3.2 per decade of rtol (measured 3.2).
    """
    ev, loose, tight = compare_earthquake(
        params, 5.0, {"rtol": 1e-8, "atol": 1e-11},
        [{"rtol": 1e-3, "atol": 1e-7}, {"rtol": 1e-4, "atol": 1e-8}])
    assert [r.result.status for r in (ev, loose, tight)] == ["success"] * 3
    assert ev.moved > 5e-3  # the nucleation moved the fault by millimetres
    d = tight.difference
    assert d.max_slip < 1e-3
    assert d.max_slip < 0.15 * ev.moved
    assert d.mean_slip < 7e-5
    assert d.mean_slip_end < 3e-4
    assert d.max_velocity < 1.5e-3
    assert loose.difference.max_slip / d.max_slip > 2.5  # converges at the expected order


def test_actuated_control_first_seconds_agree(params):
    """Full-state actuated law (eqs. pinfnom + pinf, actdyn) from x(0) = 0 on [0, 1.17] s.

    The plant stays stuck (the event-driven run's first slip is at 1.1760 s); what moves is the
    controller: the integral state xi ~ t^3 drives the fault pressure p from 0 to 2.303e-10 Pa
    (measured, event-driven).  Time-stepping applies the pressure of its joint-step Newton
    iterate, accurate to ``newton_tol`` x max sigma' (= 4.3e-12 Pa at newton_tol = 1e-19):
    measured final difference 2.4e-12 Pa, 1 % of p.  At the default newton_tol = 1e-7 (4.3 Pa)
    the applied pressure stays exactly 0 while the actuator state moves, and this test fails.
    """
    newton_tol = 1e-19
    ev, ts = compare_control(params, "actuated", 1.17, EVENTS_CONTROL,
                             [{"rtol": 1e-5, "atol": 1e-9, "h0": 1e-3,
                               "newton_tol": newton_tol}],
                             wall_cap=60.0, max_events=100)
    assert ev.stopped == "" and ts.result.status == "success"
    assert ev.result.t[-1] == pytest.approx(1.17)
    assert ev.transitions == 0 and ts.transitions == 0
    assert np.all(ev.result.modes[-1] == 0) and np.all(ts.result.modes[-1] == 0)
    assert ts.difference.max_slip == 0.0 and ts.difference.max_velocity == 0.0
    bound = newton_tol * np.max(params.normal_stress)
    p_ev = ev.result.pressure[-1]
    assert np.all(p_ev > 20 * bound)  # the pressure moved by far more than the bound
    assert ts.difference.pressure_end < bound
