"""Parameter loading: valid sets load; every kind of bad input names its key."""

import copy
import re
from pathlib import Path

import numpy as np
import pytest

from passivity_cert.model.errors import ParameterError
from passivity_cert.model.parameters import load_parameters, parameters_from_dict

TWO_ELEMENTS = {
    "name": "two-block",
    "plant": {
        "mass": [[2.0, 0.5], [0.5, 1.0]],
        "stiffness": [[3.0, -1.0], [-1.0, 2.0]],
        "viscosity": [[0.4, 0.0], [0.0, 0.3]],
    },
    "friction": {"law": "slip_weakening", "mu_res": 0.5, "dmu": -0.1, "d_c": 0.1,
                 "area": 1.0, "normal_stress": [2.0, 3.0]},
    "actuation": {"relation_matrix": [[1.0], [1.0]], "diffusion": [[0.1]]},
    "control": {"lambda_delta": 10.0, "lambda_v": 1.0, "lambda_xi": 1.0},
    "reference": {"d_max": 0.5, "t_op": 100.0},
    "observer": {"output": [[0.5, 0.5]], "L1": [[0.0], [0.0]], "L2": [[1.0], [1.0]],
                 "epsilon": 0.1},
}


def with_change(path: str, value):
    raw = copy.deepcopy(TWO_ELEMENTS)
    *sections, key = path.split(".")
    node = raw
    for s in sections:
        node = node[s]
    if value is DELETE:
        del node[key]
    else:
        node[key] = value
    return raw


DELETE = object()


def test_valid_set_loads_with_defaults():
    p = parameters_from_dict(TWO_ELEMENTS)
    assert (p.n, p.q, p.m) == (2, 1, 1)
    assert p.storage_weight == 1.0 and p.mu_min is None
    np.testing.assert_array_equal(p.area, [1.0, 1.0])
    np.testing.assert_array_equal(p.initial_slip, [0.0, 0.0])
    assert p.nominal_mass is p.mass
    np.testing.assert_allclose(p.equilibrium_friction, [0.6 * 2.0, 0.6 * 3.0])
    with pytest.raises(ValueError, match="read-only"):
        p.mass[0, 0] = 1.0


@pytest.mark.parametrize(
    ("path", "value", "key", "words"),
    [
        ("plant.stiffness", [[1.0, 0.0]], "plant.stiffness", "2x2"),
        ("plant.mass", [[1.0, 2.0, 3.0]], "plant.mass", "square"),
        ("plant.viscosity", [[float("nan"), 0.0], [0.0, 1.0]], "plant.viscosity", "NaN or inf"),
        ("plant.viscosity", [[1.0, "a"], [0.0, 1.0]], "plant.viscosity", "numbers"),
        ("plant.mass", DELETE, "plant.mass", "missing"),
        ("friction.law", "rate_and_state", "friction.law", "unknown law"),
        ("friction.d_c", -1.0, "friction.d_c", "positive"),
        ("friction.normal_stress", [1.0, 2.0, 3.0], "friction.normal_stress", "length 2"),
        ("friction.normal_stress", [1.0, -2.0], "friction.normal_stress", "non-negative"),
        ("friction.area", 0.0, "friction.area", "positive"),
        ("friction.initial_slip", [0.0, -1e-3], "friction.initial_slip", "non-negative"),
        ("friction.mu_s", 0.6, "friction.mu_s", "not a parameter"),
        ("actuation.diffusion", [[1.0, 0.0], [0.0, 1.0]], "actuation.diffusion", "1x1"),
        ("control.lambda_delta", [1.0, 2.0], "control.lambda_delta", "single number"),
        ("control.lambda_v", True, "control.lambda_v", "boolean"),
        ("control.gain", 1.0, "control.gain", "unknown key"),
        ("reference.t_op", 0.0, "reference.t_op", "positive"),
        ("observer.L2", [[1.0, 1.0]], "observer.L2", "2x1"),
        ("observer.epsilon", DELETE, "observer.epsilon", "missing"),
    ],
)
def test_bad_input_names_the_key(path, value, key, words):
    with pytest.raises(ParameterError, match=words) as info:
        parameters_from_dict(with_change(path, value))
    assert info.value.key == key
    assert str(info.value).startswith(key)


