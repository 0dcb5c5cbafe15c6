"""An invalid SPEC or option of ``python -m experiments sweep`` is exit status 2 with a one-line
message naming the entry and what was expected, before any point runs: never a traceback
(docs/sweeps.md).  Malformed SPECs found by review and by trying them."""

import time
from pathlib import Path

import pytest

from experiments.sweep import spec as spec_module
from experiments.sweep.run import main, scheduler_address
from experiments.sweep.spec import MAX_AXIS_VALUES, MAX_POINTS, SweepSpecError, load_spec
from passivity_cert.model.errors import ParameterError

TWO_BLOCK = Path(__file__).parent / "data" / "valid_two_block.toml"
AXIS = b'[axes]\n"friction.d_c" = [0.1]\n'


def write_spec(folder: Path, data: bytes | str, name: str = "spec.toml") -> Path:
    path = folder / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def refused(tmp_path: Path, capsys: pytest.CaptureFixture, path: Path, message: str) -> str:
    """``path`` is refused by load_spec and by the command (exit 2, one line, no DIR)."""
    with pytest.raises(SweepSpecError, match=message):
        load_spec(path)
    assert main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
    return err


@pytest.mark.parametrize(("data", "message"), [
    # review 1: a SPEC that is not UTF-8 (UnicodeDecodeError)
    (AXIS + b'name = "\xff\xfe"\n', r"spec: .* is not a UTF-8 text file \(byte 38\)"),
    # review 2: [fixed] or [axes] that is not a table (AttributeError in _flatten)
    (b"fixed = 3\n" + AXIS, r"^fixed: expected a table of SECTION.KEY = value entries, got 3"),
    (b"axes = 3\n", r"^axes: expected a table"),
    (b"axes = [1]\n", r"^axes: expected a table"),
    # review 3: bounded axes and products, before anything is allocated (7.28 TiB)
    (b'[axes]\n"friction.d_c" = {linspace = [1, 2, 1000000000000]}\n',
     r"axes.friction.d_c.linspace: expected at most 10,000 values per axis, got "
     r"1,000,000,000,000"),
    (b'[axes]\n"friction.d_c" = {logspace = [1, 2, 10001]}\n', "at most 10,000 values"),
    (b'[axes]\n"friction.d_c" = {random = "uniform", low = 1, high = 2, samples = 99999999, '
     b'seed = 0}\n', r"axes.friction.d_c.samples: expected at most 10,000 values"),
    ('[axes]\n"friction.d_c" = [' + ", ".join(str(k + 1) for k in range(MAX_AXIS_VALUES + 1))
     + "]\n", r"axes.friction.d_c: expected at most 10,000 values per axis, got 10,001"),
    (b'[axes]\n"friction.d_c" = {linspace = [1, 2, 100]}\n"control.lambda_delta" = '
     b'{linspace = [1, 2, 100]}\n"control.lambda_v" = {linspace = [1, 2, 11]}\n',
     r"^axes: expected at most 100,000 points, got 110,000 \(100 x 100 x 11\)"),
    # review 4: values of one axis of one kind a table column can hold (ArrowInvalid)
    (b'[axes]\n"control.lambda_delta" = [[1, 2], "a"]\n',
     r"axes.control.lambda_delta\[1\]: expected a list of numbers like the axis' first value "
     r"\[1, 2\], got 'a'"),
    (b'[axes]\n"friction.d_c" = [true, 1]\n', r"friction.d_c\[1\]: expected a boolean"),
    (b'[axes]\n"friction.d_c" = [[1, [2]]]\n', r"friction.d_c\[0\]: expected a number, a "
                                               r"string, true/false or a non-empty list"),
    (b'[axes]\n"friction.d_c" = [[[1]], [2]]\n', r"friction.d_c\[1\]: expected a list of lists "
                                                 r"of numbers like .* \[\[1\]\], got \[2\]"),
    (b'[axes]\n"friction.d_c" = [{a = 1}]\n', r"friction.d_c\[0\]: expected a number"),
    (b'[axes]\n"friction.d_c" = [[]]\n', r"friction.d_c\[0\]: expected a number"),
    (b'[axes]\n"friction.d_c" = [1979-05-27]\n', r"friction.d_c\[0\]: expected a number"),
    (b'[axes]\n"friction.law" = [["coulomb"]]\n', r"friction.law\[0\]: expected a number"),
    # duplicate points and axes
    (b'[axes]\n"friction.d_c" = [0.1, 0.2, 0.1]\n',
     r"friction.d_c\[2\]: 0.1 is also value \[0\]: expected distinct values"),
    (b'[axes]\n"fault.nx" = [4, 4.0]\n', r"fault.nx\[1\]: 4.0 is also value \[0\]"),
    (b'[axes]\n"friction.d_c" = {linspace = [1, 1, 3]}\n', "linspace: expected start != stop"),
    (b'[axes]\n"friction.d_c" = [0.1]\n[axes.friction]\nd_c = [0.2]\n',
     r"axes.friction.d_c: given twice"),
    (b'[fixed]\n"friction.d_c" = 0.2\n' + AXIS, r"axes.friction.d_c: also in \[fixed\]"),
    # wrong types at every level
    (b'[axes.friction]\nd_c = {}\n[axes.control]\nlambda_delta = [1e8]\n',
     r"axes.friction.d_c: expected a list of values, .* got \{\}"),
    (b'[axes]\n"friction.d_c" = 0.1\n', r"axes.friction.d_c: expected a list of values"),
    (b'run = 3\n' + AXIS, r"^run: expected a table \(keys checks"),
    (AXIS + b'[run]\nexperiments = [{name = "uncontrolled", set = 3}]\n',
     r"run.experiments\[0\].set: expected a table of options \{KEY = value\}, got 3"),
    (AXIS + b'[run]\nexperiments = [{name = ["uncontrolled"]}]\n',
     r"run.experiments\[0\].name: expected one of uncontrolled"),
    (AXIS + b'[run]\nexperiments = [{name = "nope"}]\n', r"run.experiments\[0\].name"),
    (b'[axes]\n"friction.d_c" = {random = "uniform", samples = 2, seed = 0}\n',
     r"axes.friction.d_c.low: missing required key \(uniform: low and high\)"),
    (b'[fixed]\n"friction.d_c" = 1979-05-27\n[axes]\n"control.lambda_delta" = [1e8]\n',
     r"fixed.friction.d_c: expected a number, a string, true/false, a list or a table"),
    # negative counts
    (b'[axes]\n"friction.d_c" = {linspace = [1, 2, -3]}\n', "expected a positive integer"),
    (b'[axes]\n"friction.d_c" = {random = "uniform", low = 1, high = 2, samples = -1, '
     b'seed = 0}\n', "samples: expected a positive integer"),
    (AXIS + b'[run]\nretries = -1\n', "run.retries: expected a non-negative integer"),
    # an error of [fixed] is named as such, not as the base's
    (b'[fixed]\n"friction.dd" = 1\n[axes]\n"control.lambda_delta" = [1e8]\n',
     r"^fixed: the base parameter set with \[fixed\] does not load: friction.dd: unknown key"),
])
def test_malformed_specs_exit_2_naming_the_entry(tmp_path, capsys, data, message):
    refused(tmp_path, capsys, write_spec(tmp_path, data), message)


