"""Structural checks: assumptions A2, A3, A6 and the left inverse C_t of eq. (Ct).

Every positive-definiteness verdict comes from :func:`passivity_cert.verify.rigorous.
verify_positive_definite` (Rump's floating-point Cholesky test with rounding bounded); a plain
eigenvalue call is used only for normalisation and for the shift to try.

Positive definiteness of the non-symmetric K = M^{-1} K^or and H = M^{-1} H^or (A3): both are
similar to M^{-1/2} K^or M^{-1/2} (resp. H^or), a congruence of K^or.  We call K positive definite
when the symmetric part of M^{-1/2} K^or M^{-1/2} is, i.e. when sym(K^or) - c M > 0 for some
c > 0; then, for symmetric K^or, the spectrum of K is real and > c.  The check proves
sym(K^or) - c M > 0 rigorously (the rounding of forming it enclosed) for a c just below the
generalised eigenvalue estimate, and reports c as the certified lower bound of lambda_min(K).
For ``M = m I`` (the generated faults' mass) that c follows from the proved bound of
lambda_min(sym(K^or)) itself: the largest float c with ``c m`` at most that bound.
"""

from __future__ import annotations

import math
import sys
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from passivity_cert.model.parameters import ParameterSet
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.rigorous import (
    UNIT_ROUNDOFF,
    exactly_symmetric,
    identity_multiple,
    lambda_min_estimate,
    verify_positive_definite,
)

__all__ = [
    "SYMMETRY_TOLERANCE",
    "check_ct_left_inverse",
    "check_diffusion_pd",
    "check_mass_spd",
    "check_relation_matrix",
    "check_stiffness_pd",
    "check_symmetric",
    "check_viscosity_pd",
    "exact_rank",
    "left_inverse",
]

# Largest accepted |a_ij - a_ji| / sqrt(|a_ii a_jj|) over the pairs: the proofs need exact
# symmetry; this admits only the rounding of a matrix written to text and read back.
SYMMETRY_TOLERANCE = 1e-12
# Largest accepted bound on max|C_t C_p - I| (C_t as computed in floating point).
LEFT_INVERSE_TOLERANCE = 1e-10
# Pairs whose floating-point ratio is this close to the tolerance (relative), or whose
# difference is this small (absolute, where binary64 loses relative accuracy), are decided in
# exact rationals.
_EXACT_BAND = 2.0**-40
_TINY = 2.0**-1000


def _pair_scale(a: NDArray[np.float64], rows: slice) -> NDArray[np.float64]:
    """sqrt(|a_ii|) sqrt(|a_jj|) per pair of ``rows``; the pair's own max(|a_ij|, |a_ji|)
    where it is 0."""
    root = np.sqrt(np.abs(np.diag(a)))
    scale = root[rows, None] * root[None, :]
    return np.where(scale > 0, scale, np.maximum(np.abs(a[rows]), np.abs(a[:, rows].T)))


def _exceeds_exactly(a: NDArray[np.float64], i: int, j: int) -> bool:
    """|a_ij - a_ji| > tol * scale_ij in exact rationals (tol and a as their binary values)."""
    diff = Fraction(float(a[i, j])) - Fraction(float(a[j, i]))
    tol = Fraction(SYMMETRY_TOLERANCE)
    square = abs(Fraction(float(a[i, i])) * Fraction(float(a[j, j])))
    if square == 0:
        return abs(diff) > tol * max(abs(Fraction(float(a[i, j]))), abs(Fraction(float(a[j, i]))))
    return diff * diff > tol * tol * square


# Rows of a matrix compared with its transpose at a time (about 64 MB of work per block).
_SYMMETRY_BLOCK_ENTRIES = 2**23


