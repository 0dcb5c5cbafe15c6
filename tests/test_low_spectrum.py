"""The lowest eigenpairs (Lanczos, a shift below the spectrum, shift-invert; the inertia of an
indefinite factorisation for the count) against the dense solver."""

import numpy as np
import pytest
import scipy.linalg

from passivity_cert.verify import low_spectrum
from passivity_cert.verify.low_spectrum import (
    DENSE_EIGENVALUE_LIMIT,
    LOW_SPECTRUM_LIMIT,
    eigenpairs_below,
    lowest_eigenpair,
)

N = DENSE_EIGENVALUE_LIMIT + 40


def _matrix(values: np.ndarray, seed: int = 0) -> np.ndarray:
    """Q diag(values) Q^T with a random orthogonal Q, exactly symmetric."""
    Q = np.linalg.qr(np.random.default_rng(seed).standard_normal((values.size,) * 2))[0]
    A = (Q * values) @ Q.T
    return np.triu(A) + np.triu(A, 1).T


def _spectrum(negative: list[float]) -> np.ndarray:
    """A stiffness-like spectrum: the given negatives, the rest from 1e6 to 1e10."""
    return np.concatenate([negative, np.geomspace(1e6, 1e10, N - len(negative))])


def _no_dense(monkeypatch):
    """Make the dense fallback fail the test (the Lanczos route must answer)."""
    def refuse(*args, **kwargs):
        raise AssertionError("dense eigh called")
    monkeypatch.setattr(low_spectrum.scipy.linalg, "eigh", refuse)


def _reference(A: np.ndarray, upper: float) -> tuple[np.ndarray, np.ndarray]:
    return scipy.linalg.eigh(A, subset_by_value=(-np.inf, upper))


@pytest.mark.parametrize("negative", [[], [-3e7], [-5e7, -3e7, -2.2e7, -4e5]])
def test_eigenpairs_below_match_the_dense_solver(monkeypatch, negative):
    """The negatives lie farther from 0 than hundreds of positive eigenvalues (as a
    stiffness's do): all of them, to the rounding of the matrix (n u ||A||)."""
    A = _matrix(_spectrum(negative))
    ref_nu, ref_phi = _reference(A, 0.0)
    _no_dense(monkeypatch)
    nu, phi = eigenpairs_below(A, 0.0)
    assert nu.shape == (len(negative),) and phi.shape == (N, len(negative))
    np.testing.assert_allclose(nu, ref_nu, rtol=0, atol=1e-14 * 1e10)
    np.testing.assert_allclose(np.abs(phi.T @ ref_phi), np.eye(len(negative)), atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(phi, axis=0), 1.0, rtol=1e-14)


@pytest.mark.parametrize(("negative", "upper"), [([-2e7, -1e6], 5e5), ([-2e7, -1e6], -5e6),
                                                 ([], -1e5), ([-3e5, -2e5], -2.5e5)])
def test_eigenpairs_below_any_value(monkeypatch, negative, upper):
    A = _matrix(_spectrum(negative), seed=7)
    ref_nu, _ = _reference(A, upper)
    _no_dense(monkeypatch)
    nu, _ = eigenpairs_below(A, upper)
    assert nu.size == ref_nu.size
    np.testing.assert_allclose(nu, ref_nu, rtol=0, atol=1e-14 * 1e10)


@pytest.mark.parametrize("negative", [[], [-2e7, -1e6], [-1e5]])
def test_lowest_eigenpair(monkeypatch, negative):
    A = _matrix(_spectrum(negative), seed=3)
    w, V = scipy.linalg.eigh(A, subset_by_index=[0, 0])
    _no_dense(monkeypatch)
    lam, v = lowest_eigenpair(A)
    assert lam == pytest.approx(w[0], rel=0, abs=1e-14 * 1e10)
    assert abs(v @ V[:, 0]) == pytest.approx(1.0, abs=1e-10)
    assert np.linalg.norm(v) == pytest.approx(1.0, rel=1e-14)


def test_inertia_counts_two_by_two_blocks():
    """Bunch-Kaufman takes 2 x 2 pivots on a zero diagonal; the inertia still counts right."""
    A = np.zeros((N, N))
    idx = np.arange(0, N - 1, 2)
    A[idx, idx + 1] = A[idx + 1, idx] = np.linspace(1.0, 2.0, idx.size)   # eigenvalues +-b
    A[idx[:3], idx[:3]] = 5.0                                  # [[5, b], [b, 0]]: one negative
    A[idx[3:6] + 1, idx[3:6] + 1] = -7.0                       # [[0, b], [b, -7]]: one
    lam = np.linalg.eigvalsh(A)
    _, d, _ = scipy.linalg.ldl(A)
    assert np.count_nonzero(np.diag(d, 1)) > 0                 # 2 x 2 blocks were taken
    for upper in (0.0, -3.0, 4.0):
        assert low_spectrum._count_below(A, upper) == np.sum(lam < upper)
    assert low_spectrum._count_below(np.zeros((N, N)), 0.0) is None      # singular


def test_many_negatives_go_to_the_dense_solver(monkeypatch):
    negative = list(-np.geomspace(1e5, 1e7, LOW_SPECTRUM_LIMIT + 1))
    A = _matrix(_spectrum(negative), seed=5)
    calls = []
    dense = scipy.linalg.eigh
    monkeypatch.setattr(low_spectrum.scipy.linalg, "eigh",
                        lambda *a, **k: calls.append(1) or dense(*a, **k))
    nu, _ = eigenpairs_below(A, 0.0)
    assert calls and nu.size == len(negative)


def test_small_matrices_keep_the_dense_answer():
    A = _matrix(np.concatenate([[-2.0, -1.0], np.linspace(1.0, 5.0, 48)]), seed=2)
    nu, phi = eigenpairs_below(A, 0.0)
    ref = scipy.linalg.eigh(A, subset_by_value=(-np.inf, 0.0))
    assert np.array_equal(nu, ref[0]) and np.array_equal(phi, ref[1])
    lam, v = lowest_eigenpair(A)
    ref = scipy.linalg.eigh(A, subset_by_index=[0, 0])
    assert lam == ref[0][0] and np.array_equal(v, ref[1][:, 0])


def test_ritz_values_that_contradict_the_inertia_go_to_the_dense_solver(monkeypatch):
    A = _matrix(_spectrum([-3e7]), seed=9)
    ref_nu, ref_phi = _reference(A, 0.0)
    monkeypatch.setattr(low_spectrum, "lowest_pairs",
                        lambda B, k: (np.full(k, 1.0), np.eye(B.shape[0])[:, :k]))
    nu, phi = eigenpairs_below(A, 0.0)
    assert np.array_equal(nu, ref_nu) and np.array_equal(phi, ref_phi)
