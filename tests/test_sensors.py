"""Sensors that exist (model.sensors): rows against closed forms, parsing, bad input."""

import numpy as np
import pytest

from passivity_cert import load_parameters, parameters_from_dict
from passivity_cert.cli import main
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.export import export_npz, parameters_from_npz
from passivity_cert.model.parameters import apply_overrides, read_parameter_text
from passivity_cert.model.sensors import DEFAULT_NOISE, FaultGeometry, Sensor, sensor_rows

PAPER = FaultGeometry(10, 10, 3000.0, 3000.0, 0.25)
# one element 10 000 km long: away from its ends the fault is two-dimensional (antiplane)
LONG = FaultGeometry(1, 1, 1.0e7, 3000.0, 0.25)


def row(geometry, **sensor):
    kind = "borehole_strain" if "z" in sensor else "surface_velocity"
    return sensor_rows([Sensor(kind, "s", **sensor)], geometry).matrix[0]


@pytest.mark.parametrize("y", [300.0, 1000.0, 5000.0])
def test_surface_velocity_is_the_screw_dislocation_closed_form(y):
    """A surface-breaking strike-slip fault of depth D, unit slip: u_x(y) = -(1/pi) atan(D/y)
    on the side the fault normal points to (Weertman; cutde's sign convention)."""
    u = row(LONG, x=5.0e6, y=y, component="strike")
    assert u.shape == (1,)
    assert u[0] == pytest.approx(-np.arctan(3000.0 / y) / np.pi, rel=1e-4)
    assert row(LONG, x=5.0e6, y=-y, component="strike")[0] == pytest.approx(-u[0], rel=1e-9)


@pytest.mark.parametrize(("y", "d"), [(150.0, 1200.0), (400.0, 2500.0), (1000.0, 500.0)])
def test_borehole_strain_is_the_screw_dislocation_closed_form(y, d):
    """e_xy = (1/2) du_x/dy and e_xz = (1/2) du_x/dz (z up, depth d = -z) of
    u_x = -(1/2 pi) [atan((D - d)/y) + atan((D + d)/y)] (the dislocation and its image in the
    free surface)."""
    D = 3000.0
    exy = (((D - d) / (y**2 + (D - d) ** 2)) + ((D + d) / (y**2 + (D + d) ** 2))) / (4 * np.pi)
    exz = (y / (y**2 + (D + d) ** 2) - y / (y**2 + (D - d) ** 2)) / (4 * np.pi)
    assert row(LONG, x=5.0e6, y=y, z=d, component="xy")[0] == pytest.approx(exy, rel=1e-4)
    assert row(LONG, x=5.0e6, y=y, z=d, component="xz")[0] == pytest.approx(exz, rel=1e-4)


def test_uniform_slip_next_to_the_trace_moves_each_side_by_half_the_slip():
    total = [row(PAPER, x=1500.0, y=y, component="strike").sum() for y in (1.0, -1.0)]
    assert total == pytest.approx([-0.5, 0.5], abs=1e-3)


def test_fault_parallel_displacement_is_antisymmetric_across_the_trace():
    for x, y in ((700.0, 450.0), (-800.0, 1200.0), (2900.0, 30.0)):
        strike, normal, up = (row(PAPER, x=x, y=y, component=c) for c in ("strike", "normal",
                                                                          "up"))
        assert np.abs(strike).max() > 1e-4
        np.testing.assert_allclose(row(PAPER, x=x, y=-y, component="strike"), -strike,
                                   atol=1e-14)
        np.testing.assert_allclose(row(PAPER, x=x, y=-y, component="normal"), normal,
                                   atol=1e-14)
        np.testing.assert_allclose(row(PAPER, x=x, y=-y, component="up"), -up, atol=1e-14)


