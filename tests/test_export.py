"""Export of an expanded parameter set to .npz (SI) and the round trip back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import passivity_cert
from passivity_cert import ParameterError, load_parameters, parameters_from_dict
from passivity_cert.model.export import export_arrays, export_npz, parameters_from_npz

REQUIRED = {"mass", "stiffness", "viscosity", "area", "normal_stress", "relation_matrix",
            "diffusion", "output", "L1", "L2", "mu_res", "dmu", "d_c", "lambda_delta",
            "lambda_v", "lambda_xi", "epsilon", "d_max", "t_op", "element_x", "element_z",
            "nominal_mass", "nominal_stiffness", "nominal_viscosity", "friction_law"}

ARRAY_FIELDS = ("mass", "stiffness", "viscosity", "area", "normal_stress", "initial_slip",
                "relation_matrix", "diffusion", "output", "L1", "L2", "nominal_mass",
                "nominal_stiffness", "nominal_viscosity", "element_x", "element_z",
                "well_pressure_min", "well_pressure_max", "output_noise", "well_weights")
SCALAR_FIELDS = ("lambda_delta", "lambda_v", "lambda_xi", "epsilon", "d_max", "t_op",
                 "mu_min", "l_delta", "l_v", "storage_weight", "effective_stress_margin",
                 "saturate")
NOT_EXPORTED = {"name", "friction", "sensors", "operator_choice", "source", "raw"}
"""ParameterSet fields the archive does not hold as arrays: the name and the friction law
are compared separately; sensors are written as their rows and noise; the operator choice,
source and raw file belong to the file, not to the expanded set."""


DATA_DIR = Path(passivity_cert.__file__).parent / "data"

TWO_BLOCKS = {
    "name": "two_blocks",
    "plant": {"mass": [[1.0, 0.0], [0.0, 1.0]], "stiffness": [[2.0, -1.0], [-1.0, 2.0]],
              "viscosity": [[0.1, 0.0], [0.0, 0.1]]},
    "friction": {"law": "coulomb", "mu": 0.6, "normal_stress": [1.0, 2.0]},
    "actuation": {"relation_matrix": [[1.0], [1.0]], "diffusion": [[0.5]]},
    "control": {"lambda_delta": 10.0, "lambda_v": 1.0, "lambda_xi": 1.0},
    "reference": {"d_max": 1.0, "t_op": 10.0},
    "observer": {"output": [[0.5, 0.5]], "epsilon": 0.1},
}


@pytest.fixture(scope="module")
def paper():
    return load_parameters()


def test_archive_contents(paper, tmp_path):
    path = export_npz(paper, tmp_path / "paper.npz")
    with np.load(path) as data:
        assert REQUIRED <= set(data.files)
        assert str(data["friction_law"]) == "slip_weakening"
        assert str(data["name"]) == "paper_fault"
        assert data["stiffness"].shape == (100, 100)
        assert data["relation_matrix"].shape == (100, 4)
        assert float(data["d_c"]) == 0.1 and float(data["dmu"]) == -0.1
        assert float(data["t_op"]) == 360 * 86400.0
        assert float(data["lambda_delta"]) == 4.0e8
        # element centres in m, z positive down
        assert data["element_x"].min() == 150.0 and data["element_x"].max() == 2850.0
        assert data["element_z"].min() == 150.0 and data["element_z"].max() == 2850.0
        np.testing.assert_allclose(data["normal_stress"], 15e3 * data["element_z"])


def test_every_field_is_exported_or_named():
    from dataclasses import fields

    from passivity_cert.model.parameters import ParameterSet
    assert {f.name for f in fields(ParameterSet)} == (set(ARRAY_FIELDS) | set(SCALAR_FIELDS)
                                                      | NOT_EXPORTED)


@pytest.mark.parametrize("file", ["paper_fault.toml", "paper_fault_boreholes.toml"])
def test_round_trip(file, tmp_path):
    params = load_parameters(DATA_DIR / file)
    back = parameters_from_npz(export_npz(params, tmp_path / "x.npz"))
    assert back.name == params.name
    for key in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(back, key), getattr(params, key), err_msg=key)
    for key in SCALAR_FIELDS:
        assert getattr(back, key) == getattr(params, key), key
    assert back.friction == params.friction


def test_round_trip_keeps_the_sensors_noise_and_the_pumps(tmp_path):
    params = load_parameters(DATA_DIR / "paper_fault_boreholes.toml")
    assert params.sensors and params.output_noise is not None
    assert params.well_pressure_min is not None and params.effective_stress_margin > 0
    raw = dict(params.raw)
    raw["actuation"] = {**raw["actuation"], "saturate": True}
    saturating = parameters_from_dict(raw, params.source)
    back = parameters_from_npz(export_npz(saturating, tmp_path / "s.npz"))
    assert back.saturate is True and not back.sensors
    np.testing.assert_array_equal(back.output_noise, params.output_noise)
    np.testing.assert_array_equal(back.well_pressure_max, params.well_pressure_max)
    assert back.effective_stress_margin == params.effective_stress_margin


def test_output_noise_of_a_matrix_output():
    raw = {**TWO_BLOCKS, "observer": {"output": [[0.5, 0.5], [1.0, 0.0]], "epsilon": 0.1,
                                      "output_noise": [1e-9, float("nan")]}}
    params = parameters_from_dict(raw)
    np.testing.assert_array_equal(params.output_noise, [1e-9, np.nan])
    one = parameters_from_dict({**raw, "observer": {**raw["observer"], "output_noise": 2e-9}})
    np.testing.assert_array_equal(one.output_noise, [2e-9, 2e-9])
    for bad, match in (([1e-9], "expected 2 numbers"), ([1e-9, -1.0], "positive"),
                       ([1e-9, float("inf")], "positive|finite"), ("x", "string")):
        with pytest.raises(ParameterError, match=match) as err:
            parameters_from_dict({**raw, "observer": {**raw["observer"], "output_noise": bad}})
        assert err.value.key == "observer.output_noise"


def test_output_noise_with_sensors_is_refused():
    params = load_parameters(DATA_DIR / "paper_fault_boreholes.toml")
    raw = dict(params.raw)
    raw["observer"] = {**raw["observer"], "output_noise": 1e-9}
    with pytest.raises(ParameterError, match="given twice") as err:
        parameters_from_dict(raw, params.source)
    assert err.value.key == "observer.output_noise"


def test_plain_parameter_set_without_geometry(tmp_path):
    params = parameters_from_dict(TWO_BLOCKS)
    arrays = export_arrays(params)
    assert "element_x" not in arrays and "L1" not in arrays and "mu_min" not in arrays
    assert float(arrays["mu"]) == 0.6 and str(arrays["friction_law"]) == "coulomb"
    back = parameters_from_npz(export_npz(params, tmp_path / "plain.npz"))
    assert back.friction == params.friction and back.element_x is None
    np.testing.assert_array_equal(back.stiffness, params.stiffness)


def test_unreadable_archive(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not an archive")
    with pytest.raises(ParameterError, match="cannot read"):
        parameters_from_npz(bad)
    with pytest.raises(ParameterError, match="cannot read"):
        parameters_from_npz(tmp_path / "missing.npz")
    single = tmp_path / "single.npy"
    np.save(single, np.eye(2))
    with pytest.raises(ParameterError, match="a single"):
        parameters_from_npz(single)
