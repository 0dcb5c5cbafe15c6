"""Rigorous positive-definiteness: the verifier never accepts what exact arithmetic rejects."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from passivity_cert.results import Status
from passivity_cert.verify.rigorous import (
    CHOLESKY_BLOCK,
    DENSE_EIGENVALUE_LIMIT,
    floating_cholesky_succeeds,
    lambda_min_estimate,
    lyapunov_matrix,
    rump_constant,
    verify_lyapunov_decay,
    verify_positive_definite,
)


def exact_positive_definite(A, shift=0.0) -> bool:
    """Exact rational LDL^T (Gaussian elimination without pivoting) of A - shift I."""
    n = len(A)
    M = [[Fraction(float(A[i][j])) - (Fraction(float(shift)) if i == j else 0)
          for j in range(n)] for i in range(n)]
    for k in range(n):
        if M[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = M[i][k] / M[k][k]
            for j in range(k + 1, n):
                M[i][j] -= f * M[k][j]
    return True


small_ints = st.integers(min_value=-4, max_value=4)


@st.composite
def integer_matrices(draw, max_n=5):
    n = draw(st.integers(1, max_n))
    k = draw(st.integers(1, max_n))
    return np.array(draw(st.lists(st.lists(small_ints, min_size=n, max_size=n),
                                  min_size=k, max_size=k)), dtype=float)


@st.composite
def hard_symmetric(draw):
    """Gram matrices (often singular), minus scaled e_k e_k^T, plus tiny perturbations."""
    B = draw(integer_matrices())
    G = B.T @ B
    n = G.shape[0]
    kind = draw(st.sampled_from(["gram", "minus_ek", "tiny_plus", "tiny_minus", "symmetric"]))
    k = draw(st.integers(0, n - 1))
    scale = 2.0 ** draw(st.integers(-60, 2))
    if kind == "minus_ek":
        G[k, k] -= scale
    elif kind == "tiny_plus":
        G = G + scale * np.eye(n)
    elif kind == "tiny_minus":
        E = np.zeros((n, n))
        E[k, :] = E[:, k] = scale
        G = G + E
        G[k, k] -= 3 * scale
    elif kind == "symmetric":
        S = np.array(draw(st.lists(st.lists(small_ints, min_size=n, max_size=n),
                                   min_size=n, max_size=n)), dtype=float)
        G = np.triu(S) + np.triu(S, 1).T
    return G * 2.0 ** draw(st.integers(-30, 30))


@settings(max_examples=400, deadline=None)
@given(hard_symmetric())
def test_never_accepts_what_exact_arithmetic_rejects(A):
    result = verify_positive_definite(A)
    if result.passed:
        assert exact_positive_definite(A)
        assert exact_positive_definite(A, result.lower_bound)
    else:
        assert result.witness is None or result.witness["eigenvector"].shape == (A.shape[0],)
        if result.witness is not None and result.witness["disproved"]:
            assert not exact_positive_definite(A)


@settings(max_examples=100, deadline=None)
@given(integer_matrices(), st.floats(0.0, 3.0))
def test_shifted_test_and_lower_bound_against_exact(B, shift):
    A = B.T @ B + np.eye(B.shape[1])
    result = verify_positive_definite(A, shift=shift)
    if result.passed:
        assert exact_positive_definite(A, shift)
        assert result.lower_bound >= shift
        assert exact_positive_definite(A, result.lower_bound)
    lam = np.linalg.eigvalsh(A)[0]
    if lam > shift + 1e-6 * (1 + lam):
        assert result.passed                 # clearly above the shift: must be proved


@settings(max_examples=100, deadline=None)
@given(integer_matrices())
def test_accepts_clearly_positive_definite(B):
    A = B.T @ B + np.eye(B.shape[1])          # lambda_min >= 1
    result = verify_positive_definite(A)
    assert result.passed
    assert 0.999 <= result.lower_bound <= np.linalg.eigvalsh(A)[0]


@settings(max_examples=150, deadline=None)
@given(integer_matrices(), st.integers(-1060, 1015), hard_symmetric())
def test_extreme_scales_exact_and_never_raise(B, e, H):
    # B^T B + I scaled by 2^e is exactly representable (subnormal entries included) and has
    # lambda_min >= 2^e: it must be proved at every scale (no overflow in Rump's constant, no
    # underflow floor swamping a tiny matrix); a hard matrix at that scale is never accepted
    # wrongly.
    A = np.ldexp(B.T @ B + np.eye(B.shape[1]), e)
    result = verify_positive_definite(A)
    assert result.passed
    assert exact_positive_definite(A, result.lower_bound)
    Hs = np.ldexp(H, min(e, 900))
    if np.all(np.isfinite(Hs)) and verify_positive_definite(Hs).passed:
        assert exact_positive_definite(Hs)


def test_plain_cholesky_accepts_an_indefinite_matrix_ours_rejects():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        a, b = rng.uniform(1, 4), rng.uniform(0.5, 2.0)
        for k in range(-4, 5):
            c = b * b / a
            for _ in range(abs(k)):
                c = np.nextafter(c, np.sign(k) * np.inf)
            A = np.array([[a, b], [b, c]])
            try:
                np.linalg.cholesky(A)
            except np.linalg.LinAlgError:
                continue
            if not exact_positive_definite(A):
                assert Fraction(a) * Fraction(float(c)) - Fraction(b) ** 2 <= 0
                assert verify_positive_definite(A).status is Status.FAIL
                return
    pytest.skip("this LAPACK build rejected every candidate")


def test_singular_gram_and_rank_deficient_rejected_with_witness():
    x = np.array([1.0, 2.0, -1.0, 3.0])
    A = np.outer(x, x) + np.outer(x[::-1], x[::-1])      # rank 2 in R^4
    result = verify_positive_definite(A)
    assert result.status is Status.FAIL
    v = result.witness["eigenvector"]
    assert abs(v @ A @ v) <= 1e-12 * np.linalg.norm(A) * (v @ v)


def test_indefinite_witness_disproves():
    A = np.array([[2.0, 3.0], [3.0, 2.0]])
    result = verify_positive_definite(A)
    assert result.status is Status.FAIL
    assert result.witness["disproved"]
    assert result.witness["rayleigh_quotient"] == pytest.approx(-1.0)
    np.testing.assert_allclose(np.abs(result.witness["eigenvector"]), [1.0, 1.0])


def test_one_by_one_exact():
    assert verify_positive_definite([[3.0]]).lower_bound == np.nextafter(3.0, 0.0)
    assert verify_positive_definite([[3.0]], shift=3.0).status is Status.FAIL
    assert verify_positive_definite([[-1e-300]]).status is Status.FAIL
    assert verify_positive_definite([[5e-324]]).passed


def test_non_finite_and_non_symmetric_inputs():
    r = verify_positive_definite([[1.0, np.nan], [np.nan, 1.0]])
    assert r.status is Status.FAIL and "NaN or inf" in r.reason
    A = np.array([[2.0, 1.0], [0.0, 2.0]])
    r = verify_positive_definite(A)
    assert r.status is Status.FAIL and "not exactly symmetric" in r.reason
    r = verify_positive_definite(A, symmetrize=True)     # symmetric part [[2, .5], [.5, 2]]
    assert r.passed and 1.49 < r.lower_bound < 1.5
    with pytest.raises(ValueError, match="square"):
        verify_positive_definite(np.ones((2, 3)))
    with pytest.raises(ValueError, match="real"):
        verify_positive_definite([[1.0 + 1.0j]])        # not silently its real part


def test_radius_enlarges_the_shift():
    A = np.diag([1.0, 1.0])
    assert verify_positive_definite(A, radius=np.full((2, 2), 0.4)).passed
    r = verify_positive_definite(A, radius=np.full((2, 2), 0.5))
    assert r.status is Status.FAIL           # A - [[.5,.5],[.5,.5]] is singular


def test_rump_constant_values():
    n = 10
    c = rump_constant(np.ones(n))
    gamma = 2 * (n + 2) * 2.0 ** -53 / (1 - 2 * (n + 2) * 2.0 ** -53)
    assert gamma / 2 * n <= c <= gamma / 2 * n * (1 + 1e-9)
    assert rump_constant(np.zeros(3)) >= 8 * 2.0 ** -1074 * 3 * 10   # underflow term


def exact_lyapunov(A, P, alpha):
    n = A.shape[0]
    Af = [[Fraction(float(A[i, j])) for j in range(n)] for i in range(n)]
    Pf = [[Fraction(float(P[i, j])) for j in range(n)] for i in range(n)]
    a2 = 2 * Fraction(float(alpha))
    return [[-(sum(Af[k][i] * Pf[k][j] + Pf[i][k] * Af[k][j] for k in range(n))
               + a2 * Pf[i][j]) for j in range(n)] for i in range(n)]


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.integers(0, 2 ** 32 - 1), st.floats(0.0, 2.0),
       st.integers(-40, 40))
def test_lyapunov_radius_encloses_exact_matrix(n, seed, alpha, e):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) * 2.0 ** e
    P = rng.standard_normal((n, n))
    P = np.triu(P) + np.triu(P, 1).T
    S = lyapunov_matrix(A, P, alpha)
    exact = exact_lyapunov(A, P, alpha)
    for i in range(n):
        for j in range(n):
            assert abs(exact[i][j] - Fraction(float(S.value[i, j]))) <= Fraction(
                float(S.radius[i, j]))


def test_lyapunov_decay_closed_form():
    # A = diag(-1, -3): P = I certifies every alpha < 1, never alpha >= 1.
    A = np.diag([-1.0, -3.0])
    assert verify_lyapunov_decay(A, np.eye(2), 0.999).passed
    assert verify_lyapunov_decay(A, np.eye(2), 1.0).status is Status.FAIL   # S singular
    nan_p = np.array([[1.0, np.nan], [np.nan, 1.0]])
    assert verify_lyapunov_decay(A, nan_p, 0.5).status is Status.FAIL      # not a ValueError
    res = verify_lyapunov_decay(A, np.eye(2), 1.01)
    assert not res.S_test.passed and res.S_test.witness["disproved"]
    np.testing.assert_allclose(np.abs(res.S_test.witness["eigenvector"]), [1.0, 0.0])


@pytest.mark.parametrize("B", [
    [[0.0]],
    [[1.0, 1.0], [1.0, 1.0]],                               # r_11^2 = 1 - 1 = 0 exactly
    [[4.0, 2.0, 2.0], [2.0, 5.0, 1.0], [2.0, 1.0, 1.0]],    # R = [[2, 1, 1], [0, 2, 0], [0, 0, 0]]
])
def test_an_exactly_zero_last_pivot_is_not_a_successful_factorisation(B):
    """Rump's hypothesis is a Cholesky that runs to completion with positive pivots; an exactly
    zero last pivot (no division follows it, so nothing overflows) must still be a failure."""
    B = np.array(B)
    assert not exact_positive_definite(B)
    assert floating_cholesky_succeeds(B) is False
    assert floating_cholesky_succeeds(B + 1e-3 * np.eye(len(B))) is True


def _singular_dense(n):
    """n I - J (J all ones): dense, integer entries, eigenvalues n and exactly 0 (vector 1)."""
    return n * np.eye(n) - np.ones((n, n))


@pytest.mark.parametrize("n", [CHOLESKY_BLOCK + 1, 3 * CHOLESKY_BLOCK + 7])
def test_blocked_test_never_proves_a_singular_dense_matrix_nor_a_tiny_shift_above_it(n):
    """Several panels of the blocked Cholesky: lambda_min = 0 exactly, so lambda_min > s is
    false for every s >= 0 however small (a margin of one ulp of the diagonal included) and
    true for every s < 0; the test proves it only for s below -(Rump's constant)."""
    A = _singular_dense(n)
    ulp = float(np.spacing(float(n - 1)))
    for s in (0.0, ulp, 1e-12, 1e-6):
        res = verify_positive_definite(A, shift=s)
        assert res.status is Status.FAIL, s
        v = res.witness["eigenvector"]
        assert np.allclose(v / v[0], 1.0, atol=1e-8)          # the null vector, 1
    assert verify_positive_definite(A, shift=1e-6).witness["disproved"]
    assert not verify_positive_definite(A, shift=-ulp).passed     # true, but below resolution
    proved = verify_positive_definite(A, shift=-1e-6)
    assert proved.passed and -1e-6 <= proved.lower_bound < 0.0


@pytest.mark.parametrize("n", [2 * CHOLESKY_BLOCK + 3, DENSE_EIGENVALUE_LIMIT + 50])
def test_blocked_lower_bound_brackets_the_laplacians_closed_form(n):
    """tridiag(-1, 2, -1): lambda_min = 4 sin^2(pi / (2 (n + 1))); the certified lower bound
    lies below it and within 1e-5 of it, a shift 1e-6 above it is disproved."""
    T = 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    lam = 4.0 * np.sin(np.pi / (2 * (n + 1))) ** 2
    res = verify_positive_definite(T)
    assert res.passed and lam * (1 - 1e-5) < res.lower_bound < lam * (1 - 1e-12)
    assert res.eigenvalue_estimate == pytest.approx(lam, rel=1e-9)
    above = verify_positive_definite(T, shift=lam * (1 + 1e-6))
    assert above.status is Status.FAIL and above.witness["disproved"]
    assert floating_cholesky_succeeds(T - lam * (1 - 1e-3) * np.eye(n))
    assert not floating_cholesky_succeeds(T - lam * (1 + 1e-3) * np.eye(n))


def test_lanczos_estimate_matches_the_dense_solver_and_rejects_an_indefinite_mass():
    n = DENSE_EIGENVALUE_LIMIT + 50
    rng = np.random.default_rng(3)
    X = rng.standard_normal((n, n))
    A = X @ X.T / n + np.eye(n)
    M = np.diag(rng.uniform(1.0, 3.0, n))
    dense = scipy.linalg.eigh(A, M, eigvals_only=True, subset_by_index=[0, 0])[0]
    assert lambda_min_estimate(A, M) == pytest.approx(dense, rel=1e-9)
    assert lambda_min_estimate(A) == pytest.approx(np.linalg.eigvalsh(A)[0], rel=1e-9)
    M[0, 0] = -1.0
    with pytest.raises(np.linalg.LinAlgError):
        lambda_min_estimate(A, M)


def test_failed_test_witness_above_the_dense_limit(monkeypatch):
    """A stiffness-like matrix with two negative directions: the witness is its lowest
    eigenpair (found without the dense solver), the estimate its eigenvalue, disproved."""
    from passivity_cert.verify import low_spectrum

    n = DENSE_EIGENVALUE_LIMIT + 50
    Q = np.linalg.qr(np.random.default_rng(8).standard_normal((n, n)))[0]
    lam = np.concatenate([[-3e7, -1e7], np.geomspace(1e6, 1e10, n - 2)])
    A = (Q * lam) @ Q.T
    A = np.triu(A) + np.triu(A, 1).T
    w, V = scipy.linalg.eigh(A, subset_by_index=[0, 0])

    def refuse(*args, **kwargs):
        raise AssertionError("dense eigh called")

    monkeypatch.setattr(low_spectrum.scipy.linalg, "eigh", refuse)
    res = verify_positive_definite(A)
    assert res.status is Status.FAIL and res.witness["disproved"]
    assert res.eigenvalue_estimate == pytest.approx(w[0], rel=0, abs=1e-14 * 1e10)
    v = np.asarray(res.witness["eigenvector"])
    assert abs(v @ V[:, 0]) / np.linalg.norm(v) == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize("n", [DENSE_EIGENVALUE_LIMIT - 10, DENSE_EIGENVALUE_LIMIT + 50])
def test_refined_shift_first_above_the_dense_limit(monkeypatch, n):
    """tridiag(-1, 2, -1): above the limit the refined shifts come first and the test at 0
    is not run, the unrefined answer is the pass at 0; below the limit the test at 0 runs
    first, as before.  The bound is the last shift tried, proved by its own test."""
    from passivity_cert.verify import rigorous

    T = 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    lam = 4.0 * np.sin(np.pi / (2 * (n + 1))) ** 2
    shifts = []
    real = rigorous._rump_test
    monkeypatch.setattr(rigorous, "_rump_test",
                        lambda B: shifts.append(2.0 - float(B[0, 0])) or real(B))
    answers = rigorous.verification_answers(T)
    monkeypatch.undo()
    assert answers[False].passed and answers[False].lower_bound == 0.0
    lower = answers[True].lower_bound
    assert answers[True].passed and lam * (1 - 1.1e-3) < lower < lam * (1 - 0.9e-6)
    first = [0.0] if n <= DENSE_EIGENVALUE_LIMIT else []
    assert shifts[:len(first)] == first and all(t > 0 for t in shifts[len(first):])
    assert shifts[-1] == pytest.approx(lower, rel=1e-12)
    assert rigorous.verification_answers(T, shift=lower, refine=False)[False].passed


def _frozen(A):
    """A read-only copy (what the memory remembers: nothing can change it)."""
    A = np.array(A, dtype=float)
    A.setflags(write=False)
    return A


def test_shared_verifications_answers_only_the_same_question_from_memory():
    from passivity_cert.verify.memory import shared_verifications

    A = _frozen(_singular_dense(5) + np.eye(5))
    inside = np.array(A)
    inside[2, 1] = inside[1, 2] = -1.5            # the same diagonal, first and last rows
    with shared_verifications():
        first = verify_positive_definite(A)
        assert verify_positive_definite(_frozen(A)) is first     # equal entries
        assert verify_positive_definite(A.copy()) is not first   # writable: asked afresh
        assert verify_positive_definite(A, refine=False) is not first
        assert verify_positive_definite(A, shift=0.5) is not first
        other = verify_positive_definite(_frozen(inside))
        assert other is not first and other.lower_bound < first.lower_bound
        assert verify_positive_definite(_frozen(inside)) is other
        wide = verify_positive_definite(A, radius=_frozen(np.full((5, 5), 0.5)))
        assert not wide.passed and first.passed          # the radius is part of the question
    assert verify_positive_definite(A) is not first      # the memory ends with the block


def _ldexp_scaling(B):
    """The power-of-two scaling entry by entry (``ldexp``), None when a nonzero entry's
    result is not a normal number (subnormal, flushed to zero or overflowing)."""
    d = np.diag(B)
    if not np.all((d > 0) & np.isfinite(d)):
        return None
    e = -np.ceil(0.5 * np.log2(d)).astype(np.int64)
    S = np.ldexp(B, e[:, None] + e[None, :])
    normal = np.isfinite(S) & (np.abs(S) >= np.finfo(float).tiny)
    return S if np.all(normal | (B == 0)) else None


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 9), st.integers(0, 2**32 - 1), st.integers(-1070, 960),
       st.one_of(st.integers(-40, 40), st.integers(-1065, 1015)))
