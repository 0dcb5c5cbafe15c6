"""The step in which a stuck element breaks free: the kinetic friction acts in it (eq. Fr:
slipping means F = sign(v) mu_k A sigma').

One block of mass m on a spring k, at rest at u = 0, no viscosity, static coefficient mu_s and
kinetic mu_k < mu_s, pushed by a force that is 0.5 F_s up to t = h and F > F_s after.  Fixed
implicit Euler steps (theta = 1) of h use the force at the end of each step: the first step
holds the block (v1 = 0, u1 = 0), and in the second, where the block is stuck at the start and
breaks free, u2 = h v2 and m v2 = h (F - k u2) - h F_k give

    v2 = h (F - F_k) / (m + h^2 k).

Keeping the static bound in that step would give h (F - F_s) / (m + h^2 k): an extra impulse
h (F_s - F_k) against the motion.
"""

import numpy as np
import pytest

from passivity_cert import StaticKinetic
from sim.system import FrictionSystem
from sim.timestepping import integrate

M, K, SIGMA, MU_S, MU_K, H = 1.0e3, 1.0e6, 1.0e6, 0.6, 0.5, 1.0e-3
F_S, F_K = MU_S * SIGMA, MU_K * SIGMA


def pushed_blocks(loads, coupling: float = 0.0) -> FrictionSystem:
    """Blocks pushed by 0.5 F_s until t = h, then by loads[i] F_s (springs coupled)."""
    n = len(loads)
    stiffness = K * np.eye(n) + coupling * (n * np.eye(n) - np.ones((n, n)))
    push = np.asarray(loads) * F_S

    def force(t: float) -> np.ndarray:
        return np.full(n, 0.5 * F_S) if t <= H else push

    return FrictionSystem(M * np.eye(n), stiffness, np.zeros((n, n)),
                          StaticKinetic(MU_S, MU_K), SIGMA, external_force=force)


def two_steps(system: FrictionSystem):
    res = integrate(system, (0.0, 2 * H), (0.0, 0.0, 0.0), fixed_step=H, theta=1.0)
    assert res.status == "success" and np.array_equal(res.t, [0.0, H, 2 * H])
    return res


@pytest.mark.parametrize("load", [1.0001, 1.1667, 2.0, 10.0])
def test_breakaway_step_uses_the_kinetic_coefficient(load):
    """F = load F_s > F_s: held in the first step, v2 = h (F - F_k)/(m + h^2 k) in the
    second, to rounding (far finer than the h (F_s - F_k)/(m + h^2 k) a static bound adds)."""
    res = two_steps(pushed_blocks([load]))
    v2 = H * (load * F_S - F_K) / (M + H * H * K)
    assert res.velocity[1, 0] == 0.0 and res.modes[1, 0] == 0       # held at t = h
    assert res.modes[2, 0] == 1
    assert res.velocity[2, 0] == pytest.approx(v2, rel=1e-12)
    assert abs(res.velocity[2, 0] - v2) < 1e-6 * H * (F_S - F_K) / (M + H * H * K)
    assert res.displacement[2, 0] == pytest.approx(H * v2, rel=1e-12)
    assert res.slip[2, 0] == pytest.approx(H * v2, rel=1e-12)
    # the work of the kinetic friction over the breakaway step: h F_k v2
    assert res.energy["friction_dissipated"][2] == pytest.approx(H * F_K * v2, rel=1e-12)


@pytest.mark.parametrize("load", [0.5, 5 / 6 + 0.01, 0.99999])
def test_below_the_static_threshold_the_block_stays_stuck(load):
    """F <= F_s (also between F_k and F_s): v = 0 exactly, no friction work."""
    res = two_steps(pushed_blocks([load]))
    assert np.all(res.velocity == 0.0) and np.all(res.modes == 0)
    assert res.energy["friction_dissipated"][-1] == 0.0


def test_two_blocks_one_breaks_free_the_other_holds():
    """Coupled springs: block 0 pushed at 2 F_s breaks, block 1 at 0.5 F_s holds.  With block
    1 stuck, block 0 obeys the one-block step with its own entry K^or_00."""
    system = pushed_blocks([2.0, 0.5], coupling=1e5)
    res = two_steps(system)
    v2 = H * (2.0 * F_S - F_K) / (M + H * H * system.stiffness[0, 0])
    assert list(res.modes[2]) == [1, 0] and res.velocity[2, 1] == 0.0
    assert res.velocity[2, 0] == pytest.approx(v2, rel=1e-12)
