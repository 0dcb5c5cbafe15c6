"""Observer error matrix, unobservable modes, certified decay rate and gain design."""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivity_cert.checks.observer import (
    certify_dissipation,
    check_observer_hurwitz,
    observer_error_enclosure,
    observer_error_matrix,
    observer_system_matrix,
    output_matrix,
    system_eigen,
    unobservable_modes,
)
from passivity_cert.design.observer_gains import design_observer
from passivity_cert.model.parameters import parameters_from_dict
from passivity_cert.results import Certificate, Status
from passivity_cert.verify.decay import certify_decay


def make_params(M, K, H, Cm, L1=None, L2=None, epsilon=0.1):
    M, K, H, Cm = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (M, K, H, Cm))
    n = M.shape[0]
    observer = {"output": Cm.tolist(), "epsilon": epsilon}
    if L1 is not None:
        observer["L1"] = np.asarray(L1, dtype=float).reshape(n, -1).tolist()
    if L2 is not None:
        observer["L2"] = np.asarray(L2, dtype=float).reshape(n, -1).tolist()
    return parameters_from_dict({
        "name": "test",
        "plant": {"mass": M.tolist(), "stiffness": K.tolist(), "viscosity": H.tolist()},
        "friction": {"law": "coulomb", "mu": 0.5, "normal_stress": [1.0] * n},
        "actuation": {"relation_matrix": [[1.0]] * n, "diffusion": [[1.0]]},
        "control": {"lambda_delta": 1.0, "lambda_v": 1.0, "lambda_xi": 1.0},
        "reference": {"d_max": 1.0, "t_op": 1.0},
        "observer": observer,
    })


def chain(n, damping=0.1):
    """Symmetric fixed-fixed spring chain, unit masses, damping H = damping * (K + I)."""
    K = 2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    return np.eye(n), K, damping * (K + np.eye(n))


def test_error_matrix_blocks_against_hand_built_case():
    M = np.diag([2.0, 4.0])
    K = np.array([[4.0, -2.0], [-2.0, 8.0]])
    H = np.array([[2.0, 0.0], [0.0, 4.0]])
    Cm = [[0.5, 0.5]]
    L1, L2 = [1.0, 3.0], [2.0, -1.0]
    p = make_params(M, K, H, Cm, L1, L2, epsilon=0.5)
    expected = np.array([
        [0, 0, 1 - 0.5, -0.5],
        [0, 0, -1.5, 1 - 1.5],
        [-2, 1, -1 - 1, -1],
        [0.5, -2, 0.5, -1 + 0.5],
    ])
    np.testing.assert_array_equal(observer_error_matrix(p), expected)
    # eq. (observer): L1 / epsilon, L2 / epsilon^2
    hg = observer_error_matrix(p, high_gain=True)
    np.testing.assert_allclose(hg[:2, 2:], np.eye(2) - np.outer([2.0, 6.0], [0.5, 0.5]))
    np.testing.assert_allclose(hg[2:, 2:], -np.diag([1.0, 1.0]) - np.outer([8.0, -4.0],
                                                                          [0.5, 0.5]))
    np.testing.assert_array_equal(hg[2:, :2], expected[2:, :2])
    enc = observer_error_enclosure(p, high_gain=True)
    assert np.all(enc.radius >= 0) and np.all(enc.radius <= 1e-14)


def test_certified_alpha_matches_closed_form_single_dof():
    # A~ = [[0, 1], [-4, -(1 + 1)]]: s^2 + 2 s + 4, s = -1 +- i sqrt(3): decay rate exactly 1.
    p = make_params([[1.0]], [[4.0]], [[1.0]], [[1.0]], L1=[0.0], L2=[1.0])
    check = check_observer_hurwitz(p, high_gain=False)
    assert check.status is Status.PASS
    assert 0.99 <= check.values["alpha_certified"] < 1.0
    assert check.values["spectral_abscissa"] == pytest.approx(-1.0)
    assert check.margin.absolute == check.values["alpha_certified"]
    # with the high-gain factors, epsilon = 0.5: [[0, 1], [-4, -(1 + 4)]], s = -1, -4
    p = make_params([[1.0]], [[4.0]], [[1.0]], [[1.0]], L1=[0.0], L2=[1.0], epsilon=0.5)
    check = check_observer_hurwitz(p)
    assert check.passed and 0.99 <= check.values["alpha_certified"] < 1.0