def test_power_of_two_scaling_is_exact_or_refused(n, seed, e_off, e_diag):
    """The scaling D B D equals ldexp's, bit for bit, or is refused exactly when some entry
    would not be the exact product (subnormal, flushed to zero or overflowing): entries from
    2^-1074 to 2^1020, zeros, and diagonals whose factors 2^(e_i + e_j) are normal and not."""
    from passivity_cert.verify.rigorous import _power_of_two_scaling

    rng = np.random.default_rng(seed)
    B = np.ldexp(rng.uniform(0.5, 1.0, (n, n)) * rng.choice([-1.0, 1.0], (n, n)),
                 rng.integers(e_off, e_off + 60, (n, n)))
    B[rng.random((n, n)) < 0.2] = 0.0
    np.fill_diagonal(B, np.ldexp(rng.uniform(0.5, 1.0, n), e_diag + rng.integers(-3, 4, n)))
    with np.errstate(over="ignore", under="ignore"):
        S, ref = _power_of_two_scaling(B), _ldexp_scaling(B)
    assert (S is None) == (ref is None)
    if S is not None:
        assert np.array_equal(S, ref) and np.all(np.diag(S) <= 1.0)


@pytest.mark.parametrize("e", [-1060, -1000, -600, 0, 600, 1000])
def test_power_of_two_scaling_of_a_matrix_at_any_scale(e):
    """A well-scaled matrix times 2^e (down to subnormal entries) is scaled exactly, like
    ldexp's: its factors 2^(e_i + e_j) overflow or underflow near the ends of the range."""
    from passivity_cert.verify.rigorous import _power_of_two_scaling

    rng = np.random.default_rng(7)
    g = rng.standard_normal((6, 6))
    B = np.ldexp(g @ g.T + 6 * np.eye(6), e)
    S, ref = _power_of_two_scaling(B), _ldexp_scaling(B)
    assert S is not None and ref is not None and np.array_equal(S, ref)