def test_rows_follow_the_mirror_symmetry_along_strike():
    """The reflection x -> L - x maps element (i, j) to (nx - 1 - i, j): the strike row of a
    station is the mirrored row of the mirrored station, the normal row flips sign."""
    mirror = np.arange(100).reshape(10, 10)[:, ::-1].ravel()
    for component, sign in (("strike", 1.0), ("normal", -1.0)):
        a = row(PAPER, x=400.0, y=800.0, component=component)
        b = row(PAPER, x=2600.0, y=800.0, component=component)
        np.testing.assert_allclose(b, sign * a[mirror], atol=1e-14)


def sensors_set(*sensors, **extra):
    return load_parameters(overrides={"observer.sensors": list(sensors), "observer.L1": 0.0,
                                      "observer.L2": 1.0, **extra})


def test_parameter_file_builds_c_m_with_units_and_noise():
    p = sensors_set({"kind": "surface_velocity", "x": 500.0, "y": 700.0, "component": "up"},
                    {"kind": "borehole_strain", "x": 750.0, "y": 150.0, "z": 1200.0,
                     "component": "xz", "noise_std": 2e-10},
                    {"kind": "patch_average", "blocks": [2, 2]},
                    {"kind": "fault_average"})
    assert p.output.shape == (7, 100)
    np.testing.assert_array_equal(p.output[0], row(PAPER, x=500.0, y=700.0, component="up"))
    np.testing.assert_array_equal(p.output[1], row(PAPER, x=750.0, y=150.0, z=1200.0,
                                                   component="xz"))
    blocks = load_parameters(overrides={"observer.output": {"blocks": [2, 2]}})
    np.testing.assert_array_equal(p.output[2:6], blocks.output)
    np.testing.assert_array_equal(p.output[6], np.full(100, 0.01))
    np.testing.assert_array_equal(p.output_noise, [DEFAULT_NOISE["surface_velocity"], 2e-10,
                                                   *[DEFAULT_NOISE["patch_average"]] * 4,
                                                   DEFAULT_NOISE["fault_average"]])
    assert [s.unit for s in p.sensors] == ["m/s", "1/s", "m/s", "m/s"]
    assert load_parameters().output_noise is None


@pytest.mark.parametrize(("sensor", "key", "words"), [
    ({"kind": "surface_velocity", "x": 1200.0, "y": 0.0, "component": "strike"}, ".y",
     "trace"),
    ({"kind": "surface_velocity", "x": 1200.0, "y": 500.0, "z": 10.0, "component": "up"}, ".z",
     "free surface"),
    ({"kind": "borehole_strain", "x": 1200.0, "y": 0.0, "z": 900.0, "component": "xy"}, ".y",
     "on a fault element"),
    ({"kind": "borehole_strain", "x": 1200.0, "y": 50.0, "z": 0.0, "component": "xy"}, ".z",
     "depth"),
    ({"kind": "borehole_strain", "x": 1200.0, "y": 50.0, "z": 90.0, "component": "up"},
     ".component", "xx"),
    ({"kind": "surface_velocity", "x": 1200.0, "component": "up"}, ".y", "missing"),
    ({"kind": "surface_velocity", "x": 1.0, "y": 9.0, "component": "up", "noise_std": 0.0},
     ".noise_std", "positive"),
    ({"kind": "gnss", "x": 1.0}, ".kind", "surface_velocity"),
    ({"kind": "patch_average", "blocks": [2]}, ".blocks", "[bx, bz]"),
    ({"kind": "fault_average", "x": 3.0}, ".x", "unknown key"),
    # an integer beyond the float range: was OverflowError in _number
    ({"kind": "surface_velocity", "x": 10**400, "y": 9.0, "component": "up"}, ".x",
     "beyond the float range"),
    # loaded with an all-NaN row of C_m (export wrote NaN, check crashed)
    ({"kind": "surface_velocity", "x": 1e308, "y": 1e308, "component": "strike"}, ".x",
     "row of C_m that is not finite"),
    ({"kind": "borehole_strain", "x": 1200.0, "y": 50.0, "z": 1e308, "component": "xy"}, ".z",
     "row of C_m that is not finite"),
])
def test_bad_sensor_names_the_sensor_and_its_field(sensor, key, words):
    good = {"kind": "fault_average"}
    with pytest.raises(ParameterError) as info:
        sensors_set(good, good, good, sensor)
    assert str(info.value).startswith(f"observer.sensors[3]{key}: ")
    assert words in str(info.value)


