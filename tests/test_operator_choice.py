"""``--set operator`` and the operator statement of every summary and certificate (issue #23,
item 5; docs/operators.md, "Automatic choice and the `fault.operator` key")."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from experiments.__main__ import main as experiments_main
from experiments.registry import get
from experiments.runner import run
from experiments.sweep.point import compute_row
from experiments.sweep.spec import SweepSpecError, load_spec
from passivity_cert.box.certify import certify_box, render_box
from passivity_cert.box.keys import BoxAxis, ParameterBox, parse_box
from passivity_cert.box.robust import render_robust, robust_margin
from passivity_cert.certify import certify
from passivity_cert.cli import main as cli_main
from passivity_cert.design.reference import design_reference
from passivity_cert.model import operators
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operator_base import Accuracy, OperatorChoice
from passivity_cert.model.parameters import (
    load_parameters,
    parameters_from_dict,
    read_parameter_text,
    request_operator,
)
from passivity_cert.report import render_certificate

DATA = Path(__file__).parent / "data"
SMALL = DATA / "elastic_small_fault.toml"          # 4 x 2 cutde fault, every check passes
TWO_BLOCK = DATA / "valid_two_block.toml"          # stored matrices, no [fault]
CUTDE_10 = {"fault.kernel": "cutde"}               # the paper fault, 10 x 10, cutde kernel
FFT = "fft (requested: operator = 'fft')"


def test_resolved_choice_says_why():
    assert operators.resolve_operator(100, uniform=True).reason == "auto: n = 100 <= 2500"
    big = operators.resolve_operator(3600, uniform=True)
    assert (big.kind, big.reason) == ("fft", "auto: uniform planar grid, n = 3600 > 2500")
    assert operators.resolve_operator(3600, uniform=False).kind == "hmatrix"
    assert operators.resolve_operator(10, uniform=True, requested="fft").statement == FFT
    approx = OperatorChoice("hmatrix", "auto", "r", Accuracy("aca", 1e-6, 2e-7, "ACA 1e-6"))
    assert approx.statement == "hmatrix (r); ACA 1e-6" and not approx.exact
    assert approx.to_dict()["accuracy"]["probe_error"] == 2e-7


def test_parameter_sets_state_their_operator():
    assert load_parameters().operator_choice.statement == \
        "dense (stored kernel file kijs_10x10elem-3x3length.npy)"
    assert load_parameters(TWO_BLOCK).operator_choice.statement == \
        "dense (stored matrices: no [fault] section)"
    assert load_parameters(SMALL).operator_choice.statement == "dense (auto: n = 8 <= 2500)"
    fft = load_parameters(SMALL, operator="fft")
    assert fft.operator == "fft" and fft.operator_choice.statement == FFT
    assert "operator = 'fft'" in fft.source
    hmat = load_parameters(SMALL, {"fault.operator": "hmatrix"}).operator_choice
    assert hmat.kind == "hmatrix" and not hmat.exact and "ACA tolerance 1e-06" in hmat.statement
    # a set rebuilt from its own expanded raw (the perturbations) keeps the generator's kind
    assert parameters_from_dict(fft.raw, fft.source).operator_choice.statement == FFT


def test_explicit_stiffness_is_reported_as_from_the_file(tmp_path):
    text, _ = read_parameter_text(SMALL)
    k = load_parameters(SMALL).stiffness
    raw = tomllib.loads(text)
    raw["plant"] = {"stiffness": (1.5 * k).tolist()}
    explicit = parameters_from_dict(raw)
    assert explicit.operator_choice.statement == "dense (explicit plant.stiffness)"
    np.testing.assert_array_equal(explicit.stiffness, 1.5 * k)
    raw["fault"]["operator"] = "fft"
    assert parameters_from_dict(raw).operator_choice.statement == \
        "dense (explicit plant.stiffness; [fault] builds the rest with fft)"


@pytest.mark.parametrize(("operator", "overrides", "message"), [
    ("fast", {}, "expected one of 'auto', 'dense', 'fft', 'hmatrix'"),
    (3, {}, "expected one of 'auto', 'dense', 'fft', 'hmatrix'"),
    ("dense", {"fault.operator": "fft"}, "contradicts fault.operator = 'fft'"),
])
def test_request_operator_refusals(operator, overrides, message):
    with pytest.raises(ParameterError, match=message) as info:
        load_parameters(SMALL, overrides, operator=operator)
    assert info.value.key == "operator"


def test_a_set_without_fault_takes_only_auto_or_dense():
    raw = tomllib.loads(read_parameter_text(TWO_BLOCK)[0])
    assert request_operator(raw, "dense") == raw
    with pytest.raises(ParameterError, match="without a \\[fault\\] section") as info:
        request_operator(raw, "hmatrix")
    assert info.value.key == "operator" and "'auto' or 'dense'" in str(info.value)


def test_fft_run_is_bitwise_the_dense_run_and_hmatrix_differs_by_its_tolerance(tmp_path):
    def quick(operator, **grid):
        return run(get("uncontrolled"), None, quick=True, cache_root=tmp_path / "cache",
                   write_figures=False, out=tmp_path / f"{operator}{len(grid)}",
                   overrides={"operator": operator},
                   param_overrides={**CUTDE_10, **grid})

    dense, fft = quick("dense"), quick("fft")
    assert fft.params.operator == "fft" and dense.params.operator == "dense"
    np.testing.assert_array_equal(fft.params.stiffness, dense.params.stiffness)
    for name, res in dense.results.items():
        np.testing.assert_array_equal(fft.results[name].t, res.t)
        np.testing.assert_array_equal(fft.results[name].slip, res.slip)
    assert fft.summary["operator"]["statement"] == FFT
    written = json.loads((tmp_path / "fft0" / "summary.json").read_text())
    assert written["operator"]["kind"] == "fft"
    # 12 x 12: the H-matrix has a far field (at 10 x 10 every block is near field, exact)
    grid = {"fault.nx": 12, "fault.nz": 12}
    exact, hmat = quick("dense", **grid), quick("hmatrix", **grid)
    k0, k1 = exact.params.stiffness, hmat.params.stiffness
    relative = np.linalg.norm(k1 - k0) / np.linalg.norm(k0)
    assert 1e-8 < relative < 1e-5                                     # tau = 1e-6
    slip0, slip1 = exact.summary["final_mean_slip"], hmat.summary["final_mean_slip"]
    assert slip0 != slip1 and abs(slip1 - slip0) < 1e-5 * slip0
    assert hmat.summary["operator"]["exact"] is False
    assert "ACA tolerance 1e-06" in hmat.summary["operator"]["statement"]


@pytest.mark.parametrize(("argv", "message"), [
    (["--set", "operator=fast"], "--set operator: expected one of 'auto', 'dense', 'fft', "
                                 "'hmatrix'"),
    (["--params", str(TWO_BLOCK), "--set", "operator=fft"],
     "--set operator: expected 'auto' or 'dense' for a parameter set without a [fault]"),
    (["--set", "operator=fft"], "fault.operator: expected \"auto\" or \"dense\" with a stored "
                                "kernel file"),
])
def test_bad_operator_exits_2(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert experiments_main(["uncontrolled", "--quick", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and not out.exists()


def test_help_lists_the_operator(capsys):
    with pytest.raises(SystemExit):
        experiments_main(["stabilization", "--help"])
    assert 'operator = "auto"  (how the parameter set\'s K_s is built: "auto", "dense", ' \
           '"fft", "hmatrix"' in capsys.readouterr().out


def test_observer_discrimination_runs_only_dense(tmp_path, capsys):
    argv = ["observer_discrimination", "--quick", "--out", str(tmp_path / "o"), "--param",
            "fault.kernel=cutde", "--set", "operator=fft"]
    assert experiments_main(argv) == 2
    assert "observer_discrimination runs only on 'dense'" in capsys.readouterr().err


def test_printed_summary_names_the_operator(tmp_path, capsys):
    argv = ["uncontrolled", "--quick", "--no-figures", "--out", str(tmp_path / "u"),
            "--param", "fault.kernel=cutde", "--set", "operator=fft"]
    assert experiments_main(argv) == 0
    assert f"  operator: {FFT}\n" in capsys.readouterr().out


def test_check_text_and_json_name_the_operator(tmp_path, capsys):
    target = tmp_path / "cert.json"
    code = cli_main(["check", str(SMALL), "--param", "fault.operator=fft", "--out",
                     str(target)])
    text = capsys.readouterr().out
    assert code == 0 and text.splitlines()[1] == f"operator: {FFT}"
    assert json.loads(target.read_text())["operator"]["statement"] == FFT
    assert cli_main(["check", str(TWO_BLOCK), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["operator"]["statement"] == "dense (stored matrices: no [fault] section)"
    cert = certify(load_parameters(SMALL, {"fault.operator": "hmatrix"}),
                   checks="A3_stiffness_pd")
    assert "operator: hmatrix (requested: operator = 'hmatrix'); ACA tolerance" in \
        render_certificate(cert)


def test_box_and_robust_certificates_name_the_operator():
    box = certify_box(SMALL, parse_box(["fault.shear_modulus=2.7e10:3.3e10"]),
                      overrides={"fault.operator": "fft"}, checks=["A3_stiffness_pd"])
    assert box.to_dict()["operator"]["statement"] == FFT
    assert f"\noperator: {FFT}\n" in render_box(box)
    unit = ParameterBox((BoxAxis("fault.shear_modulus", 2.7e10, 3e10),))
    robust = robust_margin(SMALL, unit, {"fault.shear_modulus": 3e10},
                           overrides={"fault.operator": "fft"}, checks=["A3_stiffness_pd"],
                           max_scale=1.0)
    assert robust.to_dict()["operator"]["statement"] == FFT
    assert f"\noperator: {FFT}\n" in render_robust(robust)


def test_design_outputs_name_the_operator(tmp_path, capsys):
    code = cli_main(["design", str(SMALL), "--param", "fault.operator=fft", "--out",
                     str(tmp_path / "d.toml")])
    assert code == 0 and f"\noperator: {FFT}\n" in capsys.readouterr().out
    document = tomllib.loads(read_parameter_text(SMALL)[0])
    document["fault"]["operator"] = "fft"
    result = design_reference(document, target=1e-4)
    assert result.reached and result.summary("x.toml").splitlines()[0] == f"operator: {FFT}"


def test_sweep_sets_the_operator_through_fault_operator(tmp_path):
    spec_text = (f'base = "{SMALL}"\n[fixed]\n"fault.operator" = "fft"\n[axes]\n'
                 f'"control.lambda_delta" = [4e8]\n[run]\nchecks = ["A3_stiffness_pd"]\n')
    path = tmp_path / "spec.toml"
    path.write_text(spec_text)
    spec = load_spec(path)
    point = spec.points()[0]
    task = {"hash": point.hash, "index": 0, "values": dict(point.values), "base": spec.base,
            "fixed": dict(spec.fixed), "run": spec.run_section(), "controlled": [],
            "point_dir": str(tmp_path / "p"), "run_id": "r", "timeout_s": None}
    row = compute_row(task)
    assert row["status"] == "ok" and row["operator"] == FFT
    path.write_text(spec_text + 'experiments = [{name = "uncontrolled", set = {operator = '
                                '"fft"}}]\n')
    with pytest.raises(SweepSpecError, match=r'set\.operator: .*"fault\.operator" in \[fixed\]'):
        load_spec(path)