def test_a_refined_question_leaves_the_unrefined_answer_a_fresh_test_gives():
    """Inside the memory a refined test also answers the same question unrefined (its first
    test): field for field what an unrefined test outside the memory returns."""
    from dataclasses import astuple

    from passivity_cert.verify.memory import shared_verifications

    A = _frozen(_singular_dense(7) + 0.5 * np.eye(7))
    fresh = verify_positive_definite(A, refine=False)
    with shared_verifications():
        refined = verify_positive_definite(A)
        derived = verify_positive_definite(A, refine=False)
    assert refined.passed and refined.lower_bound > 0.4 and fresh.lower_bound == 0.0
    assert astuple(derived)[:3] == astuple(fresh)[:3]
    assert repr(astuple(derived)) == repr(astuple(fresh))         # nan estimates included
    singular = _frozen(_singular_dense(7))
    with shared_verifications():
        failed = verify_positive_definite(singular)
        assert verify_positive_definite(singular, refine=False) is failed


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from([1.0, 2.5e-310, 3e300, 0.0, -0.0, -1.0, np.inf, np.nan,
                                 7.0, 1e-300]), min_size=1, max_size=70))
def test_a_diagonal_matrix_is_decided_as_its_textbook_cholesky_does(diagonal):
    """A diagonal B skips the loops: the textbook algorithm (pivots b_jj, zeros elsewhere)
    succeeds exactly when every b_jj is positive and finite; a zero off the diagonal changes
    nothing, a nonzero one goes through the loops."""
    d = np.array(diagonal)
    textbook = all(v > 0 and np.isfinite(np.sqrt(v)) for v in d)
    B = np.diag(d)
    B[np.triu_indices(d.size, 1)] = -0.0
    assert floating_cholesky_succeeds(B) is textbook
    if d.size > 1 and textbook:
        B[0, -1] = B[-1, 0] = 2.0 * np.sqrt(d[0]) * np.sqrt(d[-1])   # indefinite: the loops
        assert floating_cholesky_succeeds(B) is False


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 600), st.integers(0, 2**32 - 1),
       st.sampled_from(["none", "value", "nan", "signed zero"]))