def test_station_beside_the_trace_and_borehole_off_the_fault_are_accepted():
    p = sensors_set({"kind": "surface_velocity", "x": 1200.0, "y": 5.0, "component": "strike"},
                    {"kind": "surface_velocity", "x": -50.0, "y": 0.0, "component": "strike"},
                    {"kind": "borehole_strain", "x": 1200.0, "y": 0.0, "z": 3100.0,
                     "component": "xy"})
    assert p.output.shape == (3, 100)


@pytest.mark.parametrize("output", ["mean", {"blocks": [2, 2]}])
def test_output_and_sensors_together_are_rejected(output):
    with pytest.raises(ParameterError) as info:
        sensors_set({"kind": "fault_average"}, **{"observer.output": output})
    assert str(info.value).startswith("observer.output: ")
    assert "[[observer.sensors]]: give one of them" in str(info.value)


def test_cli_exit_2_on_output_and_sensors_together(capsys, tmp_path):
    path = tmp_path / "both.toml"
    path.write_text(read_parameter_text("paper_fault_boreholes.toml")[0]
                    .replace("[observer]\n", '[observer]\noutput = "mean"\n', 1))
    assert main(["check", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    assert "observer.output: C_m is given twice" in err and "observer.sensors" in err


@pytest.fixture(scope="module")
def boreholes():
    return load_parameters("paper_fault_boreholes.toml")


def same_observer(a, b):
    """C_m, its noise and the sensors of two parameter sets agree bitwise."""
    assert a.sensors == b.sensors
    np.testing.assert_array_equal(a.output, b.output, strict=True)
    np.testing.assert_array_equal(a.output_noise, b.output_noise, strict=True)


def test_raw_of_a_sensors_set_parses_to_the_same_c_m(boreholes):
    assert len(boreholes.sensors) == 7 and "output" not in boreholes.raw["observer"]
    again = parameters_from_dict(boreholes.raw, boreholes.source)
    same_observer(again, boreholes)
    same_observer(parameters_from_dict(again.raw), boreholes)


def test_export_of_a_sensors_set_parses_to_the_same_c_m(boreholes, tmp_path):
    back = parameters_from_npz(export_npz(boreholes, tmp_path / "b.npz"))
    np.testing.assert_array_equal(back.output, boreholes.output, strict=True)
    np.testing.assert_array_equal(back.L1, boreholes.L1, strict=True)


def test_override_on_a_sensors_set_keeps_its_c_m(boreholes):
    changed = load_parameters("paper_fault_boreholes.toml",
                              overrides={"observer.epsilon": 0.2, "friction.d_c": 0.2})
    assert changed.epsilon == 0.2 and float(changed.friction.d_c) == 0.2
    same_observer(changed, boreholes)
    again = parameters_from_dict(apply_overrides(boreholes.raw, {"reference.d_max": 0.05}))
    assert again.d_max == 0.05
    same_observer(again, boreholes)


def test_point_sensors_need_a_fault_section():
    from passivity_cert.model.sensors import parse_sensors

    assert parse_sensors([{"kind": "fault_average"}], "observer.sensors", None)[0].noise_std > 0
    with pytest.raises(ParameterError, match=r"observer.sensors\[0\].kind: .*\[fault\]"):
        parse_sensors([{"kind": "surface_velocity", "x": 1.0, "y": 2.0, "component": "up"}],
                      "observer.sensors", None)


def test_cli_exit_2_names_the_sensor(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(read_parameter_text(None)[0]
                    + '\n[[observer.sensors]]\nkind = "fault_average"\n'
                    '[[observer.sensors]]\nkind = "surface_velocity"\nx = 100.0\ny = 0.0\n'
                    'component = "strike"\n')
    assert main(["check", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    assert "observer.sensors[1].y: the station (100, 0) is on the fault's trace" in err
