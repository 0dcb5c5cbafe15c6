"""Every ``--set`` option of every experiment is checked before anything is created: exit 2
naming the option and what was expected, no results directory, no simulation started
(``experiments.runner.override_options``, shared with the sweep spec's ``set = {...}``)."""

from __future__ import annotations

import dataclasses
import math

import pytest

import experiments.__main__ as experiments_cli
from experiments import registry
from experiments.runner import OPTION_RULES, ExperimentError, override_options


@pytest.fixture
def no_simulation(monkeypatch, tmp_path):
    """``get`` returns experiments whose simulation fails the test; the cwd is empty."""
    def never(*args, **kwargs):
        raise AssertionError("the simulation ran")

    real = registry.get
    monkeypatch.setattr(experiments_cli, "get",
                        lambda name: dataclasses.replace(real(name), simulate=never))
    monkeypatch.chdir(tmp_path)
    return tmp_path


BAD = [
    ("controlled", 'atol={"slip":0}'), ("controlled", 'atol={"slip":NaN}'),
    ("controlled", 'atol={"slip":-1}'), ("controlled", 'atol={"slip":1e999}'),
    ("controlled", 'atol={"slip":true}'), ("controlled", 'atol={"foo":1}'),
    ("controlled", 'atol={"slip":"a"}'), ("controlled", "atol=[1,2]"),
    ("controlled", 'atol="x"'), ("controlled", "atol=0"), ("controlled", "atol=-1"),
    ("uncontrolled", 'atol={"slip":1e-9}'),
    ("controlled", "law=foo"), ("stabilization", "law=actuated"),
    ("certify_then_simulate", "loop=x"),
    ("controlled", "stop_slip_error=-1"), ("controlled", "stop_slip_error=NaN"),
    ("observer_discrimination", "stop_slip_error=Infinity"),
    ("controlled", "asymmetry_seed=1.5"), ("controlled", "asymmetry_seed=-1"),
    ("controlled", "noise_seed=-1"), ("controlled", "noise_seed=1.5"),
    ("controlled", "noise_seed=true"),
    ("controlled", "initial_estimate_error=-1"), ("controlled", "initial_estimate_error=NaN"),
    ("observer_discrimination", "initial_estimate_error=1e999"),
    ("controlled", "asymmetry=1"), ("controlled", "asymmetry=NaN"),
    ("controlled", "rtol=1"), ("controlled", "rtol=0"), ("uncontrolled", "rtol=NaN"),
    ("controlled", "h0=0"), ("controlled", "h_max_s=-1"), ("regulation", "duration_s=NaN"),
    ("controlled", "method=foo"), ("controlled", "method=events"),
    ("regulation", "method=events"), ("controlled", "step_matrices=sparse"),
    ("controlled", "observer=1"), ("controlled", "mirror=\"no\""),
    ("controlled", "sensor_noise=0"),
    ("uncontrolled", "perturbation=0"), ("stabilization", "perturbation=-1e-5"),
    ("regulation", "scale=0"), ("regulation", "tail=0"), ("regulation", "tail=1.5"),
    ("observer_discrimination", "designs=[]"),
    ("observer_discrimination", 'designs=["paper_fault_patch_sensors.toml"]'),
    ("observer_discrimination", 'designs=["paper_fault.toml","paper_fault.toml"]'),
    ("observer_discrimination", 'designs=["paper_fault.toml","mine.toml"]'),
    ("observer_discrimination", 'designs="paper_fault.toml"'),
]


@pytest.mark.parametrize(("name", "option"), BAD)
def test_bad_option_exits_2_naming_it_and_creates_nothing(capsys, no_simulation, name, option):
    key = option.split("=")[0]
    assert experiments_cli.main([name, "--quick", "--set", option]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --set {key}: expected ") and err.count("\n") == 1, err
    assert not any(no_simulation.iterdir())
    assert experiments_cli.main([name, "--set", option, "--out",
                                 str(no_simulation / "explicit")]) == 2
    assert not any(no_simulation.iterdir())


@pytest.mark.parametrize("option", ["sensor_noise=true", "initial_estimate_error=1e-9"])
def test_observer_perturbations_need_the_observer(capsys, no_simulation, option):
    argv = ["controlled", "--quick", "--set", "observer=false", "--set", option]
    assert experiments_cli.main(argv) == 2
    assert capsys.readouterr().err.startswith(f"error: --set {option.split('=')[0]}: only "
                                              f"with the observer")
    assert not any(no_simulation.iterdir())


def test_empty_out_exits_2_naming_out(capsys, no_simulation):
    """``--out ''`` would be the working directory (``Path("") == Path(".")``)."""
    assert experiments_cli.main(["controlled", "--quick", "--out", ""]) == 2
    assert capsys.readouterr().err.startswith("error: --out '': expected a path, got an empty")
    assert not any(no_simulation.iterdir())


@pytest.mark.parametrize("name", registry.NAMES)
def test_every_option_has_a_rule_and_its_default_passes(name):
    for quick in (False, True):
        options = registry.get(name).options(quick)
        assert set(options) <= set(OPTION_RULES), sorted(set(options) - set(OPTION_RULES))
        assert override_options(options, options) == options


@pytest.mark.parametrize(("name", "overrides"), [
    ("controlled", {"atol": {"slip": 1e-5}}), ("controlled", {"atol": {}}),
    ("controlled", {"atol": 1e-5}), ("controlled", {"stop_slip_error": 0}),
    ("controlled", {"stop_slip_error": 1e-3, "asymmetry_seed": 3, "noise_seed": 2 ** 70}),
    ("controlled", {"asymmetry": 0.5, "initial_estimate_error": 0, "method": "auto"}),
    ("controlled", {"observer": False, "sensor_noise": False, "step_matrices": "krylov"}),
    ("uncontrolled", {"method": "timestepping", "atol": 1e-8, "t_end": 5}),
    ("regulation", {"tail": 1.0, "scale": 2.0}),
    ("observer_discrimination", {"designs": ["paper_fault.toml"], "stop_slip_error": 0}),
])
def test_valid_overrides_are_kept(name, overrides):
    options = registry.get(name).options(True)
    assert override_options(options, overrides) == {**options, **overrides}


def test_one_function_serves_the_sweep_spec():
    """The sweep spec's ``set = {...}`` goes through ``override_options`` too."""
    options = registry.get("controlled").options(True)
    for bad in ({"atol": {"slip": math.nan}}, {"noise_seed": 1.5}, {"law": "foo"}):
        with pytest.raises(ExperimentError, match=f"--set {next(iter(bad))}: expected"):
            override_options(options, bad)


def test_an_option_the_parameter_set_cannot_take_is_refused_before_anything_is_created(
        capsys, no_simulation):
    """``asymmetry`` on a set without mirror geometry (the two-block set) was exit 2 only once
    the results directory existed: ``Experiment.check_parameters`` runs before it."""
    from pathlib import Path

    two_block = Path(__file__).parent / "data" / "valid_two_block.toml"
    assert experiments_cli.main(["controlled", "--quick", "--params", str(two_block),
                                 "--set", "asymmetry=0.01"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --set asymmetry: geometry: the parameter set has no "
                          "element_x") and err.count("\n") == 1
    assert not any(no_simulation.iterdir())
