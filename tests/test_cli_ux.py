"""The three commands as a user meets them: one --out rule, --version, progress on a terminal,
input errors as one line with exit code 2, numbers printed for people (issue 14)."""

from __future__ import annotations

import dataclasses
import io
import sys
from pathlib import Path

import pytest

import experiments.__main__ as experiments_cli
import experiments.sweep.run
import paper_figs.__main__ as paper_figs_cli
from experiments import registry
from experiments.cache import temp_cache_root
from experiments.runner import ExperimentError, human_summary, run, show_progress
from experiments.sweep.run import main as sweep_main
from passivity_cert.cli import main as cert_main
from passivity_cert.cli import package_version
from passivity_cert.report import format_number

DATA = Path(__file__).parent / "data"
VALID = DATA / "valid_two_block.toml"


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def no_simulation(monkeypatch):
    """``python -m experiments`` (and its sweep) with simulations that must not run."""
    def never(*args, **kwargs):
        raise AssertionError("the simulation ran although --out is unusable")

    experiment = dataclasses.replace(registry.get("uncontrolled"), simulate=never)
    monkeypatch.setattr(experiments_cli, "get", lambda name: experiment)
    monkeypatch.setattr(experiments.sweep.run, "run_sweep", never)


def _one_line_error(err: str) -> None:
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith(
        ("error: ", "passivity-cert: error: "))


# ------------------------------------------------------------------------- one --out rule
def _cli(name: str, out: Path) -> list[str]:
    return {"passivity-cert": ["check", str(VALID), "--out", str(out)],
            "experiments": ["uncontrolled", "--quick", "--out", str(out)],
            "paper_figs": ["--only", "Fr", "--out", str(out)],
            "sweep": ["dc_gradient_sweep.toml", "--out", str(out)]}[name]


MAINS = {"passivity-cert": cert_main, "experiments": experiments_cli.main,
         "paper_figs": paper_figs_cli.main, "sweep": sweep_main}


@pytest.mark.parametrize("command", list(MAINS))
def test_out_in_a_missing_directory_is_refused_and_not_created(capsys, tmp_path, command,
                                                               no_simulation):
    out = tmp_path / "nonexistent_dir" / "E1"
    assert MAINS[command](_cli(command, out)) == 2
    _, err = capsys.readouterr()
    _one_line_error(err)
    assert "does not exist" in err and "nonexistent_dir" in err
    assert not (tmp_path / "nonexistent_dir").exists()


@pytest.mark.parametrize("out", ["", "  "])
@pytest.mark.parametrize("command", list(MAINS))
def test_an_empty_out_is_refused_and_nothing_is_written(capsys, tmp_path, monkeypatch, command,
                                                        out, no_simulation):
    """``Path("")`` is the working directory: every command refuses an empty --out through
    one rule (``passivity_cert.outpaths.nonempty_path``) and writes nothing there."""
    monkeypatch.chdir(tmp_path)
    if command == "sweep":
        (tmp_path / "dc_gradient_sweep.toml").write_text("[axes]\n\"friction.d_c\" = [0.1]\n")
    before = set(tmp_path.iterdir())
    assert MAINS[command](_cli(command, out)) == 2
    _, err = capsys.readouterr()
    _one_line_error(err)
    assert f"--out {out!r}: expected a path, got an empty string" in err
    assert set(tmp_path.iterdir()) == before


@pytest.mark.parametrize("command", ["experiments", "paper_figs", "sweep"])
def test_out_naming_an_existing_file_is_an_input_error(capsys, tmp_path, command,
                                                       no_simulation):
    """Not a FileExistsError traceback, not 'the simulation raised FileExistsError'."""
    base = tmp_path / "base.toml"
    base.write_text(VALID.read_text())
    for out in (base, base / "sub"):
        assert MAINS[command](_cli(command, out)) == 2
        _, err = capsys.readouterr()
        _one_line_error(err)
        assert "an existing file; expected a directory" in err
        assert "simulation" not in err and "FileExistsError" not in err
    assert base.read_text() == VALID.read_text()


