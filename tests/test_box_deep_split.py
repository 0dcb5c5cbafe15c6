"""``check --box ... --split DEPTH`` at any depth: the bisection is iterative and stops at
floating-point resolution (a deep split once died of Python's recursion limit, which
``np.unique`` in the element grouping reported as ``TypeError: Cannot compare structured
arrays``)."""

import inspect
import sys
from pathlib import Path

import numpy as np
import pytest

from passivity_cert.box.certify import certify_box
from passivity_cert.box.keys import parse_box
from passivity_cert.checks.sector import _unique_rows

TWO_BLOCK = Path(__file__).parent / "data" / "valid_two_block.toml"
# cond1: lambda_delta > (l_delta + w)/mu_min = (3e6 + 1)/0.5 = 6000002 Pa/m exactly, so every
# box [6000002, b] fails and its upper half certifies: a chain down to one ulp
BOUNDARY_BOX = ["control.lambda_delta=6000002:7e6"]


def _chain(split: int):
    return certify_box(TWO_BLOCK, parse_box(BOUNDARY_BOX), split=split,
                       checks=["cond1_lambda_delta"])


def test_split_deeper_than_float_resolution_stops_at_one_ulp():
    result = _chain(2000)              # the recursive split died at depth ~980 here
    failed = [leaf for leaf in result.leaves if not leaf.certified]
    assert len(result.leaves) == 51 and len(failed) == 1
    axis = failed[0].box.axes[0]
    assert axis.lo == 6000002.0 and axis.hi == np.nextafter(6000002.0, np.inf)


def test_split_does_not_recurse(monkeypatch):
    """50 levels under a recursion limit that leaves ~40 frames below this test's: a split
    that recursed once per level would raise."""
    limit = len(inspect.stack()) + 60
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(limit)
    try:
        result = _chain(60)
    finally:
        sys.setrecursionlimit(old)
    assert len(result.leaves) == 51


@pytest.mark.parametrize("seed", range(20))
def test_unique_rows_is_numpy_unique(seed):
    rng = np.random.default_rng(seed)
    table = rng.integers(-2, 3, size=(int(rng.integers(1, 40)), int(rng.integers(1, 6))))
    table = table.astype(float) * 0.5
    rows, first, inverse = np.unique(table, axis=0, return_index=True, return_inverse=True)
    got = _unique_rows(table)
    assert np.array_equal(got[0], rows) and np.array_equal(got[1], first)
    assert np.array_equal(got[2], inverse.reshape(-1))
