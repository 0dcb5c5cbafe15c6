"""The paper's fault: generator, embedded default, instability, wells, sensor and observer."""

from __future__ import annotations

import re
import tomllib
from importlib import resources

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from passivity_cert import ParameterError, load_parameters, parameters_from_dict
from passivity_cert.model.fault import (
    FaultSpec,
    critical_slip_distance,
    effective_normal_stress,
    expand_fault_section,
    generate_fault,
    relation_matrix_blocks,
    stress_drop_factor,
    unstable_mode_count,
)

PAPER_KERNEL = "kijs_10x10elem-3x3length.npy"


@pytest.fixture(scope="module")
def paper():
    return load_parameters()


def _default_raw() -> dict:
    text = resources.files("passivity_cert.data").joinpath("paper_fault.toml").read_text()
    return tomllib.loads(text)


def _observer_error_matrix(params):
    """A~ of the appendix: [[0, I - L1 C_m], [-K0, -H0 - L2 C_m]], K0 = M0^-1 K0^or, ..."""
    n = params.n
    k0 = np.linalg.solve(params.nominal_mass, params.nominal_stiffness)
    h0 = np.linalg.solve(params.nominal_mass, params.nominal_viscosity)
    return np.block([[np.zeros((n, n)), np.eye(n) - params.L1 @ params.output],
                     [-k0, -h0 - params.L2 @ params.output]])


def test_effective_normal_stress_profile(paper):
    z = np.array([150.0, 2850.0, 8000.0])
    sigma = effective_normal_stress(z, 25e3, 10e3, 100e6)
    np.testing.assert_allclose(sigma, [2.25e6, 42.75e6, 100e6])   # the cap binds at 8 km
    np.testing.assert_allclose(paper.normal_stress, 15e3 * paper.element_z)
    assert paper.normal_stress.min() == 2.25e6 and paper.normal_stress.max() == 42.75e6


def test_paper_matrices(paper):
    n = paper.n
    assert n == 100 and paper.q == 4 and paper.m == 1
    np.testing.assert_array_equal(paper.mass, 2500.0 * 3000.0 * np.eye(n))
    np.testing.assert_array_equal(paper.area, np.ones(n))
    assert np.array_equal(paper.stiffness, paper.stiffness.T)
    assert np.array_equal(paper.viscosity, paper.viscosity.T)
    # H = 2 zeta sqrtm(M K): H M^-1 H = 4 zeta^2 K
    zeta = 0.8 / 3.0
    lhs = paper.viscosity @ np.linalg.solve(paper.mass, paper.viscosity)
    np.testing.assert_allclose(lhs, 4 * zeta**2 * paper.stiffness, rtol=0,
                               atol=1e-9 * np.max(paper.stiffness))
    np.testing.assert_allclose(paper.viscosity, 2 * zeta * np.real(scipy.linalg.sqrtm(
        paper.mass @ paper.stiffness)), rtol=0, atol=1e-6 * np.max(paper.viscosity))
    assert np.linalg.eigvalsh(paper.stiffness)[0] == pytest.approx(7.0739e6, rel=1e-4)
    np.testing.assert_allclose(paper.output, np.full((1, n), 0.01))
    np.testing.assert_allclose(paper.diffusion, 2.88e-7 * np.eye(4))


def test_stress_drop_rescaling():
    spec = FaultSpec(kernel=PAPER_KERNEL)
    fault = generate_fault(spec)
    assert fault.rescale_factor == pytest.approx(0.523076, rel=1e-5)
    # the defining property: average slip under a drop 0.5 sigma' equals 0.5 sigma' L_y / G
    slip = np.linalg.solve(fault.stiffness, 0.5 * fault.normal_stress)
    assert slip.mean() == pytest.approx(np.mean(0.5 * fault.normal_stress * 3000.0 / 30e9),
                                        rel=1e-12)
    np.testing.assert_allclose(fault.stiffness, 30e9 * 0.523076 * fault.kernel, rtol=2e-6)
    assert generate_fault(FaultSpec()).rescale_factor == pytest.approx(0.498172, rel=1e-5)
    plain = generate_fault(FaultSpec(kernel=PAPER_KERNEL, rescale=False))
    np.testing.assert_allclose(plain.stiffness, 30e9 * fault.kernel)
    assert stress_drop_factor(np.eye(3) / 2.0, np.ones(3), 4.0) == pytest.approx(0.5)


