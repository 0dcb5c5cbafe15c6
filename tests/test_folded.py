"""The mirror-folded plant built without n x n arrays (``passivity_cert.model.folded``)."""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest

import sim
from passivity_cert import parameters_from_dict
from passivity_cert.model import folded
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.fault import MAX_ELEMENTS, FaultSpec
from passivity_cert.model.operators import toeplitz_blocks
from passivity_cert.model.parameters import _friction_law
from sim.mirror import folded_plant, mirror_partner, mirror_reduction
from sim.system import shifted_origin


def _raw(nx: int, nz: int) -> dict:
    raw = tomllib.loads(resources.files("passivity_cert.data").joinpath(
        "paper_fault.toml").read_text())
    raw["fault"].update(kernel="cutde", nx=nx, nz=nz)
    del raw["fault"]["kernel_scale"]
    n = nx * nz
    raw["observer"].update(L1=np.zeros((n, 1)).tolist(), L2=np.ones((n, 1)).tolist())
    del raw["control"]["l_delta"]
    return raw


@pytest.mark.parametrize("nx, nz", [(10, 10), (12, 6)])
def test_folded_plant_equals_the_folded_dense_plant(nx, nz):
    raw = _raw(nx, nz)
    params = parameters_from_dict(raw)
    system = sim.FrictionSystem.from_parameters(params)
    delta0, u_star, v0 = shifted_origin(params)
    x0 = (delta0, (1.0 + 1e-5) * u_star, v0)
    dense = mirror_reduction(system, x0, mirror_partner(params.element_x, params.element_z))
    fault = folded.folded_fault(raw["fault"])
    plant = folded_plant(fault, _friction_law(raw["friction"], fault.n))
    np.testing.assert_array_equal(plant.representatives, dense.representatives)
    np.testing.assert_array_equal(plant.partner, dense.partner)
    for key, rtol in (("stiffness", 1e-14), ("viscosity", 1e-13), ("mass", 0.0),
                      ("normal_stress", 0.0)):
        a, b = getattr(plant.system, key), getattr(dense.system, key)
        np.testing.assert_allclose(a, b, rtol=0, atol=rtol * np.abs(b).max())
    for a, b in zip(plant.x0, dense.x0, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())


def test_fold_blocks_is_the_symmetric_action():
    """K_R u_R = (K u)_R for u = P u, on the blocks' own dense matrix (exact fold)."""
    nx, nz = 6, 3
    blocks = toeplitz_blocks(nx, nz, 6000.0, 3000.0)
    n = nx * nz
    ix, iz = np.arange(n) % nx, np.arange(n) // nx
    dense = blocks[ix[:, None] - ix[None, :] + nx - 1, iz[:, None], iz[None, :]]
    u = np.random.default_rng(1).normal(size=n)
    u = u + u[(nx - 1 - ix) + nx * iz]
    rep = np.flatnonzero(ix < nx // 2)
    np.testing.assert_allclose(folded.fold_blocks(blocks) @ u[rep], (dense @ u)[rep],
                               rtol=1e-13)
    with pytest.raises(ValueError, match="even nx"):
        folded.fold_blocks(toeplitz_blocks(5, 2, 5000.0, 2000.0))


def test_dense_limit_lifted_only_for_the_folded_plant_and_the_mirror_build():
    section = dict(_raw(10, 10)["fault"], nx=60, nz=50)
    assert 60 * 50 > MAX_ELEMENTS
    for refused in ({"operator": "dense"}, {"nx": 61}):
        with pytest.raises(ParameterError, match="nx \\* nz <= 2500"):
            FaultSpec.from_mapping(dict(section, **refused))
    assert FaultSpec.from_mapping(section).mirror_build       # auto: fft, even nx
    assert not FaultSpec.from_mapping(dict(section, nx=50)).mirror_build
    assert FaultSpec.from_mapping(dict(section, operator="dense"), dense=False).n == 3000


@pytest.mark.parametrize("change, key, message", [
    ({"nx": 9}, "fault.nx", "even nx"),
    ({"kernel": "kijs_10x10elem-3x3length.npy", "kernel_scale": -1e-3}, "fault.kernel",
     "cutde"),
])
def test_folded_plant_refuses(change, key, message):
    section = dict(_raw(10, 10)["fault"], **change)
    with pytest.raises(ParameterError, match=message) as info:
        folded.folded_fault(section)
    assert info.value.key == key


def test_memory_guard_before_allocating(monkeypatch):
    monkeypatch.setattr("passivity_cert.model.operator_base.available_memory",
                        lambda *a, **k: 10**6)

    def build(*args, **kwargs):
        raise AssertionError("the kernel was built before the memory check")

    monkeypatch.setattr(folded._operators, "toeplitz_blocks", build)
    section = dict(_raw(10, 10)["fault"], nx=400, nz=400)
    with pytest.raises(ParameterError, match="folded plant of a 400 x 400 grid") as info:
        folded.folded_fault(section)
    assert info.value.key == "fault.nx"
    assert folded.memory_estimate(400, 400) > 8 * 10 * 80_000 ** 2
