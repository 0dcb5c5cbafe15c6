"""The closed loop's memory check (sim/loop_memory.py): a loop whose simulator would not fit
is refused before it is built, naming the field, the estimate and what fits (exit 2)."""

from __future__ import annotations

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
    field named, before any simulation (the paper's 100 elements run unfolded)."""
    monkeypatch.setattr(loop_memory, "available_memory", lambda: 10**6)
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "mirror" in err or "fault.nx" in err
    assert "needs about" in err and "MemAvailable" in err