def test_diagonal_system_decay_is_the_slowest_mode():
    M, K, H = np.eye(3), np.diag([1.0, 2.0, 3.0]), np.diag([3.0, 4.0, 5.0])
    p = make_params(M, K, H, [[1.0, 1.0, 1.0]], L1=np.zeros(3), L2=np.zeros(3))
    check = check_observer_hurwitz(p)
    slowest = -np.max(np.linalg.eigvals(observer_system_matrix(p)).real)
    assert slowest == pytest.approx((3 - np.sqrt(5)) / 2)         # s^2 + 3 s + 1
    assert 0.99 * slowest <= check.values["alpha_certified"] < slowest


def test_undamped_unobservable_mode_fails_with_eigenvector_witness():
    M, K, _ = chain(2)
    p = make_params(M, K, np.zeros((2, 2)), [[0.5, 0.5]], L1=[0.0, 0.0], L2=[5.0, 5.0])
    check = check_observer_hurwitz(p)
    assert check.status is Status.FAIL
    lam = check.witness["eigenvalue"]
    assert lam["re"] == pytest.approx(0.0, abs=1e-12)
    assert abs(lam["im"]) == pytest.approx(np.sqrt(3.0))           # antisymmetric mode
    v = check.witness["eigenvector"]["re"] + 1j * check.witness["eigenvector"]["im"]
    assert abs(v[0] + v[1]) <= 1e-10 * np.abs(v).max()            # x2 part ~ (1, -1)
    assert check.values["unobservable_count"] == 2
    assert check.values["unobservable_decay_bound"] == pytest.approx(0.0, abs=1e-12)
    assert check.values["unobservable_slowest"]["im"] == pytest.approx(np.sqrt(3.0))
    json.loads(Certificate("t", (check,), {}).to_json())            # JSON-safe witness


def test_missing_gains_fail_with_message():
    M, K, H = chain(2)
    check = check_observer_hurwitz(make_params(M, K, H, [[0.5, 0.5]]))
    assert check.status is Status.FAIL
    assert "no observer gain" in check.detail
    with pytest.raises(ValueError, match=r"observer\.L1"):
        observer_error_matrix(make_params(M, K, H, [[0.5, 0.5]]))


def test_overflowing_error_matrix_fails_cleanly():
    # M0^{-1} K0 = 1e10 / 1e-320 and L2 / eps^2 = 1 / 1e-400 overflow: FAIL, never a traceback
    tiny_mass = make_params([[1e-320]], [[1e10]], [[1.0]], [[1.0]], L1=[0.0], L2=[1.0])
    for check in (check_observer_hurwitz(tiny_mass), design_observer(tiny_mass).check):
        assert check.status is Status.FAIL and "overflows" in check.detail
    tiny_eps = make_params([[1.0]], [[4.0]], [[1.0]], [[1.0]], L1=[0.0], L2=[1.0],
                           epsilon=1e-200)
    check = check_observer_hurwitz(tiny_eps)
    assert check.status is Status.FAIL and "NaN or inf" in check.detail
    assert check_observer_hurwitz(tiny_eps, high_gain=False).passed
    cert = certify_decay(np.array([[-1.0, np.inf], [0.0, -1.0]]))
    assert cert.status is Status.FAIL and np.isnan(cert.alpha)


