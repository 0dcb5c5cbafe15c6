"""Verdicts of the theorems on trajectories: each one fails where the physics says it must.

``domain_reached`` (Theorem 1: x3 -> 0) and ``non_increasing`` (the storage V never rises beyond
the integrator's tolerance) are decided on saved points; closed-form trajectories of one block
under Coulomb friction are the oracle.
"""

import numpy as np
import pytest

from experiments.verdicts import domain_reached, non_increasing

M, F_K = 2.0, 3.0       # kg/m^2, Pa: kinetic friction of one block


def sliding_to_rest(v0: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A block launched at v0 decelerates at F_k/m and sticks at t* = m v0 / F_k."""
    v = np.maximum(v0 - F_K / M * t, 0.0)
    return v[:, None], (v > 0).astype(np.int8)[:, None]


def released_from_rest(force: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A block at rest at t = 0, pushed by force > F_k: v = (force - F_k)/m t, at rest only at
    the start (the Theorem 1 runs start at rest too)."""
    v = (force - F_K) / M * t
    return v[:, None], (v > 0).astype(np.int8)[:, None]


def test_domain_not_reached_by_a_trajectory_at_rest_only_at_the_start():
    t = np.linspace(0.0, 10.0, 101)
    v, modes = released_from_rest(5.0, t)
    out = domain_reached(t, v, modes, 1e-9, "x3 -> 0")
    assert v[0, 0] == 0.0                              # at rest at the start ...
    assert out["verdict"] == "not confirmed"          # ... but not at the end
    assert out["final_max_slip_rate"] == pytest.approx(10.0)
    assert out["settled_time_s"] is None and out["elements_not_stuck_at_end"] == 1


def test_domain_reached_after_sticking_and_the_settling_time():
    t = np.linspace(0.0, 10.0, 101)
    v, modes = sliding_to_rest(6.0, t)                  # t* = 2 * 6 / 3 = 4 s
    out = domain_reached(t, v, modes, 1e-9, "x3 -> 0")
    assert out["verdict"] == "confirmed" and out["all_stuck_at_end"]
    assert out["settled_time_s"] == pytest.approx(4.0)
    # the same trajectory cut before it sticks has not reached E
    early = t <= 3.0
    assert domain_reached(t[early], v[early], modes[early], 1e-9, "x3 -> 0")["verdict"] \
        == "not confirmed"


def storage(t: np.ndarray) -> np.ndarray:
    """V = m v^2 / 2 of the decelerating block: 9 J/m^2 at t = 0, 0 from t* = 2 s on."""
    v, _ = sliding_to_rest(3.0, t)
    return 0.5 * M * v[:, 0] ** 2


@pytest.mark.parametrize(("rise", "verdict"), [(0.5, "confirmed"), (1.0, "confirmed"),
                                               (2.0, "not confirmed"), (50.0, "not confirmed")])
def test_non_increasing_tolerance_is_relative_to_the_maximum(rise, verdict):
    """A spurious rise of rise x rel_tol x max V at t = 3 s, after the block stuck: allowed up
    to the tolerance, rejected beyond (a tolerance 1000 times larger would accept 2x, 50x)."""
    t = np.linspace(0.0, 4.0, 41)
    values = storage(t)
    rel_tol = 1e-6
    bump = rise * rel_tol * 9.0
    values[30:] += bump
    out = non_increasing(t, values, rel_tol, "V non-increasing")
    assert out["verdict"] == verdict
    assert out["max_rise"] == pytest.approx(bump, rel=1e-9)
    assert out["max_rise_time_s"] == pytest.approx(3.0)
    assert out["max_rise_relative"] == pytest.approx(rise * rel_tol, rel=1e-9)
    assert out["initial"] == 9.0 and out["final"] == pytest.approx(bump)
