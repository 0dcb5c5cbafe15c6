"""Cross-check of the two exact integrators on windows of the paper fault (issue 4).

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

from bench_cross_check import (
    DAY,
    EVENTS_CONTROL,
    EVENTS_THEOREM1,
    THEOREM1_NEWTON_TOL,
    compare_control,
    compare_earthquake,
    compare_theorem1,
)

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


def test_theorem1_first_day_of_control_agrees_and_converges(params):
    """The first day of eq. (p) (Theorem 1) from u(0) = (1 + 1e-5) u*: the earthquake is held.

    Measured (event-driven rtol 1e-9, 422 steps, 3 s): 80 elements stick within 8 ms, the
    other 20 creep to rest (16 of them still at 1e-10 m/s at 30 s, the last sticks at 145 s),
    largest element slip 4.7e-7 m, mean slip 3.158e-8 m, final pressures -200 / -431.5 Pa.
    Time-stepping with newton_tol = 1e-10: at rtol 1e-4 max |slip difference| 2.2e-8 m,
    mean-slip difference at the end 5.6e-12 m, pressures 0.12 Pa; at rtol 1e-5: 3.2e-9 m,
    6.4e-13 m, 1.2e-2 Pa.  At the default newton_tol (7.5 Pa, above the ~1e-2 Pa that the
    creeping elements contribute to p) the mean slip misses by 1.0e-10 m, 160x more.
    """
    nt = THEOREM1_NEWTON_TOL
    ev, loose, tight, default = compare_theorem1(
        params, DAY, EVENTS_THEOREM1,
        [{"rtol": 1e-4, "atol": 1e-8, "newton_tol": nt},
         {"rtol": 1e-5, "atol": 1e-9, "newton_tol": nt}, {"rtol": 1e-5, "atol": 1e-9}])
    runs = (ev, loose, tight, default)
    assert [r.result.status for r in runs] == ["success"] * 4
    assert all(r.result.t[-1] == pytest.approx(DAY) for r in runs)
    assert all(np.all(r.result.modes[-1] == 0) for r in runs)  # held for the rest of the day
    assert ev.moved > 4e-7
    d = tight.difference
    assert d.max_slip < 1e-8
    assert d.mean_slip_end < 2e-12
    assert d.pressure_end < 0.05
    assert loose.difference.max_slip / d.max_slip > 3  # converges in rtol
    assert default.difference.mean_slip_end > 30 * d.mean_slip_end  # the Newton floor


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