def test_exactly_symmetric_is_array_equal_with_the_transpose(n, seed, change):
    """The tiled comparison answers np.array_equal(A, A.T), one entry off anywhere (a tile's
    edge included), a NaN on the diagonal, and +0 against -0 (equal)."""
    from passivity_cert.verify.rigorous import exactly_symmetric

    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A = A + A.T
    i, j = rng.integers(0, n, 2)
    if change == "value":
        A[i, j] = np.nextafter(A[i, j], np.inf)
    elif change == "nan":
        A[i, i] = np.nan
    elif change == "signed zero":
        A[i, j], A[j, i] = 0.0, -0.0
    assert exactly_symmetric(A) == np.array_equal(A, A.T)
    assert exactly_symmetric(A[:, :-1]) is False


def test_the_lanczos_shift_is_the_identity_formula_entry_for_entry():
    """A - below I without forming I: the same bits (signed zeros included) as the formula."""
    from passivity_cert.verify.rigorous import _minus_multiple

    A = np.array([[2.0, -0.0, 0.0], [-0.0, 3.0, 1e-300], [0.0, 1e-300, 4.0]])
    for below in (0.0, -0.0, 1.5, -2.5):
        ref = A - below * np.eye(3)
        out = _minus_multiple(A, below, None)
        assert np.array_equal(out, ref) and np.array_equal(np.signbit(out), np.signbit(ref))
    M = np.diag([1.0, 2.0, 3.0])
    assert np.array_equal(_minus_multiple(A, 1.5, M), A - 1.5 * M)


