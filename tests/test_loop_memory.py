"""The closed loop's memory check (sim/loop_memory.py): a loop whose simulator would not fit
is refused before it is built, naming the field, the estimate and what fits (exit 2)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import experiments.__main__ as experiments_cli
import sim.lcp
from passivity_cert.model.errors import ParameterError
from sim import loop_memory
from sim.timestepping import step

GB = 10**9


def test_a_loop_that_fits_folded_is_refused_naming_the_mirror():
    """10,000 elements on every element need 30.45 GB (14 arrays of 0.8 GB, 50 MB, and two
    step operators of 2 step sizes with W, What and 4 arrays of block inverses each); with
    10 GB available the fold (7.65 GB) fits: the field is ``mirror``, with why it is
    unfolded."""
    assert loop_memory.loop_memory_estimate(10_000) == 14 * 8e8 + 5e7 + 2 * 2 * 6 * 8e8
    with pytest.raises(ParameterError) as info:
        loop_memory.require_loop_memory(10_000, 10_000, "fold refused: asymmetry 0.01",
                                        available=10 * GB)
    text = str(info.value)
    assert info.value.key == "mirror"
    for part in ("30.4 GB", "10 GB", "asymmetry 0.01", "folds onto 5000 elements",
                 "7.65 GB", "at most about 5721 elements"):
        assert part in text, part


def test_the_records_of_the_run_count():
    """A year at h_max = 2e4 s records at least 1555 steps of RECORD_NUMBERS numbers per
    element, held twice (the rows and the result's copy), once more on every element when
    folded; a loop that fits only without them is refused, naming them."""
    steps, numbers = 1555, 8 * loop_memory.RECORD_NUMBERS
    for kind in ("dense", "krylov"):
        assert (loop_memory.loop_memory_estimate(10_000, kind, steps)
                - loop_memory.loop_memory_estimate(10_000, kind)) == numbers * steps * 20_000
        assert (loop_memory.loop_memory_estimate(5000, kind, steps, 10_000)
                - loop_memory.loop_memory_estimate(5000, kind)) == numbers * steps * 20_000
    bare = loop_memory.loop_memory_estimate(5000)
    loop_memory.require_loop_memory(10_000, 5000, "", available=bare)
    with pytest.raises(ParameterError) as info:
        loop_memory.require_loop_memory(10_000, 5000, "", available=bare, steps=steps)
    assert "the records of at least 1555 steps" in str(info.value)
    assert loop_memory.largest_loop(10 * GB, "krylov", steps) < loop_memory.largest_loop(
        10 * GB, "krylov")


def test_a_loop_that_fits_nowhere_is_refused_naming_the_grid():
    """Folded or on an odd count, with too little memory: ``fault.nx`` and the largest grid."""
    for simulated, elements in ((5000, 10_000), (9999, 9999)):
        with pytest.raises(ParameterError) as info:
            loop_memory.require_loop_memory(elements, simulated, "", available=GB)
        assert info.value.key == "fault.nx" and "at most about 826 elements" in str(info.value)


def test_a_loop_that_fits_or_an_unknown_memory_passes(monkeypatch):
    """Within the memory, or /proc/meminfo unreadable: no refusal."""
    loop_memory.require_loop_memory(10_000, 5000, "", available=8 * GB)
    loop_memory.require_loop_memory(10_000, 10_000, "", available=32 * GB)
    monkeypatch.setattr(loop_memory, "available_memory", lambda: None)
    loop_memory.require_loop_memory(10**7, 10**7, "")


def test_controlled_exits_2_before_simulating(monkeypatch, capsys, tmp_path):
    """`python -m experiments controlled` with too little memory for its loop: exit 2 and the
    field named, before any simulation (the paper's 100 elements run unfolded; 100 kB fit
    neither the dense 64 MB nor the products' 51 MB)."""
    monkeypatch.setattr(loop_memory, "available_memory", lambda: 10**5)
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "mirror" in err or "fault.nx" in err
    assert "needs about" in err and "MemAvailable" in err


def test_step_matrices_as_products_where_only_they_fit():
    """auto: dense where its estimate fits, the products (11 x 8 n^2) where only they fit; an
    explicit choice is checked as asked; an unknown one names the field."""
    assert loop_memory.loop_memory_estimate(10_000, "krylov") == 11 * 8 * 10**8 + 5e7
    # below 9216 elements the block factors' floor counts: at n = 1600 tracemalloc measured
    # an 8.91-array peak, plus about 2 for eigh (sim.loop_memory.KRYLOV_LOOP_MATRICES)
    assert loop_memory.loop_memory_estimate(1600, "krylov") >= 10.9 * 8 * 1600**2
    choice, why = loop_memory.choose_step_matrices("auto", 10_000, 10_000, "", 10 * GB)
    assert choice == "krylov" and "30.4 GB" in why and "about 8.85 GB" in why
    assert loop_memory.choose_step_matrices("auto", 10_000, 10_000, "", 32 * GB)[0] == "dense"
    assert loop_memory.choose_step_matrices("krylov", 10_000, 10_000, "", 9 * GB) == (
        "krylov", "asked for")
    with pytest.raises(ParameterError) as info:
        loop_memory.choose_step_matrices("dense", 10_000, 10_000, "mirror = false", 10 * GB)
    assert info.value.key == "mirror"
    with pytest.raises(ParameterError) as info:
        loop_memory.choose_step_matrices("krylov", 10_000, 10_000, "", 4 * GB)
    assert info.value.key == "step_matrices" and "at most about 6644 elements" in str(
        info.value)
    with pytest.raises(ParameterError) as info:
        loop_memory.choose_step_matrices("auto", 10_000, 10_000, "", GB)
    assert info.value.key == "fault.nx" and "krylov about 8.85 GB" in str(info.value)
    with pytest.raises(ParameterError, match="expected auto, dense or krylov"):
        loop_memory.choose_step_matrices("sparse", 100, 100, "")


def test_controlled_names_an_unknown_step_matrices(capsys, tmp_path):
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--set", "step_matrices=sparse", "--out", str(tmp_path)])
    assert code == 2 and "step_matrices" in capsys.readouterr().err


def test_controlled_takes_the_products_where_only_they_fit(monkeypatch, tmp_path):
    """60 MB available (the products' estimate 51 MB with the block factors' floor, dense
    64 MB): the paper's loop runs with its step matrices as products, and its summary says so
    and why."""
    monkeypatch.setattr(loop_memory, "available_memory", lambda: 60 * 10**6)
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--out", str(tmp_path)])
    assert code in (0, 1)  # the quick run's verdicts (docs/experiments.md), not a refusal
    summary = json.loads(next(tmp_path.rglob("summary.json")).read_text())
    assert summary["step_matrices"]["choice"] == "krylov"
    assert "0.064 GB" in summary["step_matrices"]["reason"]


def _spd(n: int, seed: int) -> np.ndarray:
    a = np.random.default_rng(seed).standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


def _fill(cache: sim.lcp.FactorCache, sets: int, rng: np.random.Generator) -> None:
    """Ask ``cache`` for the inverses of ``sets`` random sets of n / 2 free entries (the
    largest blocks a cache with W's inverse keeps)."""
    n = cache.W.shape[0]
    for _ in range(sets):
        state = np.ones(n, dtype=np.int8)
        state[rng.choice(n, n // 2, replace=False)] = 0
        cache.block_inverse(state)


def _held(cache: sim.lcp.FactorCache) -> int:
    return sum(entry[0].nbytes for entry in cache._entries.values())


def test_a_factor_cache_holds_at_most_its_bound(monkeypatch):
    """``sim.lcp.factor_cache_bytes``: fed its largest blocks, a FactorCache of W with its
    inverse reaches the bound and never passes it, whether its 32 entries bind (the default
    budget at n = 40) or its bytes (a budget of 5.5 blocks: 5 kept; of half a block: the
    one just computed)."""
    n, block = 40, 8 * 20 * 20
    W = _spd(n, 3)
    rng = np.random.default_rng(4)
    for budget, most in ((None, 32 * block), (5.5 * block, 5 * block), (0.5 * block, block)):
        if budget is not None:
            monkeypatch.setattr(sim.lcp, "FACTOR_BYTES", budget)
            monkeypatch.setattr(sim.lcp, "FACTOR_W_MULTIPLE", 0.0)
        cache = sim.lcp.FactorCache(W, inverse=np.linalg.inv(W), symmetric=True)
        peak = 0
        for _ in range(40):
            _fill(cache, 2, rng)
            peak = max(peak, _held(cache))
        assert peak == most
        assert most <= sim.lcp.factor_cache_bytes(n) < most + block


def test_a_step_operator_holds_at_most_its_bound(monkeypatch):
    """``sim.timestepping.step.step_operator_bytes``: a StepOperator whose budget holds 3
    step sizes, visited on 10 of them in turn with each FactorCache filled, holds exactly
    its bound of W, What and kept inverses at its fullest."""
    n = 40
    monkeypatch.setattr(step, "STEP_CACHE_BYTES", 3.5 * 16 * n * n)
    assert step.cached_step_sizes(n) == 3
    K = _spd(n, 5)
    op = step.StepOperator(np.eye(n), K, 0.1 * K)
    rng = np.random.default_rng(6)
    peak = 0
    for h in np.tile(np.geomspace(0.1, 100.0, 10), 2):
        _fill(op.entry(h, 0.5)[2], 40, rng)
        peak = max(peak, sum(W.nbytes + what.nbytes + _held(cache)
                             for W, what, cache in op._cache.values()))
    assert peak == step.step_operator_bytes(n) == 3 * (16 * n * n + 32 * 8 * 20 * 20)


_TRACED_LOOP = """
import json, sys, tracemalloc
sys.path.insert(0, sys.argv[1])
from fault_cases import ATOL, fault_parameters
from sim.mirror_loop import mirrored_closed_loop
from sim.timestepping import integrate
params = fault_parameters(10, 10)
tracemalloc.start()
loop, _ = mirrored_closed_loop(params, "actuated", observer=True, mirror=False,
                               step_matrices="dense")
res = integrate(loop.plant, (0.0, 20 * 86400.0), loop.initial_state,
                controller=loop.controller, rtol=1e-3, atol=dict(ATOL), h0=1.0, h_max=2e4,
                step_matrices="dense")
numbers = sum(getattr(res, name).shape[1] for name in
              ("slip", "displacement", "velocity", "controller_state", "pressure"))
print(json.dumps({"peak": tracemalloc.get_traced_memory()[1], "n": params.n,
                  "status": res.status, "steps": res.counters["steps"],
                  "numbers": numbers + params.n / 8}))
"""


def test_the_dense_loop_stays_within_its_estimate():
    """tracemalloc of the unfolded observer loop on the generated 10 x 10 fault, 20 days, in a
    fresh interpreter as a user runs it (the parameter set built before tracing; what the
    loop's first steps import counts): its peak is within the a priori estimate with the
    records of its 86 steps at h_max (measured 22 MB, where the flat 24 arrays of before gave
    1.9 MB), and what it records per step (slip, u, v, the controller state, the pressures,
    the int8 modes: 7.1 numbers per element) within RECORD_NUMBERS."""
    import subprocess

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    out = subprocess.run([sys.executable, "-c", _TRACED_LOOP, str(bench)], check=True,
                         capture_output=True, text=True, timeout=600)
    run = json.loads(out.stdout.splitlines()[-1])
    assert run["status"] == "success" and run["steps"] > 50
    assert 1.5e7 < run["peak"] <= loop_memory.loop_memory_estimate(
        run["n"], "dense", int(20 * 86400 / 2e4))
    assert 7 * run["n"] < run["numbers"] <= loop_memory.RECORD_NUMBERS * run["n"]


def test_controlled_counts_its_records(monkeypatch, capsys, tmp_path):
    """`python -m experiments controlled --quick` (2 days at h_max 2e4 s: at least 8 recorded
    steps) with records made large: exit 2 naming them, before any simulation."""
    monkeypatch.setattr(loop_memory, "RECORD_NUMBERS", 10**9)
    code = experiments_cli.main(["controlled", "--quick", "--no-figures", "--no-cache",
                                 "--out", str(tmp_path)])
    assert code == 2 and "the records of at least 8 steps" in capsys.readouterr().err