def test_a_huge_range_is_refused_before_anything_is_allocated(tmp_path, monkeypatch):
    def no_allocation(*args, **kwargs):
        raise AssertionError("a value was generated before the count was checked")

    monkeypatch.setattr(spec_module.np, "linspace", no_allocation)
    monkeypatch.setattr(spec_module.np, "geomspace", no_allocation)
    for kind in ("linspace", "logspace"):
        path = write_spec(tmp_path, f'[axes]\n"friction.d_c" = {{{kind} = [1, 2, {10**12}]}}\n')
        started = time.perf_counter()
        with pytest.raises(SweepSpecError, match="at most 10,000 values per axis"):
            load_spec(path)
        assert time.perf_counter() - started < 5


def test_the_limits_themselves_are_accepted(tmp_path):
    spec = load_spec(write_spec(tmp_path, f"""
[axes]
"friction.d_c" = {{linspace = [0.05, 0.2, {MAX_AXIS_VALUES}]}}
"control.lambda_delta" = {{linspace = [1e8, 2e8, {MAX_POINTS // MAX_AXIS_VALUES}]}}
"""))
    assert [len(a.values) for a in spec.axes] == [MAX_AXIS_VALUES, MAX_POINTS // MAX_AXIS_VALUES]


def test_axes_of_vectors_booleans_and_mixed_ints_and_floats_are_kept(tmp_path):
    spec = load_spec(write_spec(tmp_path, f"""
base = "{TWO_BLOCK}"
[axes]
"friction.normal_stress" = [[2.0e6, 3.0e6], [2.5e6, 3]]
"friction.allow_strengthening" = [true, false]
"control.lambda_delta" = [1e7, 20000000]
"""))
    assert [len(a.values) for a in spec.axes] == [2, 2, 2]
    assert len({p.hash for p in spec.points()}) == 8


def _list_law_base(folder: Path) -> Path:
    text = TWO_BLOCK.read_text().replace('law = "slip_weakening"', 'law = ["coulomb"]')
    assert 'law = ["coulomb"]' in text
    return write_spec(folder, text, "list_law.toml")


def test_a_parameter_error_of_the_base_is_exit_2_naming_base(tmp_path, capsys, monkeypatch):
    """Review 5, the sweep's part: whatever ParameterError the loader raises for the base set
    (here as the loader refuses ``law = ["coulomb"]`` once it checks the law's type) is exit 2
    naming ``base`` and the key, and is not blamed on [fixed]."""
    real = spec_module.load_parameters

    def loader(path, overrides=None, **kwargs):
        if Path(str(path)).name == "list_law.toml":
            raise ParameterError("friction.law", "expected a law's name (a string), got "
                                                 "['coulomb']")
        return real(path, overrides, **kwargs)

    monkeypatch.setattr(spec_module, "load_parameters", loader)
    _list_law_base(tmp_path)
    for fixed in ("", '[fixed]\n"observer.epsilon" = 0.1\n'):
        path = write_spec(tmp_path, f'base = "list_law.toml"\n{fixed}[axes]\n'
                                    f'"control.lambda_delta" = [1e8]\n')
        err = refused(tmp_path, capsys, path, r"^base: the base parameter set '.*list_law.toml' "
                                              r"does not load: friction.law: expected")
        assert "friction.law" in err


def test_a_list_friction_law_in_the_base_is_exit_2(tmp_path, capsys):
    path = write_spec(tmp_path, f'base = "{_list_law_base(tmp_path)}"\n[axes]\n'
                                f'"control.lambda_delta" = [1e8]\n')
    refused(tmp_path, capsys, path, r"^base: .*friction.law")


@pytest.mark.parametrize("address", ["foo", "tcp://foo", "tcp://host:0", "tcp://host:99999",
                                     "tcp://:8786", "http://host:80", "", "host:port",
                                     "tcp://host:8786/path"])
def test_a_malformed_scheduler_address_is_exit_2(tmp_path, capsys, address):
    path = write_spec(tmp_path, AXIS)
    assert main([str(path), "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --scheduler: expected a Dask scheduler address")
    assert "tcp://scheduler:8786" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "scheduler:8786", "tls://h.x:1",
                                     "tcp://[::1]:8786", "[::1]:8786", "ws://h:65535",
                                     "inproc://10.0.0.1/123/1"])
def test_well_formed_scheduler_addresses_pass(address):
    assert scheduler_address(address) == address


@pytest.mark.parametrize("out", ["", "  "])
def test_an_empty_out_is_exit_2_and_writes_nothing(tmp_path, capsys, monkeypatch, out):
    """Review 7: ``--out ''`` was the working directory (``Path('') == Path('.')``)."""
    path = write_spec(tmp_path, AXIS)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main([str(path), "--out", out]) == 2
    err = capsys.readouterr().err
    assert err == (f"error: --out {out!r}: expected a path, got an empty string (it would write "
                   f"into the working directory)\n")
    assert list(work.iterdir()) == []