def test_a_diagonal_mass_that_is_not_positive_is_still_rejected():
    n = DENSE_EIGENVALUE_LIMIT + 10
    A = np.diag(np.arange(1.0, n + 1.0))
    for bad in (0.0, -1.0):
        M = np.eye(n)
        M[n // 2, n // 2] = bad
        with pytest.raises(np.linalg.LinAlgError):
            lambda_min_estimate(A, M)
    assert lambda_min_estimate(A, 2.0 * np.eye(n)) == pytest.approx(0.5, rel=1e-9)


@pytest.mark.parametrize("rows", [1, 3])
def test_power_of_two_scaling_in_row_blocks_refuses_in_any_block(rows, monkeypatch):
    """Row blocks of 1 and 3: an entry that would underflow in the last block refuses the
    scaling; without it the blocks give ldexp's matrix."""
    from passivity_cert.verify import rigorous
    from passivity_cert.verify.rigorous import _power_of_two_scaling

    monkeypatch.setattr(rigorous, "_SCALING_ROWS", rows)
    rng = np.random.default_rng(11)
    g = rng.standard_normal((8, 8))
    B = np.ldexp(g @ g.T + 8 * np.eye(8), 40)
    assert np.array_equal(_power_of_two_scaling(B), _ldexp_scaling(B))
    B[7, 1] = B[1, 7] = 2.0**-1070                       # 2^-1070 * 2^-40: subnormal
    assert _power_of_two_scaling(B) is None and _ldexp_scaling(B) is None


def test_the_radius_content_is_part_of_the_question_and_its_smaller_side_counts():
    """Two radii of one shape are two questions; an asymmetric radius counts by its smaller
    side (X is symmetric: both bounds hold for X_ij), a symmetric one as it is."""
    from passivity_cert.verify.memory import shared_verifications

    A = _frozen(2.0 * np.eye(4))
    with shared_verifications():
        narrow = verify_positive_definite(A, radius=_frozen(np.full((4, 4), 0.01)))
        wide = verify_positive_definite(A, radius=_frozen(np.full((4, 4), 0.6)))
    assert narrow.passed and not wide.passed
    lopsided = np.triu(np.full((4, 4), 0.5), 1) + np.tril(np.full((4, 4), 0.01), -1)
    res = verify_positive_definite(A, radius=lopsided)
    assert res.passed and res.radius_norm < 0.04 and res.lower_bound > 1.9


@pytest.mark.parametrize("n", [1, 5, 64, 65, 300])
def test_a_positive_diagonal_is_factorised_to_lapacks_array(n):
    """The shift-invert factor of a diagonal matrix without LAPACK: LAPACK's array bit for
    bit (signs of zeros included); one -0 off the diagonal goes through LAPACK."""
    from passivity_cert.verify.rigorous import _cholesky_factor

    d = np.random.default_rng(n).uniform(1e-3, 1e6, n)
    for B in (np.diag(d), 3.0 * np.diag(d) + np.zeros((n, n))):
        ref = scipy.linalg.cho_factor(B.copy(), check_finite=False)
        out = _cholesky_factor(B.copy())
        assert out[1] is ref[1] is False and out[0].flags.f_contiguous   # as LAPACK's
        assert np.array_equal(out[0], ref[0]) and np.array_equal(np.signbit(out[0]),
                                                                  np.signbit(ref[0]))
    if n > 1:
        B = np.diag(d)
        B[0, n - 1] = -0.0
        ref = scipy.linalg.cho_factor(B.copy(), check_finite=False)[0]
        assert np.array_equal(np.signbit(_cholesky_factor(B)[0]), np.signbit(ref))
