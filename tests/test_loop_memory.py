"""The closed loop's memory check (sim/loop_memory.py): a loop whose simulator would not fit
is refused before it is built, naming the field, the estimate and what fits (exit 2)."""

from __future__ import annotations

import json

import pytest

import experiments.__main__ as experiments_cli
from passivity_cert.model.errors import ParameterError
from sim import loop_memory

GB = 10**9


def test_a_loop_that_fits_folded_is_refused_naming_the_mirror():
    """10,000 elements on every element need 24 x 8 x 1e8 bytes = 19.2 GB; with 10 GB
    available the fold (4.8 GB) fits: the field is ``mirror``, with why it is unfolded."""
    assert loop_memory.loop_memory_estimate(10_000) == 24 * 8 * 10**8
    with pytest.raises(ParameterError) as info:
        loop_memory.require_loop_memory(10_000, 10_000, "fold refused: asymmetry 0.01",
                                        available=10 * GB)
    text = str(info.value)
    assert info.value.key == "mirror"
    for part in ("19.2 GB", "10 GB", "asymmetry 0.01", "folds onto 5000 elements",
                 "4.8 GB", "at most about 7216 elements"):
        assert part in text, part


def test_a_loop_that_fits_nowhere_is_refused_naming_the_grid():
    """Folded or on an odd count, with too little memory: ``fault.nx`` and the largest grid."""
    for simulated, elements in ((5000, 10_000), (9999, 9999)):
        with pytest.raises(ParameterError) as info:
            loop_memory.require_loop_memory(elements, simulated, "", available=GB)
        assert info.value.key == "fault.nx" and "at most about 2282 elements" in str(info.value)


def test_a_loop_that_fits_or_an_unknown_memory_passes(monkeypatch):
    """Within the memory, or /proc/meminfo unreadable: no refusal."""
    loop_memory.require_loop_memory(10_000, 5000, "", available=5 * GB)
    loop_memory.require_loop_memory(10_000, 10_000, "", available=20 * GB)
    monkeypatch.setattr(loop_memory, "available_memory", lambda: None)
    loop_memory.require_loop_memory(10**7, 10**7, "")


def test_controlled_exits_2_before_simulating(monkeypatch, capsys, tmp_path):
    """`python -m experiments controlled` with too little memory for its loop: exit 2 and the
    field named, before any simulation (the paper's 100 elements run unfolded; 100 kB fit
    neither the dense 1.92 MB nor the products' 0.8 MB)."""
    monkeypatch.setattr(loop_memory, "available_memory", lambda: 10**5)
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "mirror" in err or "fault.nx" in err
    assert "needs about" in err and "MemAvailable" in err


def test_step_matrices_as_products_where_only_they_fit():
    """auto: dense where 24 x 8 n^2 fits, the products (10 x 8 n^2) where only they fit; an
    explicit choice is checked as asked; an unknown one names the field."""
    assert loop_memory.loop_memory_estimate(10_000, "krylov") == 10 * 8 * 10**8
    # below 9216 elements the block factors' floor counts: at n = 1600 tracemalloc measured
    # an 8.91-array peak, plus about 2 for eigh (sim.loop_memory.KRYLOV_LOOP_MATRICES)
    assert loop_memory.loop_memory_estimate(1600, "krylov") >= 10.9 * 8 * 1600**2
    choice, why = loop_memory.choose_step_matrices("auto", 10_000, 10_000, "", 10 * GB)
    assert choice == "krylov" and "19.2 GB" in why and "about 8 GB" in why
    assert loop_memory.choose_step_matrices("auto", 10_000, 10_000, "", 20 * GB)[0] == "dense"
    assert loop_memory.choose_step_matrices("krylov", 10_000, 10_000, "", 8 * GB) == (
        "krylov", "asked for")
    with pytest.raises(ParameterError) as info:
        loop_memory.choose_step_matrices("dense", 10_000, 10_000, "mirror = false", 10 * GB)
    assert info.value.key == "mirror"
    with pytest.raises(ParameterError) as info:
        loop_memory.choose_step_matrices("krylov", 10_000, 10_000, "", 4 * GB)
    assert info.value.key == "step_matrices" and "at most about 7071 elements" in str(
        info.value)
    with pytest.raises(ParameterError) as info:
        loop_memory.choose_step_matrices("auto", 10_000, 10_000, "", GB)
    assert info.value.key == "fault.nx" and "krylov about 8 GB" in str(info.value)
    with pytest.raises(ParameterError, match="expected auto, dense or krylov"):
        loop_memory.choose_step_matrices("sparse", 100, 100, "")


def test_controlled_names_an_unknown_step_matrices(capsys, tmp_path):
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--set", "step_matrices=sparse", "--out", str(tmp_path)])
    assert code == 2 and "step_matrices" in capsys.readouterr().err


def test_controlled_takes_the_products_where_only_they_fit(monkeypatch, tmp_path):
    """1.6 MB available (the products' estimate 1.4 MB with the block factors' floor, dense
    1.92 MB): the paper's loop runs with its step matrices as products, and its summary
    says so and why."""
    monkeypatch.setattr(loop_memory, "available_memory", lambda: 16 * 10**5)
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--out", str(tmp_path)])
    assert code in (0, 1)  # the quick run's verdicts (docs/experiments.md), not a refusal
    summary = json.loads(next(tmp_path.rglob("summary.json")).read_text())
    assert summary["step_matrices"]["choice"] == "krylov"
    assert "0.00192 GB" in summary["step_matrices"]["reason"]
