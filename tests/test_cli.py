"""The passivity-cert CLI: exit codes 0/1/2, table and JSON output, messages for bad input."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from passivity_cert import load_parameters
from passivity_cert.certify import CHECK_IDS
from passivity_cert.cli import main

DATA = Path(__file__).parent / "data"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_valid_file_table_and_exit_0(capsys):
    code, out, err = run(capsys, "check", DATA / "valid_two_block.toml")
    assert code == 0 and err == ""
    assert "passivity certificate: two_block" in out
    assert f"CERTIFIED: {len(CHECK_IDS)}/{len(CHECK_IDS)} checks pass" in out
    for check_id in CHECK_IDS:
        assert check_id in out


def test_json_output_and_out_file(capsys, tmp_path):
    target = tmp_path / "cert.json"
    code, out, _ = run(capsys, "check", DATA / "valid_two_block.toml", "--json", "--out", target)
    doc = json.loads(out)
    assert code == 0 and doc["certified"] is True and doc["name"] == "two_block"
    assert [c["id"] for c in doc["checks"]] == list(CHECK_IDS)
    for check in doc["checks"]:
        assert set(check) >= {"id", "status", "margin", "method", "detail", "witness"}
        assert check["status"] == "pass" and check["witness"] is None
    assert set(doc["timing_s"]) >= set(CHECK_IDS)
    assert json.loads(target.read_text()) == doc
    assert doc["source"] == str(DATA / "valid_two_block.toml") and doc["overrides"] == {}


def test_json_certificate_names_its_source_and_overrides(capsys):
    code, out, _ = run(capsys, "check", "--json", "--param", "observer.epsilon=0.2",
                       "--param", 'name="5"')
    doc = json.loads(out)
    assert code == 1 and doc["source"] == "<embedded paper_fault.toml>" and doc["name"] == "5"
    assert doc["overrides"] == {"observer.epsilon": 0.2, "name": "5"}


@pytest.mark.parametrize(("name", "failed"), [
    ("failing_gain", {"cond1_lambda_delta", "lemma1_passivity_map"}),
    ("failing_static_drop", {"A5_sector", "cond1_lambda_delta", "lemma1_passivity_map"}),
])
def test_failing_files_exit_1_with_witnesses(capsys, name, failed):
    code, out, err = run(capsys, "check", DATA / f"{name}.toml", "--json")
    doc = json.loads(out)
    assert code == 1 and err == "" and doc["certified"] is False
    bad = {c["id"]: c for c in doc["checks"] if c["status"] == "fail"}
    assert set(bad) == failed
    assert bad["lemma1_passivity_map"]["witness"]["e2_y2"] < 0
    code, out, _ = run(capsys, "check", DATA / f"{name}.toml")
    assert code == 1 and "NOT CERTIFIED" in out and "witness: element=" in out


@pytest.mark.parametrize(("name", "message"), [
    ("malformed_wrong_shape", "plant.stiffness: expected a 2x2 matrix, got 2x1"),
    ("malformed_nan", "plant.viscosity: expected finite numbers, found NaN or inf at index "
                      "[0, 0]"),
    ("malformed_non_numeric", "control.lambda_v: expected numbers"),
    ("malformed_missing_key", "control.lambda_delta: missing required key"),
    ("malformed_unknown_law", "friction.law: unknown law 'rate_and_state'; expected one of"),
    ("malformed_unknown_key", "control.lambda_ksi: unknown key; expected one of lambda_delta"),
    ("malformed_bad_toml", "file: not valid TOML"),
])
def test_malformed_files_exit_2_naming_the_key(capsys, name, message):
    path = DATA / f"{name}.toml"
    for command in (["check"], ["check", "--json"], ["export", "--out", "x.npz"]):
        code, out, err = run(capsys, *command[:1], path, *command[1:])
        assert code == 2 and out == ""
        assert err.startswith(f"passivity-cert: error: invalid parameter set {path}: {message}")
        assert "Traceback" not in err and err.count("\n") == 1


def test_bad_fault_generator_key_exits_2(capsys, tmp_path):
    path = tmp_path / "fault.toml"
    path.write_text('name = "f"\n[fault]\nnx = 10\nnz = 10\nwells_across = 2\n')
    code, out, err = run(capsys, "check", path)
    assert code == 2 and out == ""
    assert "fault.wells_across: unknown key" in err and "Traceback" not in err


def test_unreadable_files_exit_2(capsys, tmp_path):
    code, _, err = run(capsys, "check", tmp_path / "missing.toml")
    assert code == 2 and "file: cannot read" in err and "No such file" in err
    code, _, err = run(capsys, "check", tmp_path)
    assert code == 2 and "file: cannot read" in err


def test_unwritable_output_exit_2(capsys, tmp_path):
    code, _, err = run(capsys, "check", DATA / "valid_two_block.toml", "--out",
                       tmp_path / "no" / "such" / "dir.json")
    assert code == 2 and "cannot write" in err
    for command in ("export", "design"):
        code, _, err = run(capsys, command, DATA / "valid_two_block.toml", "--out",
                           tmp_path / "no" / f"such.{command}")
        assert code == 2 and "cannot write" in err and "Traceback" not in err


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["design", str(DATA / "valid_two_block.toml")])       # --out is required
    assert exc.value.code == 2
    assert "--out" in capsys.readouterr().err


def test_export_writes_the_expanded_set(capsys, tmp_path):
    target = tmp_path / "two.npz"
    code, out, _ = run(capsys, "export", DATA / "valid_two_block.toml", "--out", target)
    assert code == 0 and "wrote" in out
    with np.load(target) as npz:
        np.testing.assert_array_equal(npz["mass"], [[2000.0, 500.0], [500.0, 1000.0]])
        assert float(npz["lambda_delta"]) == 1e7


def test_design_writes_a_loadable_certified_file(capsys, tmp_path):
    """The two-block set with L1 = 0, L2 = 1 (its observer error grows while the blocks slide)
    gets sliding-regime gains that certify every observer check."""
    source = tmp_path / "untuned.toml"
    text = (DATA / "valid_two_block.toml").read_text()
    head, _, _ = text.partition("# designed for the sliding regime")
    source.write_text(head + "L1 = [[0.0], [0.0]]\nL2 = [[1.0], [1.0]]\nepsilon = 0.1\n")
    code, _, _ = run(capsys, "check", source)
    assert code == 1
    target = tmp_path / "designed.toml"
    code, out, _ = run(capsys, "design", source, "--out", target)
    assert code == 0 and "L1, L2 (2x1)" in out
    for check_id in ("observer_sliding_detectable", "observer_sliding_hurwitz",
                     "observer_friction_well_posed", "observer_hurwitz"):
        assert f"{check_id}: certified" in out
    designed = load_parameters(target)
    original = load_parameters(source)
    np.testing.assert_array_equal(designed.mass, original.mass)
    assert designed.L1.shape == (2, 1) and not np.array_equal(designed.L2, original.L2)
    code, _, _ = run(capsys, "check", target)
    assert code == 0


def test_console_script_and_module_on_embedded_default():
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "passivity_cert", "check", "--json"],
                          capture_output=True, text=True, env=env, timeout=120)
    doc = json.loads(proc.stdout)
    failed = {c["id"] for c in doc["checks"] if c["status"] == "fail"}
    # the paper's own design: the single averaged sensor cannot see two unstable sliding
    # modes, and the quadrant pressures open the fault near the surface (docs/paper_notes.md)
    assert proc.returncode == 1 and doc["name"] == "paper_fault" and not doc["certified"]
    assert failed == {"observer_sliding_detectable", "observer_sliding_hurwitz",
                      "pressure_feasibility"}
    good = subprocess.run([sys.executable, "-m", "passivity_cert", "check",
                           "paper_fault_patch_sensors.toml"],
                          capture_output=True, text=True, env=env, timeout=300, cwd="/")
    # every check proved but the feasibility: its path is enclosed only up to the fold of
    # the branch the loop starts on (docs/certificates.md)
    assert good.returncode == 1
    assert "NOT CERTIFIED: 19/20 checks pass" in good.stdout
    assert "pressure_feasibility not proved" in good.stdout
    bad = subprocess.run([sys.executable, "-m", "passivity_cert", "check",
                          str(DATA / "malformed_nan.toml")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and "plant.viscosity" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_singular_mass_fails_without_traceback(capsys, tmp_path):
    """M = M_0 singular: A2 fails, A~ of the observer is undefined (a failure, not an error)."""
    path = tmp_path / "singular.toml"
    path.write_text((DATA / "valid_two_block.toml").read_text().replace(
        "mass = [[2000.0, 500.0], [500.0, 1000.0]]", "mass = [[1000.0, 1000.0], [1000.0, 1000.0]]"))
    code, out, err = run(capsys, "check", path, "--json")
    bad = {c["id"]: c for c in json.loads(out)["checks"] if c["status"] == "fail"}
    assert code == 1 and err == "" and {"A2_mass_spd", "observer_hurwitz"} <= set(bad)
    assert bad["observer_hurwitz"]["detail"].startswith("not evaluated: needs M_0 = M > 0")
    assert bad["observer_hurwitz"]["method"] == "not evaluated"
    code, out, err = run(capsys, "design", path, "--out", tmp_path / "d.toml")
    assert code == 2 and out == "" and "observer.nominal_mass: expected a nonsingular" in err
    assert not (tmp_path / "d.toml").exists()


def test_negative_mass_leaves_the_dependent_checks_not_evaluated(capsys, tmp_path):
    """A2 fails; A3's congruent tests and the observer need M > 0: 'not evaluated' with margin
    -inf, not a positive margin with a LAPACK message or an overflow."""
    path = tmp_path / "negative.toml"
    path.write_text((DATA / "valid_two_block.toml").read_text().replace(
        "mass = [[2000.0, 500.0], [500.0, 1000.0]]", "mass = [[-2000.0, 500.0], [500.0, -1000.0]]"))
    code, out, err = run(capsys, "check", path, "--json")
    checks = {c["id"]: c for c in json.loads(out)["checks"]}
    assert code == 1 and err == "" and checks["A2_mass_spd"]["status"] == "fail"
    for check_id in ("A3_stiffness_pd", "observer_hurwitz"):
        check = checks[check_id]
        assert check["status"] == "fail" and check["method"] == "not evaluated"
        assert check["margin"]["absolute"] == "-inf"
        assert check["detail"].startswith("not evaluated: needs M")
    code, out, _ = run(capsys, "check", path)
    assert code == 1 and "LAPACK" not in out and "overflow" not in out
    assert "A3_stiffness_pd: not evaluated: needs M > 0 (A2_mass_spd failed)" in out


def test_design_writes_no_rounding_noise(capsys, tmp_path):
    """A Coulomb chain whose sliding error needs no injection (three blocks, one sensor on the
    first): the synthesis computes gains at rounding level; they are written as 0."""
    source = tmp_path / "chain.toml"
    source.write_text("""name = "coulomb_chain"
