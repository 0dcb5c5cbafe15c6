"""Block inverses of ``sim.lcp.FactorCache`` obtained by updating a kept block."""

from __future__ import annotations

import numpy as np
import pytest

from sim.lcp import _UPDATE_MIN, FactorCache


def _spd(n: int, seed: int) -> np.ndarray:
    A = np.random.default_rng(seed).standard_normal((n, n))
    return A @ A.T / n + np.eye(n)


@pytest.mark.parametrize("with_inverse", [False, True])
def test_updated_blocks_are_the_inverses(with_inverse: bool) -> None:
    n = 4 * _UPDATE_MIN
    W = _spd(n, 0)
    cache = FactorCache(W, inverse=np.linalg.inv(W) if with_inverse else None)
    rng = np.random.default_rng(1)
    state = np.where(rng.random(n) < 0.7, 1, 0).astype(np.int64)
    if with_inverse:  # the primal form inverts the block at a bound: make it the smaller one
        state = 1 - state
    cache.block_inverse(state)
    for step in range(20):  # a chain of updates: drop some entries, add others
        flip = rng.choice(n, size=1 + step % 5, replace=False)
        state[flip] = 1 - state[flip]
        inverse, primal = cache.block_inverse(state)
        free = state == 0
        idx = np.flatnonzero(~free if primal else free)
        source = cache.inverse if primal else W
        block = source[np.ix_(idx, idx)]
        assert np.max(np.abs(inverse @ block - np.eye(idx.size))) < 1e-10
    assert any(entry[3] > 0 for entry in cache._entries.values())  # updates were used


def test_small_blocks_are_inverted() -> None:
    n = _UPDATE_MIN
    cache = FactorCache(_spd(n, 2))
    state = np.zeros(n, dtype=np.int64)
    state[:3] = 1
    cache.block_inverse(state)
    state[3] = 1
    cache.block_inverse(state)
    assert all(entry[3] == 0 for entry in cache._entries.values())


def test_symmetry_test_is_exact() -> None:
    """``FactorCache`` takes W as symmetric exactly when W == W^T bit for bit (a NaN or one
    last-bit asymmetry makes it the general case), unless the caller states it."""
    W = _spd(9, 3)
    W = 0.5 * (W + W.T)
    assert FactorCache(W).symmetric
    for i, j in ((8, 0), (0, 8), (5, 4)):
        bent = W.copy()
        bent[i, j] = np.nextafter(bent[i, j], np.inf)
        assert not FactorCache(bent).symmetric
    nan = W.copy()
    nan[2, 2] = np.nan
    assert not FactorCache(nan).symmetric
    assert not FactorCache(W, symmetric=False).symmetric