def test_nominal_model(paper):
    # G0 = 1.1 G, rho0 = 1.1 rho, L_y0 = 1.1 L_y, zeta0 = 0.8 zeta; the rescaling goes with
    # 1/L_y, so K0^or = G0 K_s L_y/L_y0 = K^or, M0 = 1.21 M, H0^or = 0.8 * 1.1 H^or
    np.testing.assert_allclose(paper.nominal_stiffness, paper.stiffness, rtol=1e-12)
    np.testing.assert_allclose(paper.nominal_mass, 1.21 * paper.mass, rtol=1e-12)
    np.testing.assert_allclose(paper.nominal_viscosity, 0.88 * paper.viscosity, rtol=1e-9)


def test_wells_relation_matrix(paper):
    cp = paper.relation_matrix
    assert cp.shape == (100, 4)
    assert set(np.unique(cp)) == {0.0, 1.0}
    np.testing.assert_array_equal(cp.sum(axis=1), np.ones(100))        # no zero row
    np.testing.assert_array_equal(cp.sum(axis=0), np.full(4, 25.0))    # 5 x 5 quadrants
    assert np.linalg.matrix_rank(cp) == 4
    i, j = np.arange(100) % 10, np.arange(100) // 10
    np.testing.assert_array_equal(np.argmax(cp, axis=1), (i >= 5) + 2 * (j >= 5))
    uneven = relation_matrix_blocks(7, 3, 3, 2)      # uneven split still covers every well
    assert np.all(uneven.sum(axis=0) > 0) and np.all(uneven.sum(axis=1) == 1)
    # odd grid: floor(i wells / n) gives columns 0-2 | 3-4 and rows 0-2 | 3-4 of a 5 x 5 grid
    odd = relation_matrix_blocks(5, 5, 2, 2)
    np.testing.assert_array_equal(odd.sum(axis=0), [9, 6, 6, 4])
    np.testing.assert_array_equal(odd[[2, 3, 15, 18]].argmax(axis=1), [0, 1, 2, 3])


def test_paper_fault_unstable_without_control(paper):
    weakening = 0.1 / 0.1   # |dmu| / d_c
    assert unstable_mode_count(paper.stiffness, paper.normal_stress, weakening) == 6
    d_crit = critical_slip_distance(paper.stiffness, paper.normal_stress, -0.1)
    assert d_crit == pytest.approx(0.26682, abs=5e-5)
    assert unstable_mode_count(paper.stiffness, paper.normal_stress, 0.1 / (0.999 * d_crit)) == 1
    assert unstable_mode_count(paper.stiffness, paper.normal_stress, 0.1 / (1.001 * d_crit)) == 0
    for d_c in (1.0, 10.0):       # the paper's printed d_c = 10 m: stable
        assert unstable_mode_count(paper.stiffness, paper.normal_stress, 0.1 / d_c) == 0


def test_cutde_kernel_instability():
    fault = generate_fault(FaultSpec())
    assert unstable_mode_count(fault.stiffness, fault.normal_stress, 1.0) == 7
    assert critical_slip_distance(fault.stiffness, fault.normal_stress, -0.1) == pytest.approx(
        0.28492, abs=5e-5)


def test_observer_error_matrix_hurwitz(paper):
    np.testing.assert_array_equal(paper.L1, np.zeros((100, 1)))
    np.testing.assert_array_equal(paper.L2, np.ones((100, 1)))
    eig = np.linalg.eigvals(_observer_error_matrix(paper))
    assert eig.real.max() == pytest.approx(-0.27148, abs=5e-5)