[plant]
mass = [[1000.0, 0.0, 0.0], [0.0, 1000.0, 0.0], [0.0, 0.0, 1000.0]]
stiffness = [[3.0e6, -1.0e6, 0.0], [-1.0e6, 2.0e6, -1.0e6], [0.0, -1.0e6, 1.0e6]]
viscosity = [[4.0e5, 0.0, 0.0], [0.0, 3.0e5, 0.0], [0.0, 0.0, 3.0e5]]
[friction]
law = "coulomb"
mu = 0.5
normal_stress = [2.0e6, 3.0e6, 2.5e6]
[actuation]
relation_matrix = [[1.0], [1.0], [1.0]]
diffusion = [[2.88e-7]]
[control]
lambda_delta = 1.0e7
lambda_v = 1.0e3
lambda_xi = 1.0e4
[reference]
d_max = 0.5
t_op = 1.0e6
[observer]
output = [[1.0, 0.0, 0.0]]
L1 = 0.0
L2 = 1.0
epsilon = 0.1
""")
    for output in ("[[1.0, 0.0, 0.0]]", "[[0.3, 0.3, 0.4]]"):
        source.write_text(source.read_text().replace("output = [[1.0, 0.0, 0.0]]",
                                                     f"output = {output}"))
        target = tmp_path / "designed.toml"
        code, out, _ = run(capsys, "design", source, "--out", target)
        assert code == 0 and "observer_hurwitz: certified" in out
        designed = load_parameters(target)
        for gain in (designed.L1, designed.L2):
            assert not np.any((gain != 0) & (np.abs(gain) < 1e-12)), gain
        assert run(capsys, "check", target)[0] == 0
    assert np.all(np.abs(designed.L1) > 0.1)        # a needed injection is kept


def test_export_writes_the_path_as_given(capsys, tmp_path):
    """No .npz suffix is appended: the archive is the file named, and the message says so."""
    target = tmp_path / "params.bin"
    code, out, _ = run(capsys, "export", DATA / "valid_two_block.toml", "--out", target)
    assert code == 0 and f"wrote {target}:" in out
    assert not (tmp_path / "params.bin.npz").exists()
    with np.load(target) as npz:
        assert str(npz["name"]) == "two_block"


def test_parameters_doc_names_every_key_the_loader_accepts():
    from passivity_cert.model.parameters import SECTIONS

    doc = (Path(__file__).parents[1] / "docs" / "parameters.md").read_text()
    for section, keys in SECTIONS.items():
        assert f"`[{section}]`" in doc, section
        for key in keys:
            assert f"`{key}`" in doc, f"{section}.{key}"


def test_overflow_in_a_check_prints_no_warning(capsys, tmp_path):
    """lambda_v = 1e308 overflows the sampled map to +inf (still >= 0): certified, clean stderr."""
    path = tmp_path / "huge_gain.toml"
    path.write_text((DATA / "valid_two_block.toml").read_text().replace(
        "lambda_v = 1.0e3 ", "lambda_v = 1.0e308"))
    assert load_parameters(path).lambda_v == 1e308
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # (pytest would swallow a printed warning)
        code, out, err = run(capsys, "check", path)
    assert code == 0 and err == "" and f"CERTIFIED: {len(CHECK_IDS)}/" in out


@pytest.mark.parametrize("command", ["check", "design", "export"])
def test_out_naming_the_input_file_is_refused(capsys, tmp_path, command):
    path = tmp_path / "set.toml"
    text = (DATA / "valid_two_block.toml").read_text()
    path.write_text(text)
    code, out, err = run(capsys, command, path, "--out", tmp_path / "." / "set.toml")
    assert code == 2 and out == "" and "is the input parameter file" in err
    assert path.read_text() == text


def test_bad_out_is_rejected_before_the_observer_synthesis(capsys, tmp_path, monkeypatch):
    import passivity_cert.design.observer_gains

    def never(*args, **kwargs):
        raise AssertionError("design_observer ran although --out cannot be written")

    monkeypatch.setattr(passivity_cert.design.observer_gains, "design_observer", never)
    for out, reason in ((tmp_path / "no" / "d.toml", "does not exist"),
                        (tmp_path, "is a directory")):
        code, out_text, err = run(capsys, "design", DATA / "valid_two_block.toml", "--out", out)
        assert code == 2 and out_text == "" and reason in err


def test_param_overrides_an_entry_of_the_set(capsys):
    # the paper's printed epsilon: the LMI certifies a decay rate (the default needs the energy)
    main(["check", "--json", "--param", "observer.epsilon=0.1"])
    cert = json.loads(capsys.readouterr().out)
    obs = next(c for c in cert["checks"] if c["id"] == "observer_hurwitz")
    assert obs["status"] == "pass" and obs["margin"]["units"] == "1/s"
    assert obs["margin"]["absolute"] == pytest.approx(0.0094, rel=0.01)
    main(["check", "--json"])
    obs = next(c for c in json.loads(capsys.readouterr().out)["checks"]
               if c["id"] == "observer_hurwitz")
    assert obs["status"] == "pass" and obs["margin"]["units"] == "Pa s/m"
    # a gain below its (cond1) bound fails, naming the check
    assert main(["check", "--param", "control.lambda_delta=1e8"]) == 1
    assert "cond1_lambda_delta" in capsys.readouterr().out


@pytest.mark.parametrize("item, message", [
    ("observer.epsilon", "--param: expected KEY=VALUE"),
    ("epsilon=0.1", "epsilon: expected SECTION.KEY=VALUE"),
    ("wells.count=2", "unknown section 'wells'"),
    ("observer.epsilon=-1", "observer.epsilon: expected a positive number"),
    ("control.lambda_delta=\"big\"", "control.lambda_delta"),
    ('observer.epsilon="0.1"', "observer.epsilon: expected numbers, got a string"),
    ("observer.L1=null", "observer.L1: expected numbers, got null"),
    ("observer.epsilon=NaN", "observer.epsilon: expected finite numbers, found NaN or inf\n"),
])
def test_bad_param_exits_2_naming_it(capsys, item, message):
    assert main(["check", "--param", item]) == 2
    err = capsys.readouterr().err
    assert message in err and "index []" not in err


def test_param_name_sets_the_name(capsys):
    code, out, err = run(capsys, "check", DATA / "valid_two_block.toml", "--param", 'name="5"')
    assert code == 0 and err == "" and out.startswith("passivity certificate: 5  (")
    for item in ("name=3", "name=null", "name=[1,2]"):      # as name = 3 in the file: exit 2
        code, out, err = run(capsys, "check", DATA / "valid_two_block.toml", "--param", item)
        assert code == 2 and out == "" and "name: expected a string, got" in err


@pytest.mark.parametrize(("entry", "string"), [("epsilon = 0.1", 'epsilon = "0.1"'),
                                               ("d_max = 0.5", 'd_max = "0.5"')])
def test_numeric_strings_in_a_file_exit_2(capsys, tmp_path, entry, string):
    path = tmp_path / "strings.toml"
    text = (DATA / "valid_two_block.toml").read_text()
    assert entry in text
    path.write_text(text.replace(entry, string))
    code, out, err = run(capsys, "check", path)
    key = "observer.epsilon" if "epsilon" in entry else "reference.d_max"
    assert code == 2 and out == "" and f"{key}: expected numbers, got a string" in err


def test_text_report_summarises_nested_witness_arrays():
    """A witness of modes (dicts of 200-entry eigenvectors) prints their sizes, not the arrays
    (the paper default's observer_sliding_detectable printed 400 numbers)."""
    from passivity_cert.report import render_certificate
    from passivity_cert.results import Certificate, Check, Margin, Status

    vector = np.linspace(-1.0, 2.0, 200)
    modes = [{"eigenvalue": 0.395, "eigenvector": {"re": vector, "im": np.zeros(200)}},
             {"eigenvalue": 0.96, "eigenvector": {"re": -vector, "im": np.zeros(200)}}]
    check = Check(id="observer_sliding_detectable", status=Status.FAIL,
                  margin=Margin(-0.96, -0.5, "1/s"), method="PBH", detail="unseen modes",
                  witness={"unobservable_unstable_modes": modes, "pair": [1.0, -0.0],
                           "scalar": np.float64(-0.0)})
    text = render_certificate(Certificate(name="w", checks=(check,), timing_s={}))
    line = next(row for row in text.splitlines() if "witness:" in row)
    assert len(line) < 400, line
    assert line.count("<200 entries, largest |.| at index 199: 2>") == 1
    assert "eigenvalue=0.395" in line and "pair=[1, 0]" in line and "scalar=0" in line


def test_closed_stdout_pipe_is_no_traceback():
    """`passivity-cert check | head`: the reader leaves; exit 141 (SIGPIPE), nothing on stderr."""
    read, write = os.pipe()
    os.close(read)
    proc = subprocess.run([sys.executable, "-c", "import sys; from passivity_cert.cli import "
                           "main; sys.exit(main(['check', '--param', 'observer.epsilon=0.1']))"],
                          stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(write)
    assert proc.returncode == 141 and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("command", ["check", "export", "design"])
def test_empty_out_is_refused_on_every_command(capsys, command):
    """check --out '' was silently ignored (exit 0); design refused it only after its work."""
    code, out, err = run(capsys, command, DATA / "valid_two_block.toml", "--out", "")
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "error: --out '': expected a path, got an empty string" in err


@pytest.mark.parametrize("options", [["--max-sensors", "3"], ["--target-margin", "5"],
                                     ["--plot", "p.png"], ["--reference", "--max-sensors", "3"]])
def test_placement_options_without_sensors_are_refused(capsys, tmp_path, options):
    out = tmp_path / "F.toml"
    code, _, err = run(capsys, "design", DATA / "valid_two_block.toml", "--out", out, *options)
    assert code == 2 and f"error: {options[-2]}: needs --sensors CANDIDATES.toml" in err
    assert not out.exists()


def test_box_and_param_on_the_same_key_are_refused(capsys):
    """The --param was silently dropped (the box spans the key)."""
    code, _, err = run(capsys, "check", DATA / "valid_two_block.toml", "--box",
                       "control.lambda_delta=1e7:2e7", "--param", "control.lambda_delta=5e6")
    assert code == 2 and ("error: --param: control.lambda_delta is also given by --box "
                          "control.lambda_delta=LOW:HIGH") in err


@pytest.mark.parametrize("depth", ["13", "40", "-1"])
def test_split_depth_is_bounded(capsys, depth):
    from passivity_cert.cli import MAX_SPLIT

    assert MAX_SPLIT == 12
    code, _, err = run(capsys, "check", DATA / "valid_two_block.toml", "--box",
                       "control.lambda_delta=1e6:1e7", "--split", depth)
    assert code == 2 and f"error: --split: expected a depth from 0 to 12 (up to 2^12 = 4096 " \
                         f"sub-boxes; the cost doubles per level), got {depth}" in err


def test_a_bad_candidates_file_is_named_not_the_parameter_set(capsys, tmp_path):
    empty = tmp_path / "empty_candidates.toml"
    empty.write_text("")
    out = tmp_path / "F.toml"
    for candidates, words in ((DATA / "valid_two_block.toml", "actuation: unknown key"),
                              (empty, "lists no sensor")):
        code, _, err = run(capsys, "design", "paper_fault.toml", "--sensors", candidates,
                           "--out", out)
        assert code == 2 and f"error: --sensors: invalid candidates file {candidates}: " in err
        assert words in err and "invalid parameter set" not in err


def test_a_bad_plot_path_is_named_plot_not_out(capsys, tmp_path):
    code, _, err = run(capsys, "design", "paper_fault.toml", "--sensors",
                       "paper_fault_candidates.toml", "--out", tmp_path / "F.toml",
                       "--plot", "/nonexistent/p.png")
    assert code == 2 and "error: --plot '/nonexistent/p.png': cannot write: its directory" in err


def test_param_nan_and_inf_are_toml_floats(capsys):
    """--param observer.epsilon=nan said 'expected numbers, got a string'."""
    for value in ("nan", "inf", "-inf"):
        code, _, err = run(capsys, "check", DATA / "valid_two_block.toml", "--param",
                           f"observer.epsilon={value}")
        assert code == 2 and "observer.epsilon: expected finite numbers, found NaN or inf" in err
    code, _, _ = run(capsys, "check", DATA / "valid_two_block.toml", "--param",
                     "observer.output_noise=nan")        # NaN allowed there, as in a file
    assert code == 0


@pytest.mark.parametrize("law", ['["coulomb"]', '{"x":1}'])
def test_param_friction_law_not_a_name_exits_2(capsys, tmp_path, law):
    for command in ("check", "design"):
        code, _, err = run(capsys, command, DATA / "valid_two_block.toml", "--out",
                           tmp_path / "F.toml", "--param", f"friction.law={law}")
        assert code == 2 and "friction.law: expected the law's name as a string" in err
        assert "Traceback" not in err


def test_huge_integer_param_exits_2(capsys):
    for item in ("plant.mass=[[1" + "0" * 400 + ",0],[0,1]]", "control.lambda_v=1" + "0" * 5000):
        code, _, err = run(capsys, "check", DATA / "valid_two_block.toml", "--param", item)
        assert code == 2 and "beyond the float range" in err and err.count("\n") == 1
