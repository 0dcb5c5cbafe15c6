"""One implicit step from rest through breakaway: the kinetic friction acts in the step where
a stuck element breaks free (eq. Fr: slipping means F = sign(v) mu_k A sigma').

One block of mass m on a spring k (displacement u0 < 0, so the spring pushes forward with
F = -k u0), no viscosity, static coefficient mu_s, kinetic mu_k < mu_s.  One implicit Euler
step (theta = 1) of h from rest, u1 = u0 + h v1, m v1 = h (-k u1) - h F_k when it slips:

    v1 = h (F - F_k) / (m + h^2 k)        if F > F_s (breakaway),
    v1 = 0                                if F <= F_s (stuck; then the impulse is -h F).

Keeping the static bound in the breakaway step would give h (F - F_s) / (m + h^2 k) instead:
an extra impulse h (F_s - F_k) against the motion.
"""

import numpy as np
import pytest

from passivity_cert import StaticKinetic
from sim.system import FrictionSystem
from sim.timestepping import integrate

M, K, SIGMA, MU_S, MU_K, H = 1.0e3, 1.0e6, 1.0e6, 0.6, 0.5, 1.0e-3
F_S, F_K = MU_S * SIGMA, MU_K * SIGMA


def block(n: int = 1, coupling: float = 0.0) -> FrictionSystem:
    stiffness = K * np.eye(n) + coupling * (np.eye(n) - np.ones((n, n)) / n) * n
    return FrictionSystem(M * np.eye(n), stiffness, np.zeros((n, n)),
                          StaticKinetic(MU_S, MU_K), SIGMA)


def one_step(system: FrictionSystem, u0):
    return integrate(system, (0.0, H), (0.0, u0, 0.0), fixed_step=H, theta=1.0)


@pytest.mark.parametrize("load", [1.0001, 1.1667, 2.0, 10.0])
def test_breakaway_step_uses_the_kinetic_coefficient(load):
    """F = load F_s > F_s: the end velocity is h (F - F_k)/(m + h^2 k), to rounding."""
    force = load * F_S
    res = one_step(block(), -force / K)
    v1 = H * (force - F_K) / (M + H * H * K)
    assert res.status == "success" and res.modes[-1, 0] == 1
    assert res.velocity[-1, 0] == pytest.approx(v1, rel=1e-12)
    # kept static bound: v1 - h (F_s - F_k)/(m + h^2 k); the difference is resolved
    assert abs(res.velocity[-1, 0] - v1) < 1e-6 * H * (F_S - F_K) / (M + H * H * K)
    assert res.displacement[-1, 0] == pytest.approx(-force / K + H * v1, rel=1e-12)
    assert res.slip[-1, 0] == pytest.approx(H * v1, rel=1e-12)
    # the work of the kinetic friction over the step: h F_k v1
    assert res.energy["friction_dissipated"][-1] == pytest.approx(H * F_K * v1, rel=1e-12)


@pytest.mark.parametrize("load", [0.5, 5 / 6 + 0.01, 0.99999])
def test_below_the_static_threshold_the_block_stays_stuck(load):
    """F <= F_s (also between F_k and F_s): v1 = 0 exactly, no friction work."""
    res = one_step(block(), -load * F_S / K)
    assert res.velocity[-1, 0] == 0.0 and res.modes[-1, 0] == 0
    assert res.energy["friction_dissipated"][-1] == 0.0


def test_two_blocks_one_breaks_free_the_other_holds():
    """Coupled springs: block 0 loaded at 2 F_s breaks, block 1 at 0.5 F_s holds.  With block 1
    stuck, block 0 obeys the one-block step with its own row of K^or."""
    system = block(2, coupling=1e5)
    stiffness = system.stiffness
    u0 = -np.linalg.solve(stiffness, np.array([2.0 * F_S, 0.5 * F_S]))
    res = one_step(system, u0)
    v1 = H * (2.0 * F_S - F_K) / (M + H * H * stiffness[0, 0])
    assert list(res.modes[-1]) == [1, 0] and res.velocity[-1, 1] == 0.0
    assert res.velocity[-1, 0] == pytest.approx(v1, rel=1e-12)
