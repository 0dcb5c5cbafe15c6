"""The Krawczyk test's linear algebra (passivity_cert/checks/feasibility_linear.py) against
exact rational arithmetic: every enclosure contains the exact value for matrices in the
interval (its vertices and interior points), on the equilibrium's mixed scales (forces of
1e9 Pa/m x slips of 1e-3 m against pressures of 1e6 Pa)."""

from fractions import Fraction

import numpy as np
import pytest

from passivity_cert.checks import feasibility_linear
from passivity_cert.checks.feasibility_linear import (
    Preconditioner,
    StructuredJacobian,
    interval_product,
    product,
)

N, Q = 7, 2
# the unknowns' scales (slips in m, pressures in Pa): the single-precision inverse's test
SCALES = np.concatenate([np.full(N, 1e-3), np.full(Q, 1e6)])


def exact(a):
    """A float array as an object array of Fractions (exact binary values)."""
    return np.vectorize(Fraction, otypes=[object])(np.asarray(a, dtype=float))


def exact_matmul(a, b):
    return np.array([[sum((a[i, k] * b[k, j] for k in range(a.shape[1])), Fraction(0))
                      for j in range(b.shape[1])] for i in range(a.shape[0])], dtype=object)


def structured(seed, scale=1e-6):
    """A stiffness 1e9-scaled SPD K, a binary C_p, and interval d, B, C_t of relative width
    ``scale``, like the equilibrium's."""
    rng = np.random.default_rng(seed)
    g = rng.standard_normal((N, N))
    k = 1e9 * (g @ g.T / N + np.eye(N))
    cp = np.zeros((N, Q))
    cp[np.arange(N), rng.integers(0, Q, N)] = 1.0
    cp[:Q, :] = np.eye(Q)
    ct = np.linalg.solve(cp.T @ cp, cp.T)
    d_mid = -0.5e9 * rng.random(N)
    b_mid = -(0.5 + 0.1 * rng.random(N))[:, None] * cp
    return StructuredJacobian(
        k, np.abs(k), (d_mid, scale * np.abs(d_mid)),
        (b_mid, scale * np.abs(b_mid)), (ct, 1e-16 * np.abs(ct)))


def member(jac, rng, vertex):
    """An exact matrix of the interval: a vertex (every entry at an end) or an interior
    point."""
    def pick(mid, rad):
        t = rng.choice([-1.0, 1.0], mid.shape) if vertex else rng.uniform(-1, 1, mid.shape)
        return exact(mid) + exact(t) * exact(rad)

    n, q = N, Q
    out = np.empty((n + q, n + q), dtype=object)
    out[:, :] = Fraction(0)
    out[:n, :n] = exact(jac.k)
    d = pick(*jac.d)
    for i in range(n):
        out[i, i] += d[i]
    out[:n, n:] = pick(*jac.b)
    out[n:, :n] = pick(*jac.ct)
    return out


def vector(rng):
    """A vector on the equilibrium's scales: slips of 1e-3 m, pressures of 1e6 Pa."""
    return np.concatenate([1e-3 * rng.standard_normal(N), 1e6 * rng.standard_normal(Q)])


def contains(mid, rad, value):
    return all(abs(exact(mid)[i] - value[i]) <= Fraction(float(rad[i]))
               for i in range(value.size))


