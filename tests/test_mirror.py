"""The along-strike mirror folding of uncontrolled runs (``sim.mirror``)."""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest

import sim
from passivity_cert import parameters_from_dict
from passivity_cert.model.kernel import element_centres
from sim.mirror import mirror_partner, mirror_reduction, simulate_mirrored
from sim.system import shifted_origin


@pytest.fixture(scope="module")
def cutde_fault():
    """The paper's 10 x 10 fault with the cutde kernel (mirror symmetric along strike)."""
    raw = tomllib.loads(resources.files("passivity_cert.data").joinpath(
        "paper_fault.toml").read_text())
    raw["fault"].update(kernel="cutde")
    del raw["fault"]["kernel_scale"]
    params = parameters_from_dict(raw)
    system = sim.FrictionSystem.from_parameters(params)
    delta0, u_star, v0 = shifted_origin(params)
    return params, system, (delta0, (1.0 + 1e-5) * u_star, v0)


def test_partner_is_the_strike_mirror():
    x, z = element_centres(4, 3, 4000.0, 3000.0)
    partner = mirror_partner(x, z)
    ix, iz = np.arange(12) % 4, np.arange(12) // 4
    np.testing.assert_array_equal(partner, (3 - ix) + 4 * iz)
    assert mirror_partner(*element_centres(3, 2, 3000.0, 2000.0)) is None  # axis column
    assert mirror_partner(None, z) is None


def test_folded_earthquake_equals_the_full_run(cutde_fault):
    params, system, x0 = cutde_fault
    partner = mirror_partner(params.element_x, params.element_z)
    full = sim.simulate(system, (0.0, 60.0), x0, method="events", rtol=1e-8, atol=1e-11)
    folded, reduction = simulate_mirrored(system, (0.0, 60.0), x0, partner, rtol=1e-8,
                                          atol=1e-11)
    assert reduction.status == "reduced" and reduction.margin > 0
    assert reduction.system.n == 50 and folded.counters["mirror_pairs"] == 50
    assert folded.status == full.status == "success"
    # the same earthquake: final slip, peak rate, every transition (in mirror pairs)
    np.testing.assert_allclose(folded.slip[-1], full.slip[-1], rtol=1e-9)
    assert folded.peak_slip_rate.value == pytest.approx(full.peak_slip_rate.value, rel=1e-9)
    assert len(folded.events) == len(full.events) == 100
    np.testing.assert_allclose([e.time for e in folded.events],
                               [e.time for e in full.events], rtol=1e-9)
    assert sorted(e.element for e in folded.events) == list(range(100))
    for key in ("elastic", "kinetic", "friction_dissipated", "viscous_dissipated"):
        np.testing.assert_allclose(folded.energy[key][-1], full.energy[key][-1], rtol=1e-8)
    # the folded state is mirror symmetric at every saved row
    np.testing.assert_array_equal(folded.displacement, folded.displacement[:, partner])


def test_folded_matrices(cutde_fault):
    params, system, x0 = cutde_fault
    partner = mirror_partner(params.element_x, params.element_z)
    reduction = mirror_reduction(system, x0, partner)
    rep = reduction.representatives
    # u = P u: K u restricted to R is K_R u_R
    u = x0[1]
    np.testing.assert_allclose(reduction.system.stiffness @ u[rep], (system.stiffness @ u)[rep],
                               rtol=1e-12, atol=1e-12 * np.abs(system.stiffness @ u).max())
    np.linalg.cholesky(reduction.system.stiffness)


@pytest.mark.parametrize("change, field", [
    ("stiffness", "stiffness"), ("x0", "x0.displacement"), ("stress", "normal_stress")])
def test_asymmetric_input_is_refused(cutde_fault, change, field):
    params, system, x0 = cutde_fault
    partner = mirror_partner(params.element_x, params.element_z)
    if change == "stiffness":
        k = np.array(system.stiffness)
        k[0, 1] = k[1, 0] = k[0, 1] * (1 + 1e-6)
        system = sim.FrictionSystem(system.mass, k, system.viscosity, system.friction,
                                    system.normal_stress)
    elif change == "x0":
        u = x0[1].copy()
        u[3] *= 1 + 1e-6
        x0 = (x0[0], u, x0[2])
    else:
        sigma = np.array(system.normal_stress)
        sigma[0] *= 1 + 1e-6
        system = sim.FrictionSystem(system.mass, system.stiffness, system.viscosity,
                                    system.friction, sigma)
    reduction = mirror_reduction(system, x0, partner)
    assert reduction.status == "refused" and reduction.system is None
    assert reduction.reason.startswith(field) and reduction.margin < 0
    res, again = simulate_mirrored(system, (0.0, 1e-3), x0, partner)
    assert again.status == "refused" and "mirror_pairs" not in res.counters


def test_external_force_is_refused(cutde_fault):
    params, system, x0 = cutde_fault
    forced = sim.FrictionSystem(system.mass, system.stiffness, system.viscosity,
                                system.friction, system.normal_stress,
                                external_force=lambda t: np.zeros(system.n))
    reduction = mirror_reduction(forced, x0, mirror_partner(params.element_x,
                                                            params.element_z))
    assert reduction.status == "refused" and "external force" in reduction.reason