def test_unobservable_count_symmetric_chain_averaging_sensor():
    n = 6
    M, K, H = chain(n)
    p = make_params(M, K, H, [np.full(n, 1.0 / n)])
    modes = unobservable_modes(observer_system_matrix(p), output_matrix(p))
    assert modes.count == n                         # the n/2 antisymmetric DOFs, 2 states each
    assert modes.largest_unobservable_measure < 1e-12 < 1e-4 < modes.smallest_observable_measure
    # the bound is the decay rate of the antisymmetric subspace, computed directly
    R = np.eye(n)[::-1]
    Q = np.linalg.qr(np.eye(n) - R)[0][:, : n // 2]  # orthonormal antisymmetric basis
    Ka, Ha = Q.T @ K @ Q, Q.T @ H @ Q
    Aa = np.block([[np.zeros((n // 2, n // 2)), np.eye(n // 2)], [-Ka, -Ha]])
    assert modes.decay_bound == pytest.approx(-np.max(np.linalg.eigvals(Aa).real))
    np.testing.assert_allclose(np.sort_complex(modes.eigenvalues),
                               np.sort_complex(np.linalg.eigvals(Aa)), atol=1e-10)


def test_design_beats_given_gains_and_respects_the_unobservable_bound():
    n = 4
    M, K, H = chain(n)
    p = make_params(M, K, H, [np.full(n, 1.0 / n)], L1=np.zeros(n), L2=np.ones(n), epsilon=0.5)
    given = check_observer_hurwitz(p)
    assert given.passed
    design = design_observer(p)
    assert design.check.passed
    bound = design.check.values["unobservable_decay_bound"]
    assert given.values["alpha_certified"] <= design.alpha < bound
    assert design.alpha >= 0.9 * bound
    # the returned gains are for eq. (observer): re-checking them gives the same certificate
    again = check_observer_hurwitz(p, design.L1, design.L2)
    assert again.values["alpha_certified"] == pytest.approx(design.alpha)
    # a target above the bound is solvable on the observable modes, but what is certified on
    # the full matrix stays below the bound; the reported target is the one tried
    over = design_observer(p, alpha=3 * bound, max_bisections=0)
    assert over.alpha_target == 3 * bound and over.alpha < bound
    with pytest.raises(ValueError, match="alpha"):
        design_observer(p, alpha=-1.0)
    with pytest.raises(ValueError, match="margin"):
        design_observer(p, margin=1.5)


def _exact_solve(M, K):
    """M^{-1} K in exact rational arithmetic (Gauss-Jordan)."""
    n = len(M)
    A = [[Fraction(float(M[i][j])) for j in range(n)] + [Fraction(float(K[i][j]))
                                                          for j in range(n)] for i in range(n)]
    for k in range(n):
        piv = A[k][k]
        A[k] = [x / piv for x in A[k]]
        for i in range(n):
            if i != k:
                f = A[i][k]
                A[i] = [a - f * b for a, b in zip(A[i], A[k], strict=True)]
    return [row[n:] for row in A]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.booleans())
def test_error_matrix_enclosure_contains_exact_matrix(seed, diagonal_mass):
    rng = np.random.default_rng(seed)
    n = 3
    B = rng.standard_normal((n, n))
    M = np.diag(rng.uniform(1, 3, n)) if diagonal_mass else B @ B.T + n * np.eye(n)
    K = rng.standard_normal((n, n))
    K = K @ K.T + np.eye(n)
    H = 0.3 * K
    Cm = rng.uniform(0.1, 1, (1, n))
    L1, L2 = rng.standard_normal(n), rng.standard_normal(n)
    eps = float(rng.uniform(0.05, 1))
    p = make_params(M, K, H, Cm, L1, L2, epsilon=eps)
    enc = observer_error_enclosure(p, high_gain=True)
    K0, H0 = _exact_solve(M, K), _exact_solve(M, H)
    e = Fraction(eps)
    cm = [Fraction(float(c)) for c in Cm[0]]
    l1 = [Fraction(float(x)) / e for x in L1]
    l2 = [Fraction(float(x)) / (e * e) for x in L2]
    for i in range(n):
        for j in range(n):
            exact = {(i, n + j): (1 if i == j else 0) - l1[i] * cm[j],
                     (n + i, j): -K0[i][j],
                     (n + i, n + j): -H0[i][j] - l2[i] * cm[j],
                     (i, j): Fraction(0)}
            for (a, b), val in exact.items():
                assert abs(val - Fraction(float(enc.value[a, b]))) <= Fraction(
                    float(enc.radius[a, b]))


def test_repeated_eigenvalue_unobservable_combination():
    # two identical uncoupled oscillators, the sensor sees their sum: each eigenvalue is double
    # and the antisymmetric combination is unobservable although no single numpy eigenvector
    # need be.
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-4 * np.eye(2), -0.5 * np.eye(2)]])
    C = np.array([[0.0, 0.0, 1.0, 1.0]])
    modes = unobservable_modes(A, C)
    assert modes.count == 2
    assert modes.decay_bound == pytest.approx(0.25)
    B = modes.basis
    assert np.abs(C @ B).max() <= 1e-14
    X = np.linalg.lstsq(B, A @ B, rcond=None)[0]
    assert np.linalg.norm(A @ B - B @ X) <= 1e-12            # A-invariant


def test_design_critically_damped_defective_mode_uses_orthonormal_path():
    # s^2 + 2 s + 1: the double eigenvalue -1 is defective, no modal basis exists
    p = make_params([[1.0]], [[1.0]], [[2.0]], [[1.0]], L1=[0.0], L2=[0.0], epsilon=0.5)
    given = check_observer_hurwitz(p)
    design = design_observer(p)
    assert "orthonormal" in design.path
    assert design.check.passed
    assert design.alpha >= given.values["alpha_certified"]
    assert design.alpha >= 0.9 * design.alpha_target     # the LMI's target was reached


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6), st.integers(0, 2 ** 32 - 1), st.floats(0.0, 20.0))
def test_certified_decay_never_exceeds_the_exact_rate(n, seed, coupling):
    # triangular A: its eigenvalues are exactly its diagonal, so the true decay rate is known
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.01, 5.0, n)
    A = np.diag(-d) + np.triu(coupling * rng.standard_normal((n, n)), 1)
    cert = certify_decay(A)
    if cert.passed:
        assert 0.0 <= cert.alpha < d.min()
    assert cert.passed or coupling > 1.0                  # mild non-normality must certify
    if cert.passed and coupling == 0.0:
        assert cert.alpha >= 0.99 * d.min()
    # badly scaled states (a similarity by powers of two, same spectrum): the balancing may
    # certify more, never a rate the exact spectrum does not have
    D = np.exp2(rng.integers(-60, 61, n).astype(float))
    scaled = certify_decay(A * D[None, :] / D[:, None])
    if scaled.passed:
        assert 0.0 <= scaled.alpha < d.min()


