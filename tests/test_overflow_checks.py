"""Extreme but finite inputs whose arithmetic overflows inside a check: the check fails (not
proved) naming what overflowed, never a traceback, never certified."""

from pathlib import Path

import numpy as np
import pytest

from passivity_cert import load_parameters
from passivity_cert.certify import certify
from passivity_cert.checks.sliding_observer import certify_segment
from passivity_cert.cli import main
from passivity_cert.verify.rigorous import EnclosedMatrix, verify_positive_definite

TWO_BLOCK = Path(__file__).parent / "data" / "valid_two_block.toml"
TEXT = TWO_BLOCK.read_text()

# (entry as written in the file, the extreme value, a check that overflows, part of its detail)
TRIGGERS = [
    ("L1 = [[-0.16374096325513393], [-0.2909126602345998]]", "L1 = 1e308",
     "observer_sliding_hurwitz", "lambda1 L1"),
    ("L2 = [[0.048265334457795704], [0.13699366570490604]]", "L2 = 1e308",
     "observer_sliding_hurwitz", "lambda2 L2"),
    ("epsilon = 0.1", "epsilon = 1e-300", "observer_sliding_hurwitz", "lambda"),
    ("d_c = 0.1 ", "d_c = 1e-320 ", "observer_sliding_detectable", "onset weakening"),
    ("dmu = -0.1", "dmu = -1e308", "observer_sliding_detectable", "onset weakening"),
    ("area = 1.0", "area = 1e308", "observer_sliding_detectable", "onset weakening"),
    ("mass = [[2000.0, 500.0], [500.0, 1000.0]]", "mass = [[1e-308, 0], [0, 1e-308]]",
     "observer_sliding_detectable", "M0^-1"),
    ("stiffness = [[3.0e6, -1.0e6], [-1.0e6, 2.0e6]]",
     "stiffness = [[1e308, -1e308], [-1e308, 1e308]]", "observer_sliding_hurwitz", "overflow"),
    ("output = [[0.5, 0.5]]", "output = [[1e308, 1e308]]", "observer_sliding_hurwitz",
     "overflow"),
    ("viscosity = [[4.0e5, 0.0], [0.0, 3.0e5]]", "viscosity = [[1e308, 0], [0, 1e308]]",
     "observer_friction_well_posed", "damping"),
]


@pytest.mark.parametrize(("entry", "extreme", "check_id", "named"), TRIGGERS,
                         ids=[t[1].split(" =")[0] for t in TRIGGERS])
def test_overflow_is_a_reported_failure(tmp_path, entry, extreme, check_id, named):
    assert entry in TEXT
    path = tmp_path / "extreme.toml"
    path.write_text(TEXT.replace(entry, extreme))
    cert = certify(load_parameters(path))
    assert not cert.certified
    check = cert[check_id]
    assert not check.passed
    assert "overflow" in check.detail and named in check.detail, check.detail
    assert check.witness and "overflow" in check.witness


def test_cli_param_overflow_exits_1(capsys):
    assert main(["check", str(TWO_BLOCK), "--param", "observer.L1=1e308"]) == 1
    assert "overflowed" in capsys.readouterr().out


def test_segment_with_an_infinite_matrix_fails_with_the_overflow():
    def matrix(s):
        value = np.array([[-1.0, 0.0], [0.0, -1.0 - s * np.inf]])
        return EnclosedMatrix(value, np.zeros((2, 2)))

    cert = certify_segment(matrix)
    assert not cert.passed and cert.witness["overflow"] == "B(s)"


def test_symmetric_part_that_overflows_is_an_input_failure():
    A = np.array([[1e308, 1e308], [1.7e308, 1e308]])      # A + A^T overflows
    with np.errstate(over="ignore"):
        res = verify_positive_definite(A, symmetrize=True)
    assert not res.passed and res.method == "input check" and "overflow" in res.reason


def test_a_check_that_raises_is_a_named_failure(monkeypatch):
    """The safety net of certify: an exception from a check is its failure, not a traceback."""
    from passivity_cert.checks import sector

    def broken(*_args, **_kwargs):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(sector, "check_cond1_lambda_v", broken)
    cert = certify(load_parameters(TWO_BLOCK))
    check = cert["cond1_lambda_v"]
    assert not cert.certified and not check.passed
    assert check.detail == ("not certified: cond1_lambda_v raised ZeroDivisionError: float "
                            "division by zero")
    assert cert["cond1_lambda_delta"].passed


def test_box_whose_weakening_overflows_is_not_certified():
    from passivity_cert.box.certify import certify_box
    from passivity_cert.box.keys import parse_box

    result = certify_box(TWO_BLOCK, parse_box(["friction.d_c=1e-320:1e-319"]))
    check = result.certificate["observer_sliding_detectable"]
    assert not result.certificate.certified and not check.passed
    assert "overflowed" in check.detail and "onset weakening" in check.detail