@pytest.mark.parametrize("seed", range(4))
def test_products_enclose_the_exact_product(seed):
    """A b and [A][b] contain the exact products of the float A and every b in the ball."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((5, 9)) * 10.0 ** rng.integers(-8, 9, (5, 9))
    b_mid = rng.standard_normal(9) * 10.0 ** rng.integers(-8, 9, 9)
    b_rad = 1e-9 * np.abs(b_mid)
    a_rad = 1e-12 * np.abs(a)
    mid, rad = product(a, b_mid, b_rad)
    imid, irad = interval_product(a, a_rad, b_mid, b_rad)
    for _ in range(4):
        b = exact(b_mid) + exact(rng.choice([-1.0, 1.0], 9)) * exact(b_rad)
        assert contains(mid, rad, exact_matmul(exact(a), b[:, None])[:, 0])
        at = exact(a) + exact(rng.choice([-1.0, 1.0], a.shape)) * exact(a_rad)
        assert contains(imid, irad, exact_matmul(at, b[:, None])[:, 0])


@pytest.mark.parametrize("seed", range(4))
def test_jacobian_product_encloses_every_member(seed):
    """J v over the structured interval Jacobian contains the exact J v of its vertices and
    interior points."""
    rng = np.random.default_rng(seed)
    jac = structured(seed)
    v = vector(rng)
    mid, rad = jac.times(v)
    for vertex in (True, False, True):
        exact_jv = exact_matmul(member(jac, rng, vertex), exact(v)[:, None])[:, 0]
        assert contains(mid, rad, exact_jv)


@pytest.mark.parametrize("seed", range(4))
def test_iteration_matrix_bounds_the_exact_one(seed):
    """|I - Y J| v <= the bound for the float Y of a nearby Jacobian (stale) and of J_ref's
    own midpoint (fresh), exactly, for vertices and interior points of J(Z); and the bound of
    C = fl(I - fl(Y J_ref)) contains the exact I - Y J_ref.  Also with Y from the
    single-precision inverse (``scale`` given), whose C (1e-7, not 1e-16) is the bound's
    main term."""
    rng = np.random.default_rng(seed)
    jac = structured(seed)
    stale = StructuredJacobian(jac.k, jac.abs_k, (jac.d[0] * (1 + 1e-3), np.zeros(N)),
                               (jac.b[0] * (1 - 1e-3), np.zeros((N, Q))), jac.ct)
    fresh = StructuredJacobian(jac.k, jac.abs_k, (jac.d[0], np.zeros(N)),
                               (jac.b[0], np.zeros((N, Q))), jac.ct)
    for ref, scale in ((stale, None), (fresh, None), (fresh, SCALES), (stale, SCALES)):
        pre = Preconditioner(ref, np.zeros(N + Q), scale)
        y = exact(pre.y)
        v = np.abs(vector(rng))
        # C and its rounding: |C| v + |(I - Y J_ref) - C| v <= residual_bound(v)
        eye = np.eye(N + Q, dtype=object) * Fraction(1)
        c_exact = eye - exact_matmul(y, exact(ref.dense()))
        gap = np.abs(c_exact - exact(pre.c)) + np.abs(exact(pre.c))
        assert np.all(exact_matmul(gap, exact(v)[:, None])[:, 0]
                      <= exact(pre.residual_bound(v)))
        bound = exact(pre.iteration(jac).abs_times(v))
        for vertex in (True, False, True):
            m = eye - exact_matmul(y, member(jac, rng, vertex))
            assert np.all(exact_matmul(np.abs(m), exact(v)[:, None])[:, 0] <= bound)


def test_preconditioner_of_a_singular_jacobian_is_refused():
    """A Jacobian singular to working precision gives no preconditioner (LinAlgError), not
    an inverse full of inf."""
    jac = structured(0)
    singular = StructuredJacobian(np.zeros((N, N)), np.zeros((N, N)),
                                  (np.zeros(N), np.zeros(N)), (np.zeros((N, Q)),) * 2, jac.ct)
    with pytest.raises(np.linalg.LinAlgError):
        Preconditioner(singular, np.zeros(N + Q))


@pytest.mark.parametrize("scales", [None, SCALES])
def test_preconditioner_of_a_jacobian_with_a_zero_pivot_is_refused(scales):
    """Nonzero columns but a zero pivot in LAPACK's LU (identical stiffness columns, for
    both inverses): LinAlgError, not an inverse full of inf."""
    jac = structured(0)
    k = np.ones((N, N))
    singular = StructuredJacobian(k, np.abs(k), (np.zeros(N), np.zeros(N)),
                                  (jac.b[0], np.zeros((N, Q))), jac.ct)
    with pytest.raises(np.linalg.LinAlgError):
        Preconditioner(singular, np.zeros(N + Q), scales)


def test_single_precision_inverse_of_columns_beyond_single_range():
    """A column of J beyond single precision's range (2^100 times a stiffness of 1e9) is
    scaled in binary64 before the conversion: the single-precision inverse is still made and
    kept, and its C = I - Y J_ref lies within ``residual_bound`` (exact rationals).  An
    infinite scale makes the acceptance test NaN: refused."""
    jac = structured(3)
    k = jac.k.copy()
    k[:, 0] *= 2.0 ** 100
    scales = SCALES.copy()
    scales[0] *= 2.0 ** -100
    wide = StructuredJacobian(k, np.abs(k), (jac.d[0] * np.eye(N)[0] * 2.0 ** 100
                                             + jac.d[0] * (1 - np.eye(N)[0]), np.zeros(N)),
                              (jac.b[0], np.zeros((N, Q))), jac.ct)
    pre = Preconditioner(wide, np.zeros(N + Q), scales)
    assert pre.single
    v = np.abs(vector(np.random.default_rng(4)))
    eye = np.eye(N + Q, dtype=object) * Fraction(1)
    c_exact = eye - exact_matmul(exact(pre.y), exact(wide.dense()))
    gap = np.abs(c_exact - exact(pre.c)) + np.abs(exact(pre.c))
    assert np.all(exact_matmul(gap, exact(v)[:, None])[:, 0] <= exact(pre.residual_bound(v)))
    scales[1] = np.inf
    assert not Preconditioner(wide, np.zeros(N + Q), scales).single


def test_single_precision_inverse_is_used_and_refused_when_poor(monkeypatch):
    """With the unknowns' scales the preconditioner is the single-precision inverse (C of
    float32 size, not of float64), and one too inexact gets the double-precision inverse
    instead (scaled C above SINGLE_PRECISION_ACCEPT, forced here)."""
    jac = structured(1)
    fresh = StructuredJacobian(jac.k, jac.abs_k, (jac.d[0], np.zeros(N)),
                               (jac.b[0], np.zeros((N, Q))), jac.ct)
    double = Preconditioner(fresh, np.zeros(N + Q))
    single = Preconditioner(fresh, np.zeros(N + Q), SCALES)

    def scaled(c):
        return np.max(np.abs(c) @ SCALES / SCALES)

    assert scaled(double.c) < 1e-12 < scaled(single.c) < 1e-4
    # a single-precision inverse not accurate enough (here: any, the bar at 0) is replaced
    monkeypatch.setattr(feasibility_linear, "SINGLE_PRECISION_ACCEPT", 0.0)
    poor = Preconditioner(fresh, np.zeros(N + Q), SCALES)
    assert np.array_equal(poor.y, double.y) and np.array_equal(poor.c, double.c)


@pytest.mark.parametrize("seed", range(3))
def test_stiffness_radius_is_enclosed(seed):
    """With ``k_rel`` (a mirror half's K_rr +- K_rp rounded once, here 1e-6 to dominate the
    products' rounding) J v and |I - Y J| v enclose every exact K within k_rel |K| of the
    float one (its vertices), for a Y made from the float K."""
    rng = np.random.default_rng(seed)
    base = structured(seed)
    k_rel = 1e-6
    jac = StructuredJacobian(base.k, base.abs_k, base.d, base.b, base.ct, k_rel)
    ref = StructuredJacobian(base.k, base.abs_k, (base.d[0], np.zeros(N)),
                             (base.b[0], np.zeros((N, Q))), base.ct, k_rel)
    pre = Preconditioner(ref, np.zeros(N + Q))
    y = exact(pre.y)
    v = vector(rng)
    mid, rad = jac.times(v)
    bound = exact(pre.iteration(jac).abs_times(np.abs(v)))
    eye = np.eye(N + Q, dtype=object) * Fraction(1)
    for vertex in (True, False):
        m = member(base, rng, vertex)
        signs = rng.choice([-1.0, 1.0], (N, N))
        m[:N, :N] += exact(signs) * exact(base.abs_k) * Fraction(k_rel)
        assert contains(mid, rad, exact_matmul(m, exact(v)[:, None])[:, 0])
        it = np.abs(eye - exact_matmul(y, m))
        assert np.all(exact_matmul(it, exact(np.abs(v))[:, None])[:, 0] <= bound)


def test_a_refused_single_precision_inverse_is_not_tried_for_the_next_ones(monkeypatch):
    """After a refusal (forced: the bar at 0) the next REFUSAL_MEMORY preconditioners are
    the double-precision inverse without a single-precision attempt; a second refusal in a
    row skips twice as many, and an accepted one resets the memory.  Every Y's C is the
    exact I - Y J_ref within residual_bound (the bound holds whichever inverse Y is)."""
    jac = structured(2)
    fresh = StructuredJacobian(jac.k, jac.abs_k, (jac.d[0], np.zeros(N)),
                               (jac.b[0], np.zeros((N, Q))), jac.ct)
    attempts = []
    real = feasibility_linear._lapack_inverse

    def counted(jac, single):
        attempts.append(single)
        return real(jac, single)

    monkeypatch.setattr(feasibility_linear, "_lapack_inverse", counted)
    source = feasibility_linear.PreconditionerSource(SCALES)
    accept = feasibility_linear.SINGLE_PRECISION_ACCEPT
    memory = feasibility_linear.REFUSAL_MEMORY

    def singles(count, bar):
        monkeypatch.setattr(feasibility_linear, "SINGLE_PRECISION_ACCEPT", bar)
        return [source.fresh(fresh, np.zeros(N + Q)).single for _ in range(count)]

    # refused, memory doubles, refused again, then twice as many in double before a try
    first = singles(memory + 2, 0.0) + singles(2 * memory + 1, accept)
    assert first == [False] * (3 * memory + 2) + [True]
    assert attempts.count(True) == 3 and source.made == 3 * memory + 3
    # accepted: the memory is back at REFUSAL_MEMORY
    assert singles(memory + 1, 0.0) + singles(1, accept) == [False] * (memory + 1) + [True]
    made = [source.fresh(fresh, np.zeros(N + Q)) for _ in range(2)]
    assert [p.single for p in made] == [True, True]
    monkeypatch.setattr(feasibility_linear, "SINGLE_PRECISION_ACCEPT", 0.0)
    made.insert(0, source.fresh(fresh, np.zeros(N + Q)))
    assert not made[0].single
    v = np.abs(vector(np.random.default_rng(2)))
    eye = np.eye(N + Q, dtype=object) * Fraction(1)
    for pre in (made[0], made[-1]):
        c_exact = eye - exact_matmul(exact(pre.y), exact(fresh.dense()))
        gap = np.abs(c_exact - exact(pre.c)) + np.abs(exact(pre.c))
        assert np.all(exact_matmul(gap, exact(v)[:, None])[:, 0]
                      <= exact(pre.residual_bound(v)))


def wide_range(rng, shape, low, high, zeros=0.1):
    """Nonnegative floats with log2 uniform in [low, high] and a share of exact zeros."""
    values = np.ldexp(1.0 + rng.random(shape), rng.integers(low, high, shape))
    return np.where(rng.random(shape) < zeros, 0.0, values)


@pytest.mark.parametrize("seed", range(4))
def test_single_precision_absolute_bounds_the_exact_product(monkeypatch, seed):
    """|A| kept in single precision (``absolute`` from SINGLE_BOUNDS on, here from 1):
    ``upper_product`` bounds the exact |A| b (rational arithmetic) on entries from below the
    least normal single (2^-126: rounded to subnormals or zero) to near its largest, vectors
    spanning 600 binades and q columns; and it is tight on normal entries (within 1e-5 of
    the exact product plus the underflow floor, 2 gamma_42 in single precision being 5e-6)."""
    monkeypatch.setattr(feasibility_linear, "SINGLE_BOUNDS", 1)
    rng = np.random.default_rng(seed)
    rows, cols = 9, 40
    a = wide_range(rng, (rows, cols), -150, 120) * rng.choice([-1.0, 1.0], (rows, cols))
    a[0] = 0.7e-45                        # a row of subnormals (2^-149 .. ) and one huge
    a[1, 3] = 3e38
    single = feasibility_linear.absolute(a)
    assert single.dtype == np.float32
    for b in (wide_range(rng, cols, -300, 300),
              wide_range(rng, (cols, Q), -60, 60),
              np.where(np.arange(cols) == 3, 3e-46, np.where(np.arange(cols) == 5, 1.0, 0.0))):
        bound = feasibility_linear.upper_product(single, b)
        exact_value = exact_matmul(exact(np.abs(a)), exact(b.reshape(cols, -1)))
        assert bound.shape == (rows, *b.shape[1:])
        assert np.all(exact_value <= exact(bound.reshape(rows, -1)))
    # a strided view (|Y|'s first n columns) and a Fortran-ordered b
    b = np.asfortranarray(wide_range(rng, (cols - 3, Q), -40, 40))
    bound = feasibility_linear.upper_product(single[:, :cols - 3], b)
    exact_value = exact_matmul(exact(np.abs(a[:, :cols - 3])), exact(b))
    assert np.all(exact_value <= exact(bound))
    # 2^120 against a subnormal of b once scaled (2^-148 x 1.49): raised to the least
    # normal single, not merely to the least subnormal
    huge = np.zeros((1, cols))
    huge[0, 1] = 2.0 ** 120
    b = np.zeros(cols)
    b[0], b[1] = 1.0, 1.49 * 2.0 ** -148
    bound = feasibility_linear.upper_product(feasibility_linear.absolute(huge), b)
    assert exact(bound)[0] >= Fraction(2) ** 120 * Fraction(b[1])
    normal = np.abs(rng.standard_normal((rows, cols))) * 1e3
    b = rng.random(cols) * 1e-9
    bound = feasibility_linear.upper_product(feasibility_linear.absolute(normal), b)
    assert np.all(bound <= (normal @ b) * (1 + 1e-5) + 1e-40)


def test_absolute_stays_double_below_the_size_or_beyond_single_range():
    """Small matrices, vectors, and any entry beyond single precision's range keep |A| in
    binary64 (the exact products as before)."""
    a = np.random.default_rng(0).standard_normal((feasibility_linear.SINGLE_BOUNDS,) * 2)
    assert feasibility_linear.absolute(a).dtype == np.float32
    assert feasibility_linear.absolute(a[:, :-1]).dtype == np.float64
    assert feasibility_linear.absolute(a[0]).dtype == np.float64      # a vector
    a[2, 3] = 1e39
    assert feasibility_linear.absolute(a).dtype == np.float64
    assert np.array_equal(feasibility_linear.absolute(a), np.abs(a))
    single = feasibility_linear.absolute(a[:, :] * 0 + 1.0)
    assert np.all(feasibility_linear.upper_product(single, np.array([np.inf] + [0.0] * (
        a.shape[1] - 1))) == np.inf)