def test_averaged_sensor_misses_antisymmetric_modes(paper):
    n, nx = paper.n, 10
    a_err = _observer_error_matrix(paper)
    c = np.hstack([np.zeros((1, n)), paper.output])
    eig, vec = np.linalg.eig(a_err)
    vec /= np.linalg.norm(vec, axis=0)
    seen = np.abs(c @ vec).ravel()
    hidden = seen < 1e-10
    assert hidden.sum() == 100
    assert np.min(seen[~hidden]) > 1e-6           # a clear gap: 1e-14 vs 3e-6
    mirror = (nx - 1 - np.arange(n) % nx) + (np.arange(n) // nx) * nx
    for k in np.flatnonzero(hidden):              # left-right antisymmetric ...
        u, v = vec[:n, k], vec[n:, k]
        np.testing.assert_allclose(u[mirror], -u, atol=1e-9)
        np.testing.assert_allclose(v[mirror], -v, atol=1e-9)
    assert eig[hidden].real.max() < -0.27         # ... and they decay


def test_generator_20x20_valid_parameter_set():
    from passivity_cert.certify import CHECK_IDS, certify

    raw = _default_raw()
    raw["fault"].update(nx=20, nz=20, length=5000.0, depth=4000.0, kernel="cutde")
    del raw["fault"]["kernel_scale"], raw["fault"]["out_of_plane_length"]
    raw["observer"].update(L1=np.zeros((400, 1)).tolist(), L2=np.ones((400, 1)).tolist())
    del raw["control"]["l_delta"]     # sigma'_max is deeper here: use the tightest bound
    params = parameters_from_dict(raw)
    assert params.n == 400 and params.q == 4
    np.testing.assert_array_equal(params.relation_matrix.sum(axis=0), np.full(4, 100.0))
    assert params.mass[0, 0] == 2500.0 * 5000.0
    assert params.normal_stress.max() == pytest.approx(15e3 * 3900.0)
    # the plant and its gains: the observer and feasibility checks judge the paper's design
    # (single sensor, quadrant wells), which fails them on any grid (docs/paper_notes.md #29)
    cert = certify(params, checks=[c for c in CHECK_IDS if not c.startswith("observer_")
                                   and c != "pressure_feasibility"])
    assert cert.certified, [c.id for c in cert.checks if c.status != "pass"]
    assert np.linalg.eigvals(_observer_error_matrix(params)).real.max() < 0


def test_explicit_keys_override_generated():
    raw = _default_raw()
    raw["friction"]["normal_stress"] = 1e6
    params = parameters_from_dict(raw)
    np.testing.assert_array_equal(params.normal_stress, np.full(100, 1e6))


def test_expand_sections_contract():
    out = expand_fault_section({"nx": 4, "nz": 2, "wells_x": 2, "wells_z": 1})
    assert set(out) == {"plant", "friction", "actuation", "observer", "geometry"}
    assert set(out["plant"]) == {"mass", "stiffness", "viscosity"}
    assert set(out["friction"]) == {"area", "normal_stress"}
    assert set(out["actuation"]) == {"relation_matrix"}
    assert set(out["observer"]) == {"output", "nominal_mass", "nominal_stiffness",
                                    "nominal_viscosity"}
    np.testing.assert_allclose(out["geometry"]["element_x"], [375, 1125, 1875, 2625] * 2)
    np.testing.assert_allclose(out["geometry"]["element_z"], [750] * 4 + [2250] * 4)


@pytest.mark.parametrize(("section", "key", "message"), [
    ({"nx": 0}, "fault.nx", "positive integer"),
    ({"nx": 2.5}, "fault.nx", "positive integer"),
    ({"nz": True}, "fault.nz", "positive integer"),
    ({"length": -1.0}, "fault.length", "positive number"),
    ({"density": "heavy"}, "fault.density", "finite number"),
    ({"poisson": 0.5}, "fault.poisson", "Poisson"),
    ({"damping_ratio": float("nan")}, "fault.damping_ratio", "finite number"),
    ({"wells_x": 11}, "fault.wells_x", "at most nx = 10"),
    ({"hydrostatic_gradient": 30e3}, "fault.hydrostatic_gradient", "less than"),
    ({"kernel": "no_such_file.npy"}, "fault.kernel", "not found"),
    ({"kernel": 3}, "fault.kernel", "cutde"),
    ({"nx": 20, "kernel": PAPER_KERNEL}, "fault.kernel", "expected (200, 200)"),
    ({"kernel": PAPER_KERNEL, "kernel_scale": 1e-3}, "fault.kernel", "diagonal must be"),
    ({"rescale": 1}, "fault.rescale", "true or false"),
    ({"nx": 100, "nz": 100, "operator": "dense"}, "fault.nx", "nx * nz <= 2500"),
    ({"nx": 101, "nz": 100}, "fault.nx", "nx * nz <= 2500"),   # odd nx: no mirror build
    ({"kernel_refine": 9}, "fault.kernel_refine", "at most 8"),
    ({"grid": 10}, "fault.grid", "unknown key"),
    ({"nx": "10"}, "fault.nx", "positive integer"),
    ({"nx": 10**30}, "fault.nx", "nx * nz <= 2500"),
    ({"nz": 300, "operator": "dense"}, "fault.nz", "nx * nz <= 2500"),
    ({"wells_z": -2}, "fault.wells_z", "positive integer"),
    ({"stress_cap": 1e-300}, "fault.stress_cap", "positive effective normal stress"),
    ({"kernel": "paper_fault.toml"}, "fault.kernel", "as a .npy array"),
    ({"kernel": "cutde", "nz": 50, "depth": 1.0}, "fault.length", "1000:1"),
    ({"kernel": "cutde", "length": 1e-6}, "fault.depth", "1000:1"),
    # integers beyond the float range: were TypeError (isfinite) / OverflowError (estimates)
    ({"length": 10**400}, "fault.length", "integer beyond the float range"),
    ({"shear_modulus": -10**400}, "fault.shear_modulus", "integer beyond the float range"),
    ({"nx": 10**400}, "fault.nx", "never more than 10,000,000 elements"),
    ({"nx": 4, "nz": 10**400}, "fault.nz", "nz = an integer of about 401 digits"),
    ({"kernel_refine": 10**400}, "fault.kernel_refine", "at most 8, got an integer of"),
    ({"wells_x": 10**400}, "fault.wells_x", "at most nx = 10 wells, got an integer of"),
])
def test_invalid_generator_keys(section, key, message, monkeypatch):
    # the messages must not depend on this machine's free memory (the memory guard of a big
    # grid would otherwise answer first where less than its estimate is available)
    for module in ("passivity_cert.model.operator_base", "passivity_cert.model.operators"):
        monkeypatch.setattr(f"{module}.available_memory", lambda *a, **k: 10**15)
    with pytest.raises(ParameterError, match=re.escape(message)) as info:
        expand_fault_section(section)
    assert info.value.key == key


@settings(max_examples=25, deadline=None)
@given(nx=st.integers(1, 7), nz=st.integers(1, 6), length=st.floats(100.0, 1e4),
       aspect=st.floats(0.3, 3.0), data=st.data())
def test_generator_any_grid(nx, nz, length, aspect, data):
    wells_x = data.draw(st.integers(1, nx))
    wells_z = data.draw(st.integers(1, nz))
    spec = FaultSpec(nx=nx, nz=nz, length=length, depth=aspect * length, wells_x=wells_x,
                     wells_z=wells_z)
    fault = generate_fault(spec)
    n = nx * nz
    assert np.array_equal(fault.stiffness, fault.stiffness.T)
    assert np.linalg.eigvalsh(fault.stiffness)[0] > 0
    assert np.linalg.eigvalsh(fault.viscosity)[0] > 0
    cp = fault.relation_matrix
    assert cp.shape == (n, wells_x * wells_z)
    assert np.all(cp.sum(axis=1) == 1) and np.linalg.matrix_rank(cp) == cp.shape[1]
    slip = np.linalg.solve(fault.stiffness, fault.normal_stress)
    assert slip.mean() == pytest.approx(np.mean(fault.normal_stress) * length / 30e9, rel=1e-9)
    assert np.all(fault.normal_stress > 0)


@pytest.mark.parametrize(("key", "value", "names"), [
    ("nominal_shear_modulus", 1e308, "G = nominal_shear_modulus x shear_modulus"),
    ("nominal_density", 1e306, "rho = nominal_density x density"),
    ("density", 1e308, "mass M = rho L_y I"),
    ("damping_ratio", 1e308, "viscosity H^or"),
    ("nominal_damping", 1e308, "viscosity H^or"),
])
def test_an_overflowing_rock_value_is_named(key, value, names):
    """nominal_shear_modulus = 1e308 was "fault.kernel: Eigenvalues did not converge"."""
    raw = _default_raw()
    raw["fault"].update(nx=4, nz=4, kernel="cutde", **{key: value})
    with pytest.raises(ParameterError, match=re.escape(names)) as info:
        parameters_from_dict(raw)
    assert info.value.key == f"fault.{key}" and "overflows it to inf" in str(info.value)
