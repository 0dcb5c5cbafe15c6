"""The documented commands as a new user meets them (issue 19): option values checked before
anything is created, default output directories per parameter file, --help and --version."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import experiments.__main__ as experiments_cli
from experiments import registry


@pytest.fixture
def no_simulation(monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("the simulation ran")

    experiment = dataclasses.replace(registry.get("uncontrolled"), simulate=never)
    monkeypatch.setattr(experiments_cli, "get", lambda name: experiment)


@pytest.mark.parametrize("value", ["-5", "0", "1e999"])
def test_non_positive_time_span_exits_2_and_creates_nothing(capsys, tmp_path, monkeypatch,
                                                            value, no_simulation):
    """D5: ``--set t_end=-5`` is an input error naming t_end; no results directory is left."""
    monkeypatch.chdir(tmp_path)
    assert experiments_cli.main(["uncontrolled", "--set", f"t_end={value}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --set t_end: expected a positive number") and \
        err.count("\n") == 1
    assert not (tmp_path / "results").exists()
    assert experiments_cli.main(["uncontrolled", "--set", f"t_end={value}", "--out",
                                 str(tmp_path / "explicit")]) == 2
    assert not (tmp_path / "explicit").exists()


def test_default_out_depends_on_the_parameter_file():
    """The README's two ``controlled`` commands write two directories."""
    from experiments.runner import default_out

    experiment = registry.get("controlled")
    assert str(default_out(experiment, False)) == "results/controlled"
    assert str(default_out(experiment, False, "paper_fault_patch_sensors.toml")) == \
        "results/controlled-paper_fault_patch_sensors"
    assert str(default_out(experiment, True, "/some/where/mine.toml")) == \
        "results/controlled-mine-quick"


def test_experiment_help_lists_its_set_options(capsys):
    """``python -m experiments controlled --help`` lists every --set option of its table."""
    with pytest.raises(SystemExit) as exc:
        experiments_cli.main(["controlled", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    experiment = registry.get("controlled")
    for key in experiment.options(False):
        assert f"\n  {key} = " in out
    assert "t_end_days = 360.0  (--quick: 2.0)" in out


def test_subcommand_version(capsys):
    """D8: ``passivity-cert check --version`` (and design, export)."""
    from passivity_cert.cli import main, package_version

    for command in ("check", "design", "export"):
        with pytest.raises(SystemExit) as exc:
            main([command, "--version"])
        assert exc.value.code == 0
        assert capsys.readouterr().out == f"passivity-cert {command} {package_version()}\n"


@pytest.mark.parametrize(("argv", "message"), [
    (["check", "--split", "2"], "passivity-cert: error: --split: needs a box"),
    (["check", "--param", "nonsense"], "passivity-cert: error: --param: expected KEY=VALUE"),
    (["check", "--box", "friction.zzz=1:2"], "passivity-cert: error: --box: friction.zzz: no "
                                             "box method"),
])
def test_option_errors_do_not_blame_the_parameter_set(capsys, argv, message):
    from passivity_cert.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and "invalid parameter set" not in err


def test_a_parameter_error_still_names_the_set(capsys):
    from passivity_cert.cli import main

    assert main(["check", "--param", "observer.eps=1"]) == 2
    assert "invalid parameter set <embedded paper_fault.toml>: observer.eps" in \
        capsys.readouterr().err


def test_every_benchmark_script_honours_help():
    """D8: ``python benchmarks/X.py --help`` prints usage and runs nothing."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    scripts = sorted((root / "benchmarks").glob("*.py"))
    assert len(scripts) >= 10
    procs = {s.name: subprocess.Popen([sys.executable, str(s), "--help"], cwd=root,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, env={**__import__("os").environ,
                                                      "PYTHONPATH": str(root)})
             for s in scripts}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0 and out.startswith("usage:"), (name, out[-300:], err[-300:])


def test_plausibility_notes_flag_unit_mistakes_without_changing_the_verdict(capsys):
    from passivity_cert.cli import main
    from passivity_cert.model.parameters import load_parameters
    from passivity_cert.plausibility import plausibility_notes

    assert plausibility_notes(load_parameters()) == ()
    (note,) = plausibility_notes(load_parameters(overrides={"friction.d_c": 50.0}))
    assert note.key == "friction.d_c" and note.value == 50.0 and "100 times" in note.message
    (low,) = plausibility_notes(load_parameters(overrides={"friction.normal_stress": 50.0}))
    assert low.key == "friction.normal_stress" and "outside the crust" in low.message
    valid = str(Path(__file__).parent / "data" / "valid_two_block.toml")
    assert main(["check", valid]) == main(["check", valid, "--param", "friction.d_c=50"]) == 0
    out = capsys.readouterr().out
    assert out.count("note: friction.d_c = 50 m is 100 times reference.d_max") == 1
    assert main(["check", valid, "--json", "--param", "friction.d_c=50"]) == 0
    captured = capsys.readouterr()
    assert "note:" not in captured.out and "note: friction.d_c" in captured.err


def test_plausibility_notes_are_in_the_json_certificate(capsys, tmp_path):
    import json

    from passivity_cert.certify import certify
    from passivity_cert.cli import main
    from passivity_cert.model.parameters import load_parameters

    valid = str(Path(__file__).parent / "data" / "valid_two_block.toml")
    out = tmp_path / "cert.json"
    assert main(["check", valid, "--json", "--out", str(out), "--param",
                 "friction.d_c=50"]) == 0
    printed = json.loads(capsys.readouterr().out)          # stdout: one JSON document
    assert printed["certified"] is True
    (note,) = printed["notes"]
    assert note["field"] == "friction.d_c" and note["value"] == 50.0
    assert note["affects_verdict"] is False and "100 times reference.d_max" in note["message"]
    assert json.loads(out.read_text())["notes"] == printed["notes"]
    assert main(["check", valid, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["notes"] == []
    assert certify(load_parameters(), checks="A2_mass_spd").to_dict()["notes"] == []


def test_box_certificate_json_carries_the_notes_of_its_reference_corner(capsys):
    import json

    from passivity_cert.cli import main

    valid = str(Path(__file__).parent / "data" / "valid_two_block.toml")
    assert main(["check", valid, "--box", "friction.d_c=6:8", "--json"]) in (0, 1)
    (note,) = json.loads(capsys.readouterr().out)["notes"]
    assert note["field"] == "friction.d_c" and note["value"] == 6.0


def test_plausibility_at_a_zero_or_negative_d_max(capsys):
    """d_max = 0 is valid (r = 0: the reference holds the fault where it is, eq. ref); the note
    on d_c divided by it (ZeroDivisionError in check, --json, --box).  A negative d_max is
    compared by its size."""
    import json

    from passivity_cert.cli import main
    from passivity_cert.model.parameters import load_parameters
    from passivity_cert.plausibility import plausibility_notes

    valid = str(Path(__file__).parent / "data" / "valid_two_block.toml")
    assert plausibility_notes(load_parameters(valid, {"reference.d_max": 0.0})) == ()
    (note,) = plausibility_notes(load_parameters(valid, {"reference.d_max": -0.001}))
    assert "is 100 times |reference.d_max| = 0.001 m" in note.message
    assert main(["check", valid, "--param", "reference.d_max=0"]) in (0, 1)
    assert "note:" not in capsys.readouterr().out
    assert main(["check", valid, "--json", "--param", "reference.d_max=0"]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["notes"] == []
    assert main(["check", valid, "--box", "reference.d_max=0:1"]) in (0, 1)
    assert "Traceback" not in capsys.readouterr().err
