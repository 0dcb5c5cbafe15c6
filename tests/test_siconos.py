"""Time-stepping against Siconos's own reference output and the closed form (Coulomb oscillator).

m x'' + k x = -F sign(x'), m = k = F = 1, x(0) = 12, x'(0) = 6.  Siconos integrates it as the
first-order system x' = A x + B lambda with the Euler-Moreau theta scheme (theta = 1/2,
h = 0.01, relay solved exactly); our theta step on (u, v) is the same scheme, so the file is
reproduced through ``sim.timestepping.integrate`` itself (fixed-step mode).
"""

import itertools
from pathlib import Path

import numpy as np
import pytest

from passivity_cert import Coulomb
from sim.system import FrictionSystem
from sim.timestepping import integrate

# tests/data/siconos_friction_oscillator/README.md: provenance (siconos-tutorials, Apache-2.0)
DATA = (Path(__file__).resolve().parent / "data" / "siconos_friction_oscillator"
        / "FrictionOscillator_ref_t_x_v_lambda.csv")
REST_X = 0.6821789367
REST_T = np.arctan(6.0 / 13.0) + 7.0 * np.pi   # 22.4235563507


def oscillator() -> FrictionSystem:
    return FrictionSystem([[1.0]], [[1.0]], [[0.0]], Coulomb(1.0), 1.0)


def test_rest_time_closed_form():
    assert REST_T == pytest.approx(22.4235563507, abs=1e-9)


def test_reproduces_siconos_reference_to_1e_10():
    ref = np.loadtxt(DATA, delimiter=",", comments="#")
    res = integrate(oscillator(), (0.0, ref[-1, 0]), (0.0, 12.0, 6.0), fixed_step=0.01,
                    theta=0.5)
    assert res.status == "success"
    assert res.t.shape == ref[:, 0].shape
    np.testing.assert_allclose(res.t, ref[:, 0], atol=1e-12)
    err_x = np.max(np.abs(res.displacement[:, 0] - ref[:, 1]))
    err_v = np.max(np.abs(res.velocity[:, 0] - ref[:, 2]))
    assert err_x < 1e-10 and err_v < 1e-10, (err_x, err_v)
    # the scheme's own first-order rest point (README: 0.682044135), not the exact one
    assert res.displacement[-1, 0] == pytest.approx(0.682044135, abs=1e-9)
    # the impulse is the relay multiplier times h: friction force -lambda while slipping
    assert res.counters["lcp_solves"] >= res.counters["steps"]


def _rest(res):
    moving = np.flatnonzero(res.modes[:, 0] != 0)
    k = moving[-1] + 1
    return res.t[k], res.displacement[-1, 0]


def test_adaptive_converges_to_closed_form():
    errors_x, errors_t = [], []
    for tol in (1e-3, 1e-4, 1e-5, 1e-7):
        res = integrate(oscillator(), (0.0, 30.0), (0.0, 12.0, 6.0), rtol=tol, atol=tol,
                        h_max=0.5, theta=0.5)
        assert res.status == "success"
        t_rest, x_rest = _rest(res)
        errors_x.append(abs(x_rest - REST_X))
        errors_t.append(abs(t_rest - REST_T))
    assert all(b < a for a, b in itertools.pairwise(errors_x)), errors_x
    assert all(b < a for a, b in itertools.pairwise(errors_t)), errors_t
    assert errors_x[-1] < 1e-5
    assert errors_t[-1] < 2e-3
