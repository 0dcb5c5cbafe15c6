"""design --reference: generated well layouts and the largest proved d_max
(passivity_cert/design/reference.py)."""

import tomllib
from importlib import resources

import numpy as np
import pytest

from passivity_cert.cli import main
from passivity_cert.design.reference import (
    WELL_GRADIENT,
    largest_feasible_d_max,
    layout_document,
)
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.parameters import apply_overrides, parameters_from_dict


def paper_document(**fault):
    text = resources.files("passivity_cert.data").joinpath("paper_fault.toml").read_text()
    doc = tomllib.loads(text)
    doc["fault"].update(fault)
    return doc


def test_layout_bounds_scale_with_each_wells_depth():
    """1 x 5 on the 3 km fault: wells at the centres of 600 m depth bands (300, 900, ...,
    2700 m), bounds -10 / +15 MPa per km there, C_h = 2.88e-7 I of the file."""
    doc = layout_document(paper_document(), 1, 5, d_max=0.4)
    act = doc["actuation"]
    depth = np.array([300.0, 900.0, 1500.0, 2100.0, 2700.0])
    np.testing.assert_allclose(act["well_pressure_min"], WELL_GRADIENT[0] * depth)
    np.testing.assert_allclose(act["well_pressure_max"], WELL_GRADIENT[1] * depth)
    np.testing.assert_array_equal(act["diffusion"], 2.88e-7 * np.eye(5))
    assert doc["reference"]["d_max"] == 0.4 and doc["fault"]["wells_z"] == 5
    p = parameters_from_dict(doc)
    assert p.q == 5 and np.all(p.relation_matrix.sum(axis=0) == 20)
    # the 2 x 2 layout gives back the shipped file's bounds (-7.5/+11.25, -22.5/+33.75 MPa)
    quad = layout_document(paper_document(), 2, 2)["actuation"]
    np.testing.assert_allclose(quad["well_pressure_max"], [11.25e6, 11.25e6, 33.75e6, 33.75e6])
    with pytest.raises(ParameterError, match=r"actuation\.diffusion"):
        layout_document(apply_overrides(paper_document(), {
            "actuation.diffusion": [[1e-7, 0, 0, 0], [0, 2e-7, 0, 0], [0, 0, 1e-7, 0],
                                    [0, 0, 0, 1e-7]]}), 1, 2)


def small_document():
    """4 x 4 cutde fault: the branch from r = 0 of the 1 x 2 layout folds near 4.25e-4 m."""
    return paper_document(nx=4, nz=4, kernel="cutde", wells_x=1, wells_z=2) | {
        "observer": {"output": "mean", "L1": np.zeros((16, 1)).tolist(),
                     "L2": np.ones((16, 1)).tolist(), "epsilon": 0.1}}


def test_largest_d_max_is_proved_and_the_next_step_fails():
    from passivity_cert.design.reference import _check

    doc = small_document()
    at_target = _check(doc, 1, 2, 0.5)
    assert not at_target.passed
    result = largest_feasible_d_max(doc, 1, 2, at_target, 0.5, steps=4)
    assert result.largest is not None and result.largest_check.passed
    reach = at_target.witness["reference_slip_m"]
    assert result.largest < result.failed_above <= 1.25 * reach
    assert result.failed_above - result.largest <= 1.25 * reach / 16
    assert 3e-4 < result.largest < 4.3e-4
    assert not _check(doc, 1, 2, result.failed_above).passed


def test_cli_reference_needs_a_fault_section(tmp_path, capsys):
    out = tmp_path / "layout.toml"
    code = main(["design", "tests/data/valid_two_block.toml", "--reference", "--out",
                 str(out)])
    assert code == 2 and "fault" in capsys.readouterr().err and not out.exists()


def test_layouts_keep_the_per_well_references_of_their_own_layout_only():
    text = resources.files("passivity_cert.data").joinpath("paper_fault_boreholes.toml")
    doc = tomllib.loads(text.read_text())
    doc["fault"]["kernel"] = str(resources.files("passivity_cert.data").joinpath(
        doc["fault"]["kernel"]))
    weights = doc["reference"]["well_weights"]
    own = layout_document(doc, 5, 5, d_max=0.2)
    assert own["reference"]["well_weights"] == weights and own["reference"]["d_max"] == 0.2
    assert parameters_from_dict(own).well_weights.tolist() == weights
    other = layout_document(doc, 2, 2)
    assert "well_weights" not in other["reference"]
    assert parameters_from_dict(other).well_weights is None


def test_per_well_references_carry_the_five_by_five_wells_further():
    """design --reference's per-well step on the borehole file's 5 x 5 layout (one reference
    for every well: 0.1052 m): weights rising with depth, proved to well past 0.3 m."""
    from passivity_cert.design.reference import LayoutResult, _per_well

    text = resources.files("passivity_cert.data").joinpath("paper_fault_boreholes.toml")
    doc = tomllib.loads(text.read_text())
    doc["fault"]["kernel"] = str(resources.files("passivity_cert.data").joinpath(
        doc["fault"]["kernel"]))
    del doc["reference"]["well_weights"]
    lines = []
    weighted_doc, result, rows = _per_well(doc, LayoutResult(5, 5, None), 0.5, lines.append)
    assert len(rows) == 5 and list(rows) == sorted(rows) and rows[0] < 0.6 < 1.4 < rows[-1]
    assert result.largest > 0.3 and result.largest_check.passed
    assert not result.at_target.passed and result.failed_above <= 0.5
    assert parameters_from_dict(weighted_doc).well_weights is not None
    assert "per-well references on 5 x 5" in lines[0]
