"""Per-well references in ``pressure_feasibility``: the change of variables of
``passivity_cert.checks.per_well_reference`` and the study ``benchmarks/per_well_references.py``.

C_t x = w r is the uniform-reference equilibrium of C_p' = C_p diag(w) with p' = p / w: the
same slips, the same effective stresses, and the pumps' bounds divided by w (rounded inwards).
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import per_well_references as pwr

from passivity_cert.checks.feasibility import _equilibrium, _solve, check_pressure_feasibility
from passivity_cert.checks.per_well_reference import per_well_set
from passivity_cert.design.well_weights import depth_rows
from passivity_cert.model.parameters import load_parameters
from passivity_cert.results import Status

WEIGHTS = np.repeat([0.5, 0.75, 1.0, 1.25, 1.5], 5)
"""Per well of the 5 x 5 layout, shallow row first (element mean 1)."""


UNIFORM_D_MAX = 0.10518778260820505
"""The largest d_max ``design --reference`` proves for the 5 x 5 wells with one reference."""


@pytest.fixture(scope="module")
def boreholes():
    """The borehole file with one reference for every well, at its uniform reach."""
    p = load_parameters("paper_fault_boreholes.toml")
    return dataclasses.replace(p, well_weights=None, d_max=UNIFORM_D_MAX)


def _root(params, r, z0):
    z, _ = _solve(_equilibrium(params), z0, r)
    assert z is not None
    return z


def test_weights_are_rows_with_unit_mean(boreholes):
    rows = depth_rows(boreholes)
    np.testing.assert_array_equal(rows, np.repeat(np.arange(5), 5))
    assert np.mean(boreholes.relation_matrix @ WEIGHTS) == pytest.approx(1.0, rel=1e-15)


def test_transformed_set_has_the_per_well_equilibrium(boreholes):
    r, n = 0.02, boreholes.n
    transformed = per_well_set(pwr.weighted(boreholes, WEIGHTS, 0.3))
    direct = _root(boreholes, WEIGHTS * r, np.zeros(n + boreholes.q))
    mapped = _root(transformed, r, np.zeros(n + boreholes.q))
    np.testing.assert_allclose(mapped[:n], direct[:n], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(WEIGHTS * mapped[n:], direct[n:], rtol=1e-9, atol=1e-6)
    ct = np.linalg.solve(boreholes.relation_matrix.T @ boreholes.relation_matrix,
                         boreholes.relation_matrix.T)
    np.testing.assert_allclose(ct @ direct[:n], WEIGHTS * r, rtol=1e-12)


def test_transformed_bounds_are_inside(boreholes):
    transformed = per_well_set(pwr.weighted(boreholes, WEIGHTS, 0.3))
    assert np.all(transformed.well_pressure_min * WEIGHTS >= boreholes.well_pressure_min)
    assert np.all(transformed.well_pressure_max * WEIGHTS <= boreholes.well_pressure_max)
    np.testing.assert_allclose(transformed.well_pressure_min * WEIGHTS,
                               boreholes.well_pressure_min, rtol=1e-15)
    np.testing.assert_array_equal(transformed.relation_matrix != 0,
                                  boreholes.relation_matrix != 0)


def test_uniform_weights_prove_what_the_certificate_proves(boreholes):
    assert pwr.proved_reach(boreholes, np.ones(boreholes.q), UNIFORM_D_MAX) == (
        f"{UNIFORM_D_MAX:.4f}")
    assert pwr.proved_reach(boreholes, np.ones(boreholes.q), 0.2, steps=1).startswith("0.1000")


def test_the_check_proves_the_transformed_set(boreholes):
    """With well_weights the check is the transformed set's, and says how it was reached."""
    weighted = pwr.weighted(boreholes, WEIGHTS, 0.3)
    direct = check_pressure_feasibility(weighted)
    inner = check_pressure_feasibility(per_well_set(weighted))
    assert direct.status is inner.status is Status.PASS
    assert direct.margin == inner.margin
    assert "p' = p / w" in direct.method
    too_far = check_pressure_feasibility(pwr.weighted(boreholes, WEIGHTS, 0.36))
    assert too_far.status is Status.FAIL and "p'_j = p_j / w_j" in too_far.detail


def test_routes_without_the_change_of_variables_refuse_weights(boreholes):
    weighted = pwr.weighted(boreholes, WEIGHTS, 0.3)
    with pytest.raises(ValueError, match="per_well_set"):
        _equilibrium(weighted)
    coupled = dataclasses.replace(weighted, diffusion=weighted.diffusion + 1e-9)
    check = check_pressure_feasibility(coupled)
    assert check.status is Status.FAIL and "diagonal C_h" in check.detail