@pytest.mark.parametrize("k", [1e20, 1e200])
def test_stiff_oscillator_certified_after_balancing(k):
    # s^2 + 3 sqrt(k) s + 4 k: Re s = -1.5 sqrt(k); unbalanced, no Lyapunov candidate verified
    A = np.array([[0.0, 1.0], [-4.0 * k, -3.0 * np.sqrt(k)]])
    cert = certify_decay(A)
    assert cert.passed
    assert 0.99 * 1.5 * np.sqrt(k) <= cert.alpha < 1.5 * np.sqrt(k)


def test_overdamped_high_gain_certified_by_error_energy_not_by_the_lmi():
    # m e'' + (h + lambda2) e' + k e = 0 with m = k = 1, h = 0.1, epsilon = 1e-6:
    # roots -1e12 and about -1e-12, a ratio the Lyapunov LMI cannot resolve in floating point
    p = make_params([[1.0]], [[1.0]], [[0.1]], [[1.0]], L1=[0.0], L2=[1.0], epsilon=1e-6)
    enc = observer_error_enclosure(p, high_gain=True)
    assert not certify_decay(enc.value, enc.radius).passed
    check = check_observer_hurwitz(p)
    assert check.passed
    assert check.method.startswith("error energy")
    assert check.values["alpha_certified"] == 0.0
    assert check.margin.units == "Pa s/m"
    assert check.margin.absolute == pytest.approx(0.1 + 1e12, rel=1e-5)   # D = h + lambda2
    assert check.margin.absolute < 0.1 + 1e12
    assert -1e-9 < check.values["spectral_abscissa"] <= 0.0     # rounding hides the slow root


def test_error_energy_refuses_negative_damping_with_a_witness():
    # no injection (L2 = 0) and h = -0.1: s^2 - 0.1 s + 1 is unstable; sym(D) = -0.1
    p = make_params([[1.0]], [[1.0]], [[-0.1]], [[1.0]], L1=[0.0], L2=[0.0], epsilon=1e-6)
    cert = certify_dissipation(p)
    assert cert.status is Status.FAIL
    assert cert.witness["matrix"] == "sym(D)" and cert.witness["disproved"]
    check = check_observer_hurwitz(p)
    assert check.status is Status.FAIL
    assert check.witness["eigenvalue"]["re"] == pytest.approx(0.05)


def test_error_energy_applies_to_l1_zero_only():
    p = make_params([[1.0]], [[1.0]], [[0.1]], [[1.0]], L1=[0.5], L2=[1.0], epsilon=1e-6)
    cert = certify_dissipation(p)
    assert cert.status is Status.FAIL and "L1 = 0 only" in cert.method


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4), st.integers(0, 2 ** 32 - 1), st.floats(-1.0, 1.0),
       st.sampled_from([1e-2, 0.1, 1.0, 10.0]))
