"""The change of variables behind ``benchmarks/per_well_references.py``'s proof.

C_t x = w r is the uniform-reference equilibrium of C_p' = C_p diag(w) with p' = p / w: the
same slips, the same effective stresses, and the pumps' bounds divided by w (rounded inwards).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import per_well_references as pwr

from passivity_cert.checks.feasibility import _equilibrium, _solve
from passivity_cert.model.parameters import load_parameters

WEIGHTS = np.repeat([0.5, 0.75, 1.0, 1.25, 1.5], 5)
"""Per well of the 5 x 5 layout, shallow row first (element mean 1)."""


@pytest.fixture(scope="module")
def boreholes():
    return load_parameters("paper_fault_boreholes.toml")


def _root(params, r, z0):
    z, _ = _solve(_equilibrium(params), z0, r)
    assert z is not None
    return z


def test_weights_are_rows_with_unit_mean(boreholes):
    rows = pwr._well_rows(boreholes)
    np.testing.assert_array_equal(rows, np.repeat(np.arange(5), 5))
    assert np.mean(boreholes.relation_matrix @ WEIGHTS) == pytest.approx(1.0, rel=1e-15)


def test_transformed_set_has_the_per_well_equilibrium(boreholes):
    r, n = 0.02, boreholes.n
    transformed = pwr.per_well_set(boreholes, WEIGHTS, d_max=0.3)
    direct = _root(boreholes, WEIGHTS * r, np.zeros(n + boreholes.q))
    mapped = _root(transformed, r, np.zeros(n + boreholes.q))
    np.testing.assert_allclose(mapped[:n], direct[:n], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(WEIGHTS * mapped[n:], direct[n:], rtol=1e-9, atol=1e-6)
    ct = np.linalg.solve(boreholes.relation_matrix.T @ boreholes.relation_matrix,
                         boreholes.relation_matrix.T)
    np.testing.assert_allclose(ct @ direct[:n], WEIGHTS * r, rtol=1e-12)


def test_transformed_bounds_are_inside(boreholes):
    transformed = pwr.per_well_set(boreholes, WEIGHTS, d_max=0.3)
    assert np.all(transformed.well_pressure_min * WEIGHTS >= boreholes.well_pressure_min)
    assert np.all(transformed.well_pressure_max * WEIGHTS <= boreholes.well_pressure_max)
    np.testing.assert_allclose(transformed.well_pressure_min * WEIGHTS,
                               boreholes.well_pressure_min, rtol=1e-15)
    np.testing.assert_array_equal(transformed.relation_matrix != 0,
                                  boreholes.relation_matrix != 0)


def test_uniform_weights_prove_what_the_certificate_proves(boreholes):
    assert pwr.proved_reach(boreholes, np.ones(boreholes.q), boreholes.d_max) == (
        f"{boreholes.d_max:.4f}")
    assert pwr.proved_reach(boreholes, np.ones(boreholes.q), 0.2, steps=1).startswith("0.1000")