def test_default_outputs_are_created_with_their_parents(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EXPERIMENTS_CACHE", str(temp_cache_root()))
    assert paper_figs_cli.main(["--only", "Fr", "--no-progress"]) == 0
    assert (tmp_path / "results" / "figures" / "fig_Fr.png").exists()
    assert experiments_cli.main(["uncontrolled", "--quick", "--no-figures"]) == 0
    assert (tmp_path / "results" / "uncontrolled-quick" / "summary.json").exists()
    capsys.readouterr()
    (tmp_path / "results").rename(tmp_path / "old")
    (tmp_path / "results").write_text("not a directory")
    assert paper_figs_cli.main(["--only", "Fr"]) == 2
    assert "inside 'results', which is an existing file" in capsys.readouterr().err


# ------------------------------------------------------------------------------ --version
@pytest.mark.parametrize(("main", "prog"), [
    (cert_main, "passivity-cert"), (experiments_cli.main, "python -m experiments"),
    (paper_figs_cli.main, "python -m paper_figs"), (sweep_main, "python -m experiments sweep")])
def test_version_on_every_command(capsys, main, prog):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"{prog} {package_version()}\n"


# ------------------------------------------------------------------------------- progress
def test_progress_defaults_to_whether_stderr_is_a_terminal(monkeypatch):
    assert show_progress(None, _Terminal()) and not show_progress(None, io.StringIO())
    assert show_progress(True, io.StringIO()) and not show_progress(False, _Terminal())
    monkeypatch.setattr(sys, "stderr", _Terminal())
    assert show_progress(None)


@pytest.mark.parametrize(("flags", "terminal", "expected"), [
    ([], True, True), ([], False, False), (["--progress"], False, True),
    (["--no-progress"], True, False)])
def test_long_commands_show_progress_on_a_terminal(monkeypatch, flags, terminal, expected):
    seen = {}

    def fake_run(*args, progress, **kwargs):
        seen["experiments"] = progress
        raise ExperimentError("stop here")

    def fake_build(*args, progress, **kwargs):
        seen["paper_figs"] = progress
        return {}

    monkeypatch.setattr(sys, "stderr", _Terminal() if terminal else io.StringIO())
    monkeypatch.setattr(experiments_cli, "run", fake_run)
    monkeypatch.setattr(paper_figs_cli, "build", fake_build)
    assert experiments_cli.main(["controlled", *flags]) == 2
    assert paper_figs_cli.main(["--only", "Fr", *flags]) == 0
    assert seen == {"experiments": expected, "paper_figs": expected}


def test_runner_says_what_it_simulates_or_reuses(capsys, tmp_path):
    root = temp_cache_root()
    run(registry.get("uncontrolled"), quick=True, out=tmp_path / "a", cache_root=root,
        write_figures=False)
    capsys.readouterr()
    run(registry.get("uncontrolled"), quick=True, out=tmp_path / "b", cache_root=root,
        write_figures=False, progress=True)
    err = capsys.readouterr().err
    assert err.startswith("uncontrolled: ") and str(root) in err
    run(registry.get("uncontrolled"), quick=True, out=tmp_path / "c", cache_root=root,
        write_figures=False)
    assert capsys.readouterr().err == ""


# ---------------------------------------------------------------- binary parameter files
@pytest.mark.parametrize("options", [["check"], ["check", "--json"], ["design", "--out"]])
def test_binary_parameter_file_exits_2_with_a_message(capsys, tmp_path, options):
    path = tmp_path / "binary.toml"
    path.write_bytes(bytes(range(256)))
    argv = [options[0], str(path), *options[1:]]
    assert cert_main(argv + ([str(tmp_path / "designed.toml")] if "--out" in argv else [])) == 2
    out, err = capsys.readouterr()
    assert out == "" and "is not a UTF-8 text file" in err
    _one_line_error(err)
    assert not (tmp_path / "designed.toml").exists()


def test_binary_parameter_file_for_an_experiment(capsys, tmp_path, no_simulation):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00name = 1\n")
    assert experiments_cli.main(["uncontrolled", "--params", str(path),
                                 "--out", str(tmp_path / "o")]) == 2
    _, err = capsys.readouterr()
    assert "is not a UTF-8 text file" in err
    _one_line_error(err)


# ------------------------------------------------------------------- numbers for people
@pytest.mark.parametrize(("value", "text"), [
    (1.5e-5, "1.5e-05"), (-0.0, "0"), (0.0, "0"), (0.2370441234, "0.237"),
    (float("-inf"), "-inf"), (float("nan"), "nan"), (None, "-")])
def test_format_number(value, text):
    assert format_number(value) == text


def test_summary_numbers_are_not_printed_to_16_digits():
    summary = {"experiment": "regulation", "parameters": {"name": "p"}, "quick": True,
               "status": "success", "cached": False, "wall_s": 1.0, "t_end_s": 10.0,
               "n_events": 0, "max_slip_rate": 1e-9, "max_slip_rate_time_s": 1.0,
               "final_mean_slip": 1.5e-5, "out_dir": "o",
               "verdicts": {"residual": {"verdict": "confirmed", "claim": "c",
                                         "predicted": 2.3920000000000004e-10,
                                         "measured": [2.3914004572498545e-10, -0.0]}}}
    text = human_summary(summary)
    assert "predicted = 2.392e-10, measured = [2.391e-10, 0]" in text
    assert "2.3914004572498545" not in text


def test_uncontrolled_event_window_is_short(tmp_path):
    out = run(registry.get("uncontrolled"), quick=True, out=tmp_path, write_figures=False,
              cache_root=temp_cache_root())
    onset, _, end = out.summary["highlights"]["event window [s]"].partition(" .. ")
    assert onset == format_number(out.summary["event"]["onset_s"]) and len(onset) <= 6
    assert end == format_number(out.summary["event"]["end_s"]) and len(end) <= 6


def test_a_declared_signed_zero_is_printed_as_0(capsys):
    assert cert_main(["check", str(VALID), "--param", "control.l_delta=-0.0"]) == 1
    out = capsys.readouterr().out
    assert "A5_sector: l_delta = 0 Pa/m" in out and "-0 " not in out