def test_error_energy_is_never_wrong(n, seed, damping_shift, epsilon):
    # random SPD M0, K0^or, symmetric viscosity that may be indefinite, random injection L2:
    # whenever the energy argument certifies, every eigenvalue of A~ is in the left half-plane
    rng = np.random.default_rng(seed)
    def spd():
        X = rng.standard_normal((n, n))
        return X @ X.T + 0.1 * np.eye(n)
    M, K = spd(), spd()
    H = spd() + damping_shift * 3 * np.eye(n)
    Cm = rng.uniform(0.0, 1.0, (1, n))
    L2 = rng.standard_normal(n) * 1e-3
    p = make_params(M, K, H, Cm, L1=np.zeros(n), L2=L2, epsilon=epsilon)
    cert = certify_dissipation(p)
    D = H + M @ (L2[:, None] / epsilon**2) @ Cm
    if cert.passed:
        assert np.max(np.linalg.eigvals(observer_error_matrix(p, high_gain=True)).real) < 0
        assert cert.dissipation.absolute <= np.linalg.eigvalsh((D + D.T) / 2)[0]
    elif np.linalg.eigvalsh((D + D.T) / 2)[0] > 1e-6 * np.linalg.norm(D):
        raise AssertionError("a clearly positive definite dissipation was not certified")


def test_eigenpair_witness_by_inverse_iteration():
    """The requested eigenvalue's own vector (also one orthogonal to the all-ones start a
    naive iteration would use), real and complex, with a small residual."""
    from passivity_cert.verify.decay import eigenpair_witness

    sym = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 5.0]])    # 1: (1, -1, 0)
    w = eigenpair_witness(sym, 1.0)
    v = w["eigenvector"]["re"] + 1j * w["eigenvector"]["im"]
    assert abs(v[0] + v[1]) <= 1e-10 and abs(v[2]) <= 1e-10 and w["residual"] <= 1e-10
    rot = np.array([[0.0, -2.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, -1.0]])   # +-2i
    w = eigenpair_witness(rot, 2.0j)
    v = w["eigenvector"]["re"] + 1j * w["eigenvector"]["im"]
    assert w["eigenvalue"] == {"re": 0.0, "im": 2.0}
    assert np.linalg.norm(rot @ v - 2.0j * v) <= 1e-10 and abs(np.linalg.norm(v) - 1) <= 1e-12


def _classically_damped(n, seed, overdamped):
    """Diagonal mass, SPD stiffness and a Caughey damping a M + b K + c K M^-1 K (one basis
    diagonalises the mass-scaled K and H), a sensor averaging over a mirror-symmetric layout."""
    rng = np.random.default_rng(seed)
    M = np.diag(rng.uniform(1.0, 3.0, n))
    X = rng.standard_normal((n, n))
    K = X @ X.T + n * np.eye(n)
    a, b, c = (2.0, 0.5, 0.01) if overdamped else (0.05, 0.01, 0.0)
    H = a * M + b * K + c * K @ np.linalg.solve(M, K)
    H = 0.5 * (H + H.T)
    return M, K, H


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("overdamped", [False, True])
def test_structured_eigenpairs_agree_with_the_dense_route(seed, overdamped):
    """system_eigen's modes of A0 (two symmetric n x n problems) are eigenpairs of A0 and give
    the dense route's PBH report: same count, decay bound and unobservable eigenvalues."""
    n = 12
    M, K, H = _classically_damped(n, seed, overdamped)
    # a sensor blind to the eigenvectors 0..2 of the mass-scaled stiffness (3 unobservable
    # DOFs, 6 states), seeing the others
    d = 1.0 / np.sqrt(np.diag(M))
    _, Phi = np.linalg.eigh(d[:, None] * K * d[None, :])
    Cm = (Phi[:, 3:] @ np.linspace(1.0, 2.0, n - 3)) / d
    p = make_params(M, K, H, [Cm])
    eigen = system_eigen(p)
    assert eigen is not None
    w, V = eigen
    A0, C = observer_system_matrix(p), output_matrix(p)
    residual = np.linalg.norm(A0 @ V - V * w[None, :], axis=0) / np.linalg.norm(V, axis=0)
    assert residual.max() <= 1e-12 * np.linalg.norm(A0)
    np.testing.assert_allclose(np.sort_complex(w), np.sort_complex(np.linalg.eigvals(A0)),
                               atol=1e-9 * np.linalg.norm(A0))
    fast, dense = unobservable_modes(A0, C, eigen=eigen), unobservable_modes(A0, C)
    assert fast.count == dense.count == 6
    assert fast.decay_bound == pytest.approx(dense.decay_bound, rel=1e-10)
    np.testing.assert_allclose(np.sort_complex(fast.eigenvalues),
                               np.sort_complex(dense.eigenvalues), atol=1e-9)