def _asymmetry(a: NDArray[np.float64]) -> tuple[float, tuple[int, int], bool]:
    """Largest per-pair relative asymmetry, its pair (the first in row-major order), and
    whether some pair exceeds the tolerance (decided exactly near the tolerance and for tiny
    differences).  Row blocks at a time: no n x n temporary; an exactly symmetric matrix
    (every pair's ratio 0) is recognised first, tile by tile."""
    if exactly_symmetric(a):
        return 0.0, (0, 0), False
    n = a.shape[0]
    step = max(1, _SYMMETRY_BLOCK_ENTRIES // max(n, 1))
    worst, where, exceeds = -math.inf, (0, 0), False
    for start in range(0, n, step):
        rows = slice(start, min(start + step, n))
        diff = np.abs(a[rows] - a[:, rows].T)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(diff > 0, diff / _pair_scale(a, rows), 0.0)
        k = int(np.argmax(ratio))
        i, j = np.unravel_index(k, ratio.shape)
        if ratio[i, j] > worst or (math.isnan(ratio[i, j]) and not math.isnan(worst)):
            worst, where = float(ratio[i, j]), (int(i) + start, int(j))
        undecided = (diff > 0) & ((np.abs(ratio - SYMMETRY_TOLERANCE)
                                   <= _EXACT_BAND * SYMMETRY_TOLERANCE) | (diff < _TINY))
        exceeds = (exceeds or bool(np.any((ratio > SYMMETRY_TOLERANCE) & ~undecided))
                   or any(_exceeds_exactly(a, int(p) + start, int(q))
                          for p, q in np.argwhere(undecided)))
    return worst, where, exceeds


def check_symmetric(check_id: str, a: NDArray[np.float64], label: str) -> Check:
    """Symmetry part of A2/A3: |a_ij - a_ji| <= SYMMETRY_TOLERANCE sqrt(|a_ii a_jj|) per pair.

    Per pair, so that a large relative asymmetry of small entries is not hidden by a large
    entry elsewhere (M = [[1e12, 0], [0.999, 1]] fails); the scale sqrt(|a_ii a_jj|) bounds
    |a_ij| for a positive definite matrix and is invariant under the diagonal scalings D A D
    (a change of units per element).  Where a diagonal entry is 0 the pair is compared with its
    own size.
    """
    rel, (i, j), exceeds = _asymmetry(a)
    ok = not exceeds
    return Check(
        id=check_id, status=Status.PASS if ok else Status.FAIL,
        margin=Margin(SYMMETRY_TOLERANCE - rel, 1.0 - rel / SYMMETRY_TOLERANCE,
                      "relative asymmetry"),
        method=f"per pair |{label}_ij - {label}_ji| <= {SYMMETRY_TOLERANCE:g} "
               f"sqrt(|{label}_ii {label}_jj|) (the pair's own size where a diagonal entry "
               f"is 0), exact rationals within 2^-40 of the tolerance",
        detail=(f"{label} is exactly symmetric" if rel == 0 else
                f"max over pairs |{label}_ij - {label}_ji| / sqrt(|{label}_ii {label}_jj|) = "
                f"{rel:.3g} at [{i}, {j}]"),
        witness=None if ok else {"entry": [i, j], "value": float(a[i, j]),
                                 "transposed": float(a[j, i]), "relative_asymmetry": rel},
        values={"relative_asymmetry": rel},
    )


def _pd_check(check_id: str, a: NDArray[np.float64], label: str, units: str) -> Check:
    """Rigorous lambda_min(sym(a)) > 0; the margin is the certified lower bound."""
    exact_sym = exactly_symmetric(a)
    res = verify_positive_definite(a, symmetrize=not exact_sym)
    part = label if exact_sym else f"sym({label})"
    norm = _inf_norm(a)
    if res.passed:
        lower = float(res.lower_bound)
        return Check(
            id=check_id, status=Status.PASS,
            margin=Margin(lower, lower / norm if norm > 0 else 0.0, units),
            method=res.method,
            detail=f"lambda_min({part}) > {lower:.6g} {units} certified",
            values={"lambda_min_lower_bound": lower,
                    "lambda_min_estimate": float(res.eigenvalue_estimate),
                    "norm_inf": norm},
        )
    est = float(res.eigenvalue_estimate)
    witness = None
    if res.witness is not None:
        witness = {"eigenvector": res.witness["eigenvector"],
                   "rayleigh_quotient": float(res.witness["rayleigh_quotient"]),
                   "disproved": bool(res.witness["disproved"])}
    return Check(
        id=check_id, status=Status.FAIL,
        margin=Margin(est if math.isfinite(est) else -math.inf,
                      est / norm if math.isfinite(est) and norm > 0 else -math.inf, units),
        method=res.method,
        detail=f"{part} not proved positive definite: {res.reason}",
        witness=witness,
        values={"lambda_min_estimate": est, "norm_inf": norm},
    )


def check_mass_spd(params: ParameterSet) -> Check:
    """A2_mass_spd: M = M^T > 0 (symmetry within SYMMETRY_TOLERANCE, PD rigorous)."""
    sym = check_symmetric("A2_mass_spd", params.mass, "M")
    if not sym.passed:
        return sym
    return _pd_check("A2_mass_spd", params.mass, "M", "kg/m^2")


def _congruent_pd(check_id: str, a: NDArray[np.float64], mass: NDArray[np.float64],
                  label: str, units: str, reduced_units: str) -> Check:
    """PD of sym(a) (rigorous) and of M^{-1} a in the sense of the module docstring."""
    base = _pd_check(check_id, a, label, units)
    if not base.passed:
        return base
    scalar = identity_multiple(mass)
    if scalar is not None:
        return _reduced_by_scalar_mass(base, scalar, label, reduced_units)
    sym_a = a if exactly_symmetric(a) else np.triu((a + a.T) / 2) + np.triu((a + a.T) / 2, 1).T
    # exact power-of-two scaling of both matrices (the test's underflow floor would otherwise
    # swamp entries near 1e-300): sym_a' - c' M' > 0 with a' = 2^ka a, M' = 2^km M proves
    # sym_a - c M > 0 for c = 2^(km - ka) c'
    ka, sym_a = _unit_scaled(sym_a)
    km, mass = _unit_scaled(mass)
    reduced = f"M^-1 {label}"
    try:
        estimate = lambda_min_estimate(sym_a, mass)
    except (np.linalg.LinAlgError, ValueError):
        # M's Cholesky factorisation fails: M is not positive definite (A2 fails)
        return Check.not_evaluated(check_id, "M > 0", f"{reduced} is undefined as a "
                                   f"positive definite form: M is not positive definite, "
                                   f"A2_mass_spd fails", units=units)
    c_scaled = 0.999 * estimate
    c = _ldexp_down(c_scaled, km - ka)
    with np.errstate(over="ignore"):
        estimate = float(np.ldexp(estimate, km - ka))
    if not c_scaled > 0:
        return _replace(base, Status.FAIL,
                        f"{reduced} has lambda_min estimate {estimate:.6g} <= 0")
    c_mass = c_scaled * mass
    del mass                             # (the scaled copy: n x n memory at n = 10,000)
    shifted = sym_a - c_mass
    # rounding of c M, of the subtraction and of (a + a^T)/2; the absolute term covers underflow:
    # 2 u (|c M| + |shifted| + |sym_a|) + 2 eta, accumulated in place
    radius = np.abs(c_mass, out=c_mass)
    radius += np.abs(shifted)
    radius += np.abs(sym_a)
    del sym_a
    radius *= 2.0 * UNIT_ROUNDOFF
    radius += 2.0 * np.finfo(float).smallest_subnormal
    res = verify_positive_definite(shifted, radius=radius, refine=False,
                                   symmetrize=not exactly_symmetric(shifted))
    if not res.passed:
        return _replace(base, Status.FAIL,
                        f"{label} - c M > 0 not proved for c = {c:.6g}: {res.reason}")
    return Check(
        id=check_id, status=Status.PASS, margin=base.margin, method=base.method +
        f"; {label} - c M > 0 by the same test, c = {c:.6g}",
        detail=f"{base.detail}; {reduced} has real spectrum > {c:.6g} {reduced_units} certified",
        values={**base.values, "reduced_lambda_min_lower_bound": c,
                "reduced_lambda_min_estimate": estimate},
    )


def _reduced_by_scalar_mass(base: Check, m: float, label: str, reduced_units: str) -> Check:
    """The reduced bound of :func:`_congruent_pd` for ``M = m I`` from the proved one itself:
    ``lambda_min(sym a) > lower`` (``base``) and ``c m <= lower`` (exact rationals) give
    ``sym(a) - c M = sym(a) - c m I > 0``; c is the largest float with ``c m <= lower``, so no
    second eigenvalue estimate and Rump test are needed (the spectrum of ``M^-1 a`` is that of
    ``a`` divided by m)."""
    lower = float(base.values["lambda_min_lower_bound"])
    with np.errstate(over="ignore"):
        c = min(lower / m, sys.float_info.max)
    while c > 0 and Fraction(c) * Fraction(m) > Fraction(lower):
        c = math.nextafter(c, 0.0)
    estimate = float(base.values["lambda_min_estimate"]) / m
    return Check(
        id=base.id, status=Status.PASS, margin=base.margin, method=base.method +
        f"; M = m I (m = {m:.6g}): {label} - c M > 0 from lambda_min > {lower:.6g} >= c m "
        f"(exact rationals), c = {c:.6g}",
        detail=f"{base.detail}; M^-1 {label} has real spectrum > {c:.6g} {reduced_units} "
               f"certified",
        values={**base.values, "reduced_lambda_min_lower_bound": c,
                "reduced_lambda_min_estimate": estimate},
    )


# Rows of a matrix scaled back at a time in :func:`_unit_scaled` (no n x n temporary).
_SCALING_ROWS = 256


def _unit_scaled(a: NDArray[np.float64]) -> tuple[int, NDArray[np.float64]]:
    """(k, 2^k a) with max|2^k a| in [1/2, 1) when that scaling is exact (scaling back gives
    a, compared row block by row block), else (0, a)."""
    top = max(float(np.max(a)), -float(np.min(a)))
    if not (top > 0 and math.isfinite(top)):
        return 0, a
    k = -math.frexp(top)[1]
    scaled = _times_power_of_two(a, k)
    rows = _SCALING_ROWS
    exact = all(np.array_equal(_times_power_of_two(scaled[i:i + rows], -k), a[i:i + rows])
                for i in range(0, a.shape[0], rows))
    return (k, scaled) if exact else (0, a)


def _times_power_of_two(a: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """``np.ldexp(a, k)``: for a normal 2^k the product ``a * 2^k``, correctly rounded like
    ldexp (exact unless it leaves the normal range) and vectorised."""
    return a * math.ldexp(1.0, k) if -1022 <= k <= 1023 else np.ldexp(a, k)


def _inf_norm(a: NDArray[np.float64]) -> float:
    """max_i sum_j |a_ij|, row block by row block (the same row sums, no n x n temporary)."""
    return float(max(np.max(np.sum(np.abs(a[i:i + _SCALING_ROWS]), axis=1))
                     for i in range(0, a.shape[0], _SCALING_ROWS)))


def _ldexp_down(x: float, k: int) -> float:
    """2^k x for x >= 0, rounded towards zero if it leaves the normal range (a lower bound)."""
    try:
        y = math.ldexp(x, k)
    except OverflowError:
        return sys.float_info.max
    return y if y == 0 or math.ldexp(y, -k) == x else math.nextafter(y, 0.0)


def _replace(check: Check, status: Status, detail: str) -> Check:
    return Check(id=check.id, status=status, margin=check.margin, method=check.method,
                 detail=f"{check.detail}; {detail}", witness=check.witness, values=check.values)


def check_stiffness_pd(params: ParameterSet) -> Check:
    """A3_stiffness_pd: K^or > 0 and K = M^{-1} K^or > 0 (module docstring)."""
    return _congruent_pd("A3_stiffness_pd", params.stiffness, params.mass, "K^or", "Pa/m",
                         "1/s^2")


def check_viscosity_pd(params: ParameterSet) -> Check:
    """A3_viscosity_pd: H^or > 0 and H = M^{-1} H^or > 0 (module docstring)."""
    return _congruent_pd("A3_viscosity_pd", params.viscosity, params.mass, "H^or", "Pa s/m",
                         "1/s")


def check_diffusion_pd(params: ParameterSet) -> Check:
    """A3_diffusion_pd: C_h > 0."""
    return _pd_check("A3_diffusion_pd", params.diffusion, "C_h", "1/s")


def _fraction_gram(c_int: list[list[int]], q: int) -> list[list[Fraction]]:
    gram = [[0] * q for _ in range(q)]
    for row in c_int:
        ones = [k for k, v in enumerate(row) if v]
        for a in ones:
            for b in ones:
                gram[a][b] += 1
    return [[Fraction(v) for v in row] for row in gram]


def exact_rank(gram: list[list[Fraction]]) -> tuple[int, list[Fraction] | None]:
    """Rank of a square rational matrix by exact Gaussian elimination, and a null vector.

    Parameters
    ----------
    gram : list of list of Fraction
        A q x q matrix (the Gram matrix C_p^T C_p in :func:`check_relation_matrix`).

    Returns
    -------
    rank : int
    null : list of Fraction or None
        A nonzero v with gram v = 0 when rank < q, else None.
    """
    q = len(gram)
    a = [row[:] for row in gram]
    pivots: list[int] = []
    r = 0
    for col in range(q):
        piv = next((k for k in range(r, q) if a[k][col] != 0), None)
        if piv is None:
            continue
        a[r], a[piv] = a[piv], a[r]
        inv = 1 / a[r][col]
        a[r] = [v * inv for v in a[r]]
        for k in range(q):
            if k != r and a[k][col] != 0:
                f = a[k][col]
                a[k] = [vk - f * vr for vk, vr in zip(a[k], a[r], strict=True)]
        pivots.append(col)
        r += 1
    if r == q:
        return r, None
    free = next(c for c in range(q) if c not in pivots)
    null = [Fraction(0)] * q
    null[free] = Fraction(1)
    for row, col in enumerate(pivots):
        null[col] = -a[row][free]
    return r, null


def check_relation_matrix(params: ParameterSet) -> Check:
    """A6_relation_matrix: C_p binary, no zero row, full column rank (exact arithmetic)."""
    c_p = params.relation_matrix
    n, q = c_p.shape
    sv = np.linalg.svd(c_p, compute_uv=False)
    margin = Margin(float(sv[-1]), float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0,
                    "smallest singular value")
    method = "exact: entries compared with 0 and 1, rank of the integer Gram C_p^T C_p by " \
             "rational Gaussian elimination"

    def fail(detail: str, witness: dict[str, object]) -> Check:
        return Check(id="A6_relation_matrix", status=Status.FAIL,
                     margin=Margin(min(margin.absolute, 0.0), min(margin.relative, 0.0),
                                   margin.units),
                     method=method, detail=detail, witness=witness)

    nonbinary = np.argwhere((c_p != 0) & (c_p != 1))
    if nonbinary.size:
        i, j = (int(v) for v in nonbinary[0])
        return fail(f"C_p[{i}, {j}] = {c_p[i, j]:.6g} is not 0 or 1 ({len(nonbinary)} such "
                    f"entries)", {"entry": [i, j], "value": float(c_p[i, j])})
    zero_rows = np.nonzero(~np.any(c_p, axis=1))[0]
    if zero_rows.size:
        i = int(zero_rows[0])
        return fail(f"row {i} of C_p is zero: element {i} feels no pressure "
                    f"({zero_rows.size} zero rows)", {"row": i, "zero_rows": zero_rows.tolist()})
    rank, null = exact_rank(_fraction_gram(c_p.astype(int).tolist(), q))
    if null is not None:
        scale = math.lcm(*(v.denominator for v in null))
        vec = [int(v * scale) for v in null]
        return fail(f"C_p has rank {rank} < q = {q}: C_p v = 0 for the integer vector v",
                    {"null_vector": vec, "rank": rank})
    counts = np.sum(c_p, axis=1)
    return Check(
        id="A6_relation_matrix", status=Status.PASS, margin=margin, method=method,
        detail=(f"C_p ({n}x{q}) binary, every row nonzero ({int(counts.min())} to "
                f"{int(counts.max())} wells per element), rank {q}"),
        values={"rank": rank, "n": n, "q": q, "underactuated": q < n},
    )


def left_inverse(relation_matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """C_t = (C_p^T C_p)^{-1} C_p^T (eq. Ct), in floating point."""
    return np.linalg.solve(relation_matrix.T @ relation_matrix, relation_matrix.T)


def check_ct_left_inverse(params: ParameterSet) -> Check:
    """Ct_left_inverse: C_t C_p = I with a rigorous error bound; C_p C_p^T >= 0, diag >= 1.

    The bound: |C_t C_p - I| <= |fl(C_t C_p) - I| (1 + u) + gamma_{n+1} |C_t| |C_p| entrywise
    (rounding of the product and of the subtraction), evaluated with an upward inflation.
    """
    c_p = params.relation_matrix
    n, q = c_p.shape
    method = "C_t by LU solve; |C_t C_p - I| bounded by residual + gamma_(n+1) |C_t||C_p|"
    try:
        c_t = left_inverse(c_p)
    except np.linalg.LinAlgError:
        return Check(id="Ct_left_inverse", status=Status.FAIL,
                     margin=Margin(-math.inf, -math.inf, "max entry of C_t C_p - I"),
                     method=method, detail="C_p^T C_p is singular: no left inverse",
                     witness={"gram": (c_p.T @ c_p).tolist()})
    residual = np.abs(c_t @ c_p - np.eye(q))
    gamma = (n + 1) * UNIT_ROUNDOFF / (1 - (n + 1) * UNIT_ROUNDOFF)
    bound_matrix = residual * (1 + UNIT_ROUNDOFF) + gamma * (np.abs(c_t) @ np.abs(c_p))
    bound = float(np.max(bound_matrix)) * (1 + 1e-10)
    outer = c_p @ c_p.T
    nonneg = bool(np.all(outer >= 0))
    diag_min = float(np.min(np.diag(outer)))
    ok = bound <= LEFT_INVERSE_TOLERANCE and nonneg and diag_min >= 1
    detail = (f"max|C_t C_p - I| <= {bound:.3g} (tolerance {LEFT_INVERSE_TOLERANCE:g}); "
              f"C_p C_p^T {'entrywise nonnegative' if nonneg else 'has negative entries'}, "
              f"min diagonal {diag_min:g} ({'>=' if diag_min >= 1 else '<'} 1, Lemma 1)")
    witness = None
    if not ok:
        # the entry that breaks the condition: of C_t C_p - I, else of C_p C_p^T
        if bound > LEFT_INVERSE_TOLERANCE:
            cause, where = "residual_entry", np.argmax(bound_matrix)
        elif not nonneg:
            cause, where = "outer_negative_entry", np.argmin(outer)
        else:
            cause, where = "outer_small_diagonal_entry", np.argmin(np.diag(outer)) * (n + 1)
        i, j = np.unravel_index(int(where), (q, q) if cause == "residual_entry" else (n, n))
        witness = {cause: [int(i), int(j)], "bound": bound,
                   "outer_min": float(np.min(outer)), "outer_min_diagonal": diag_min}
    return Check(
        id="Ct_left_inverse", status=Status.PASS if ok else Status.FAIL,
        margin=Margin(LEFT_INVERSE_TOLERANCE - bound, 1.0 - bound / LEFT_INVERSE_TOLERANCE,
                      "max entry of C_t C_p - I"),
        method=method, detail=detail, witness=witness,
        values={"residual_bound": bound, "outer_nonnegative": nonneg,
                "outer_min_diagonal": diag_min},
    )