def test_unknown_section_and_bad_table():
    with pytest.raises(ParameterError, match="unknown section") as info:
        parameters_from_dict({**TWO_ELEMENTS, "plnat": {}})
    assert info.value.key == "plnat"
    with pytest.raises(ParameterError, match="expected a table") as info:
        parameters_from_dict({**TWO_ELEMENTS, "control": 3})
    assert info.value.key == "control"


def test_file_errors(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_parameters(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nmass = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_parameters(bad)


def test_toml_round_trip(tmp_path):
    lines = ['name = "file-set"']
    for section, values in TWO_ELEMENTS.items():
        if section == "name":
            continue
        lines.append(f"[{section}]")
        for key, value in values.items():
            lines.append(f"{key} = {value!r}".replace("'", '"'))
    path = tmp_path / "set.toml"
    path.write_text("\n".join(lines))
    p = load_parameters(path)
    assert p.name == "file-set" and p.source == str(path)
    np.testing.assert_array_equal(p.mass, TWO_ELEMENTS["plant"]["mass"])


def test_overrides_replace_entries_without_touching_the_source():
    from passivity_cert.model.parameters import apply_overrides, parse_assignments

    raw = {"observer": {"epsilon": 0.1}, "name": "x"}
    out = apply_overrides(raw, parse_assignments(["observer.epsilon=1e-4", "reference.d_max=2"],
                                                 "--param"))
    assert out["observer"]["epsilon"] == 1e-4 and out["reference"]["d_max"] == 2
    assert raw == {"observer": {"epsilon": 0.1}, "name": "x"}
    p = load_parameters(overrides={"observer.epsilon": 0.1, "friction.d_c": 0.2})
    assert p.epsilon == 0.1
    assert p.source.endswith("with observer.epsilon = 0.1, friction.d_c = 0.2")


@pytest.mark.parametrize("override, words", [
    ({"observer.epsilon": "0.1"}, "observer.epsilon: expected numbers, got a string"),
    ({"reference.d_max": "0.5"}, "reference.d_max: expected numbers, got a string"),
    ({"plant.mass": [["1.0"]]}, "plant.mass: expected numbers, got a string"),
    ({"observer.L1": None}, "observer.L1: expected numbers, got null"),
])
def test_strings_and_null_are_not_numbers(override, words):
    with pytest.raises(ParameterError, match=words):
        load_parameters(overrides=override)


def test_binary_file_is_an_input_error_not_a_traceback(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(ParameterError, match=r"file: .* is not a UTF-8 text file"):
        load_parameters(path)


def test_name_is_overridable_and_stays_a_string():
    assert load_parameters(overrides={"name": "my_run"}).name == "my_run"
    assert load_parameters(overrides={"name": "5"}).name == "5"


@pytest.mark.parametrize(("value", "kind"), [(5, "int (quote it: \"5\")"), (None, "null"),
                                             ([1, 2], "list")])
def test_name_override_is_validated_like_the_file(value, kind):
    """--param name=3 / null / [1,2] are refused like name = 3 in the file (was: titled "3")."""
    with pytest.raises(ParameterError, match="expected a string, got " + re.escape(kind)) as e:
        load_parameters(overrides={"name": value})
    assert e.value.key == "name"


def test_sensor_layouts_and_broadcast_gains():
    p = load_parameters(overrides={"observer.output": "per_well", "observer.L1": 0.0,
                                   "observer.L2": [1.0, 2.0, 3.0, 4.0]})
    assert p.output.shape == (4, 100) and np.allclose(p.output.sum(axis=1), 1.0)
    assert np.array_equal(p.output != 0, p.relation_matrix.T != 0)
    assert p.L1.shape == (100, 4) and np.all(p.L1 == 0)
    assert np.array_equal(p.L2[37], [1.0, 2.0, 3.0, 4.0])
    patches = load_parameters(overrides={"observer.output": {"blocks": [5, 5]},
                                         "observer.L1": 0.0, "observer.L2": 0.0})
    assert patches.output.shape == (25, 100)
    assert list(np.flatnonzero(patches.output[0])) == [0, 1, 10, 11]
    for bad, words in ((("wrong",), "expected a matrix, one of"),
                       ({"blocks": [5, 0]}, "two positive integers"),
                       ({"blocks": [11, 1]}, "11 blocks along an axis of 10")):
        with pytest.raises(ParameterError, match=words):
            load_parameters(overrides={"observer.output": bad[0] if isinstance(bad, tuple)
                                       else bad})


def test_pressure_bounds_must_be_ordered():
    with pytest.raises(ParameterError, match=r"actuation\.well_pressure_min: expected "
                                             r"well_pressure_min < well_pressure_max"):
        load_parameters(overrides={"actuation.well_pressure_min": 1e7,
                                   "actuation.well_pressure_max": 1e6})
    with pytest.raises(ParameterError, match=r"actuation\.effective_stress_margin"):
        load_parameters(overrides={"actuation.effective_stress_margin": -1.0})


VALID_FILE = Path(__file__).parent / "data" / "valid_two_block.toml"
BIG = int("1" + "0" * 400)          # a TOML / JSON integer beyond the float range


@pytest.mark.parametrize("law", [["slip_weakening"], {"x": 1}, 3])
def test_friction_law_that_is_not_a_name_is_refused(law):
    """A list or a table as friction.law was a TypeError (unhashable) in _friction_law."""
    with pytest.raises(ParameterError, match="expected the law's name as a string") as e:
        load_parameters(VALID_FILE, overrides={"friction.law": law})
    assert e.value.key == "friction.law"


@pytest.mark.parametrize(("key", "value", "index"), [
    ("control.lambda_delta", BIG, ""), ("control.lambda_v", -BIG, ""),
    ("friction.d_c", BIG, ""), ("observer.epsilon", BIG, ""),
    ("friction.normal_stress", [BIG, 1.0], " at index [0]"),
    ("plant.mass", [[2000.0, 500.0], [500.0, -BIG]], " at index [1, 1]"),
])
def test_integers_beyond_the_float_range_are_refused(key, value, index):
    """Was OverflowError: int too large to convert to float in _numeric_array."""
    with pytest.raises(ParameterError) as e:
        load_parameters(VALID_FILE, overrides={key: value})
    assert str(e.value) == (f"{key}: expected finite numbers, found an integer beyond the float "
                            f"range (about 1.8e308){index}")


def test_integers_beyond_the_float_range_in_a_file(tmp_path):
    text = VALID_FILE.read_text()
    path = tmp_path / "big.toml"
    path.write_text(text.replace("lambda_v = 1.0e3", f"lambda_v = {BIG}"))
    with pytest.raises(ParameterError, match=r"control\.lambda_v: .* beyond the float range"):
        load_parameters(path)
    path.write_text(text.replace("lambda_v = 1.0e3", "lambda_v = 1" + "0" * 5000))
    with pytest.raises(ParameterError, match="file: not valid TOML: an integer of more than"):
        load_parameters(path)           # int() refuses > 4300 digits: was a ValueError


def test_byte_order_mark_is_named(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + VALID_FILE.read_bytes())
    with pytest.raises(ParameterError, match="starts with a byte-order mark") as e:
        load_parameters(path)
    assert e.value.key == "file"


def test_a_file_that_is_not_regular_is_refused_not_read_forever(tmp_path):
    """A symlink to /dev/zero or a FIFO was read forever."""
    import os

    zero = tmp_path / "zero.toml"
    zero.symlink_to("/dev/zero")
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in (zero, fifo):
        with pytest.raises(ParameterError, match="not a regular file") as e:
            load_parameters(path)
        assert e.value.key == "file"


def test_candidates_and_sweep_specs_share_the_file_rule(tmp_path):
    """The candidates file of ``design --sensors`` and a sweep SPEC are read by the same
    ``read_toml_text``: a FIFO was read forever by both."""
    import os

    from experiments.sweep.spec import SweepSpecError, load_spec
    from passivity_cert.design.placement import load_candidates

    fifo = tmp_path / "fifo_candidates.toml"
    os.mkfifo(fifo)
    with pytest.raises(ParameterError, match=r"not a regular file.*candidates file") as e:
        load_candidates(fifo, load_parameters(VALID_FILE), None)
    assert e.value.key == "--sensors"
    with pytest.raises(SweepSpecError, match=r"^spec: cannot read .*not a regular file"):
        load_spec(fifo)


def test_a_parameter_file_above_the_size_cap_is_refused(tmp_path, monkeypatch):
    from passivity_cert.model import toml_files

    assert toml_files.MAX_PARAMETER_BYTES == 64 * 2**20
    monkeypatch.setattr(toml_files, "MAX_PARAMETER_BYTES", 2**20)
    path = tmp_path / "big.toml"
    path.write_text(VALID_FILE.read_text() + "#" * 2**20)
    with pytest.raises(ParameterError, match="expected a TOML parameter set of at most 1 MB") as e:
        load_parameters(path)
    assert e.value.key == "file"