def test_structured_eigenpairs_refuse_nonclassical_damping():
    """A damping that no basis diagonalises together with the stiffness (here a diagonal one
    with distinct entries against a coupled chain), a full mass or an asymmetric stiffness:
    no structured decomposition, the dense route decides."""
    M, K, _ = chain(5)
    assert system_eigen(make_params(M, K, np.diag(np.arange(1.0, 6.0)), [np.ones(5)])) is None
    full = M + 0.1 * (np.eye(5, k=1) + np.eye(5, k=-1))
    assert system_eigen(make_params(full, K, 0.1 * K, [np.ones(5)])) is None
    skew = K + 0.01 * np.eye(5, k=1)
    assert system_eigen(make_params(M, skew, 0.1 * K, [np.ones(5)])) is None


def test_paper_fault_unobservable_report_same_by_both_routes():
    """On the paper's fault (M0 a multiple of I, H0^or a function of K0^or) the structured
    decomposition gives the dense report to rounding."""
    from passivity_cert import load_parameters

    p = load_parameters()
    A0, C = observer_system_matrix(p), output_matrix(p)
    eigen = system_eigen(p)
    assert eigen is not None
    fast, dense = unobservable_modes(A0, C, eigen=eigen), unobservable_modes(A0, C)
    assert fast.count == dense.count == 100
    assert fast.decay_bound == pytest.approx(dense.decay_bound, rel=1e-12)
    assert fast.largest_unobservable_measure < 1e-12
    assert fast.smallest_observable_measure == pytest.approx(
        dense.smallest_observable_measure, rel=1e-8)


def test_damping_test_answered_once_per_set_gain_and_refinement():
    """Inside the memory the set's own damping test is answered once per (high_gain,
    refine); outside, and for gains given explicitly, it is tested each time; the unrefined
    dissipation bound is 0, the refined one the largest proved."""
    from passivity_cert.checks.observer import damping_test
    from passivity_cert.verify.memory import shared_verifications

    p = make_params([[2.0, 0.0], [0.0, 2.0]], [[1.0, 0.0], [0.0, 2.0]],
                    [[0.3, 0.1], [0.1, 0.2]], [[0.5, 0.5]], L1=[0.0, 0.0], L2=[1.0, 1.0])
    with shared_verifications():
        first = damping_test(p)
        assert damping_test(p) is first
        low = damping_test(p, high_gain=False)
        assert low is not first and low.test.lower_bound < first.test.lower_bound
        unrefined = damping_test(p, refine=False)
        assert unrefined is not first and unrefined.test.lower_bound == 0.0
        assert damping_test(p, p.L1, p.L2) is not first
    assert damping_test(p) is not first
    assert repr(damping_test(p)) == repr(first)
    assert certify_dissipation(p, refine=False).dissipation.absolute == 0.0
    assert certify_dissipation(p).dissipation.absolute == first.test.lower_bound > 0.0


def test_large_route_reports_the_refined_dissipation_and_the_others_verdict(monkeypatch):
    """Above DENSE_SPECTRUM_LIMIT (0 here) the error energy decides: the margin is the refined
    lambda_min(sym D) of the matrix asked for, the other matrix reports its verdict only."""
    from passivity_cert.checks import observer

    monkeypatch.setattr(observer, "DENSE_SPECTRUM_LIMIT", 0)
    p = make_params([[1.0]], [[1.0]], [[0.1]], [[1.0]], L1=[0.0], L2=[1.0], epsilon=1e-6)
    for high_gain, damping in ((True, 0.1 + 1e12), (False, 1.1)):
        check = check_observer_hurwitz(p, high_gain=high_gain)
        assert check.passed and check.method.startswith("error energy")
        assert damping * (1 - 1e-5) < check.margin.absolute < damping
        assert check.values["other"]["status"] is Status.PASS
        assert check.values["other"]["alpha_certified"] == 0.0
