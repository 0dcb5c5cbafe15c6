"""The observer error while plant and estimate slide: eq. (observer) with the slip weakening.

The appendix's matrix A~ leaves the friction out.  While the fault and its estimate both slide
forward, the friction difference linearises to ``W x~1`` with ``W = diag(mu'(delta) A sigma')``
(the slope of the nominal law, <= 0 where it weakens), and the error ``x~ = x - x^`` obeys, up
to the model mismatch delta(x, x^) of the appendix,

    x~1' = x~3,   x~2' = (I - G1 C_m) x~3,   M0 x~3' = -W x~1 - K0^or x~2 - (H0^or + M0 G2 C_m) x~3,

``G1 = lambda1 L1``, ``G2 = lambda2 L2``.  The slip and displacement errors enter only through
the force error ``f = W x~1 + K0^or x~2``; with ``z = (f, x~3)`` the 3n-dimensional error is

    z' = B(W) z,   B(W) = [[0, K0^or + W - K0^or G1 C_m], [-M0^{-1}, -M0^{-1} H0^or - G2 C_m]],

plus n neutral directions (slip offsets balanced by displacement offsets, ``W x~1 + K0^or x~2 =
0``, constant in time and invisible to a velocity sensor).  With ``W = 0`` the matrix B is
similar to the appendix's A~ (``f = K0^or x~2``); at the onset of slip, ``W = W0`` (slip
delta_0), the error's stiffness ``K0^or + W0`` has the unstable modes of the fault itself.

Two checks (``docs/observer.md`` section 8):

* ``observer_sliding_detectable``: every unstable mode of B(W0) (no gain) is seen by the
  declared output ``y_m = C_m x3``.  Proved constructively: an output injection that moves the
  unstable modes (Schur reordering and a small Riccati equation on them) is built and
  ``B(W0) - L C`` is certified Hurwitz (Lyapunov + Rump's test), which is equivalent to
  detectability.  The failing witness lists the unstable modes the output cannot see.
* ``observer_sliding_hurwitz``: with the declared gains, ``B(s W0)`` is Hurwitz for every
  ``s`` in [0, 1], i.e. for every uniform slip from the onset (s = 1) to full weakening (s = 0)
  of the shipped laws (``s = exp(-x1/d_c)`` for exponential weakening).  B is affine in ``s``,
  so a Lyapunov matrix verified at both ends of a sub-interval proves every ``s`` inside; [0, 1]
  is covered by bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from passivity_cert.checks.observer import (
    DENSE_DECAY_LIMIT,
    DENSE_SPECTRUM_LIMIT,
    PBH_TOLERANCE,
    damping_test,
    divided_by_mass,
    estimate_stiffness,
    low_rank_product,
    scaled_gains,
    unobservable_modes,
)
from passivity_cert.checks.overflow import (
    Overflow,
    all_finite,
    finite_or_raise,
    first_nonfinite,
    overflow_failure,
)
from passivity_cert.checks.sliding_injection import certified_injection, stabilizing_injection
from passivity_cert.model.friction import Coulomb, LinearSlipWeakening, SlipWeakening, StaticKinetic
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.decay import (
    balance_matrix,
    balanced_enclosure,
    eigenpair_witness,
)
from passivity_cert.verify.lmi import ShiftedLyapunov
from passivity_cert.verify.mirror import symmetric_eigh
from passivity_cert.verify.rigorous import (
    UNIT_ROUNDOFF,
    EnclosedMatrix,
    PDVerification,
    exactly_symmetric,
    gamma_bound,
    inflate,
    inflate_in_place,
    verify_lyapunov_decay,
    verify_positive_definite,
)

__all__ = [
    "WELL_POSED_ID",
    "SegmentCertificate",
    "SlidingModes",
    "certify_segment",
    "check_observer_friction_well_posed",
    "check_observer_sliding_detectable",
    "check_observer_sliding_hurwitz",
    "onset_weakening",
    "sliding_error_enclosure",
    "sliding_modes",
    "sliding_output_matrix",
    "stabilizing_injection",
]

DETECTABLE_ID = "observer_sliding_detectable"
HURWITZ_ID = "observer_sliding_hurwitz"
WELL_POSED_ID = "observer_friction_well_posed"
# Most Lyapunov anchors tried when covering s in [0, 1].
MAX_ANCHORS = 400
# Weakening factors screened for an unstable B(s) before the covering (failure witness).
SCREEN_POINTS = (1.0, 0.0, *np.linspace(0.0625, 0.9375, 15))
# An anchor's Lyapunov matrix certifies this fraction of its decay rate (smaller: wider
# sub-intervals, a smaller certified rate).
ANCHOR_DECAY_FRACTION = 0.2
_PHYSICAL = "(f, e3): force error f = W x~1 + K0^or x~2 (Pa), slip-rate error x~3 (m/s)"


def onset_weakening(params: ParameterSet) -> EnclosedMatrix:
    """``w = mu'(delta_0) A sigma'`` per element (Pa/m), enclosed: the diagonal of W0.

    ``value`` and ``radius`` are (n,) vectors.  Exact laws only: the slope of
    :class:`~passivity_cert.model.friction.SlipWeakening` is ``dmu/d_c exp(-delta_0/d_c)``
    (enclosed with python-flint's ``arb``, so that neither the exponential nor its underflow
    is trusted), of :class:`~passivity_cert.model.friction.LinearSlipWeakening` ``-(mu_s -
    mu_d)/d_c``
    while ``delta_0 < d_c`` (else 0); Coulomb and static/kinetic laws do not weaken with slip.

    Raises
    ------
    TypeError
        For a law with no closed-form slope.
    """
    law, n = params.friction, params.n
    scale = np.asarray(params.area * params.normal_stress, dtype=float)
    if isinstance(law, Coulomb | StaticKinetic):
        return EnclosedMatrix(np.zeros(n), np.zeros(n))
    if isinstance(law, SlipWeakening):
        from flint import arb

        dmu, d_c = (np.broadcast_to(np.asarray(v, dtype=float), (n,))
                    for v in (law.dmu, law.d_c))
        mids, rads = np.empty(n), np.empty(n)
        for i in range(n):
            w = (arb(float(dmu[i])) / arb(float(d_c[i]))
                 * (-arb(float(params.initial_slip[i])) / arb(float(d_c[i]))).exp()
                 * arb(float(scale[i])))
            mids[i], rads[i] = float(w.mid()), float(w.rad())
        return EnclosedMatrix(mids, inflate(rads + UNIT_ROUNDOFF * np.abs(mids)))
    if isinstance(law, LinearSlipWeakening):
        mu_s, mu_d, d_c = (np.broadcast_to(np.asarray(v, dtype=float), (n,))
                           for v in (law.mu_s, law.mu_d, law.d_c))
        slope = np.where(params.initial_slip < d_c, -((mu_s - mu_d) / d_c) * scale, 0.0)
        return EnclosedMatrix(slope, inflate(3 * UNIT_ROUNDOFF * np.abs(slope)))
    raise TypeError(f"friction law {type(law).__name__} has no closed-form slope")


def sliding_error_enclosure(params: ParameterSet, s: float, L1: NDArray[np.float64] | None = None,
                            L2: NDArray[np.float64] | None = None, *, gains: bool = True,
                            high_gain: bool = True,
                            weakening: NDArray[np.float64] | None = None) -> EnclosedMatrix:
    """``B(s W0)`` of the module docstring with an entrywise bound of its formation error.

    Parameters
    ----------
    params : ParameterSet
        Nominal model, friction law, output, epsilon and (unless given) the gains.
    s : float
        Weakening factor, 0 (fully weakened) to 1 (onset, slip delta_0).
    L1, L2 : ndarray or None
        n x m gains (None: from ``params``).
    gains : bool
        False gives the open-loop matrix (no output injection), for detectability.
    high_gain : bool
        Multiply the gains by ``lambda1 = 1/epsilon``, ``lambda2 = 1/epsilon^2`` (eq. observer).
    weakening : ndarray or None
        The diagonal of W (Pa/m, exact as given) instead of ``s W0``: the linearisation at
        any state (e.g. along a simulated trajectory).
    """
    n = params.n
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)
    K = np.asarray(params.nominal_stiffness, dtype=float)
    if weakening is None:
        w0 = onset_weakening(params)
        w = s * w0.value
        rw = inflate(s * w0.radius + u * np.abs(w))
    else:
        w = np.asarray(weakening, dtype=float)
        rw = np.zeros(n)
    minv = divided_by_mass(params, np.eye(n))
    h0 = divided_by_mass(params, params.nominal_viscosity)
    B12 = K + np.diag(w)
    r12 = np.diag(rw) + u * np.abs(B12)
    B22 = -h0.value
    r22 = h0.radius.copy()
    if gains:
        Cm = np.asarray(params.output, dtype=float)
        G1, G2 = scaled_gains(params, L1, L2, high_gain)
        KG = low_rank_product(K, G1, Cm)
        G2C = low_rank_product(None, G2, Cm)
        B12 = B12 - KG.value
        r12 = r12 + KG.radius + u * np.abs(B12)
        B22 = B22 - G2C.value
        r22 = r22 + G2C.radius + u * np.abs(B22)
    value = np.block([[np.zeros((n, n)), B12], [-minv.value, B22]])
    radius = np.block([[np.zeros((n, n)), r12], [minv.radius, r22]])
    return EnclosedMatrix(value, inflate(inflate(radius)))


def sliding_error_overflow(params: ParameterSet, s: float = 1.0,
                           L1: NDArray[np.float64] | None = None,
                           L2: NDArray[np.float64] | None = None, *, gains: bool = True,
                           high_gain: bool = True) -> str:
    """The first ingredient of :func:`sliding_error_enclosure` that overflows (inf or NaN),
    for a failure that names it; called only once the matrix is known not to be finite."""
    K = np.asarray(params.nominal_stiffness, dtype=float)
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)

    def stiffness() -> NDArray[np.float64]:
        w0 = onset_weakening(params)
        return K + np.diag(s * w0.value), inflate(s * w0.radius + u * np.abs(s * w0.value))

    quantities = [
        ("the onset weakening slope W0 = mu'(delta_0) A sigma' (friction.dmu / friction.d_c "
         "times area and normal stress)", lambda: onset_weakening(params)),
        ("M0^-1 (the inverse nominal mass)", lambda: divided_by_mass(params, np.eye(params.n))),
        ("M0^-1 H0^or (the nominal viscosity divided by the mass)",
         lambda: divided_by_mass(params, params.nominal_viscosity)),
        ("K0^or + s W0 (the error's stiffness)", stiffness)]
    if gains:
        Cm = np.asarray(params.output, dtype=float)
        quantities += [
            ("lambda1 L1 = L1 / epsilon", lambda: scaled_gains(params, L1, L2, high_gain)[0]),
            ("lambda2 L2 = L2 / epsilon^2", lambda: scaled_gains(params, L1, L2, high_gain)[1]),
            ("K0^or lambda1 L1 C_m (the position injection's force)",
             lambda: low_rank_product(K, scaled_gains(params, L1, L2, high_gain)[0], Cm)),
            ("lambda2 L2 C_m (the velocity injection)",
             lambda: low_rank_product(None, scaled_gains(params, L1, L2, high_gain)[1], Cm))]
    name = first_nonfinite(quantities)
    label = "B(s W0)" if gains else "B(W0) without gain"
    if name is None:
        return f"the sliding error matrix {label} (a sum of finite blocks, or its rounding bound)"
    return f"{name} (in the sliding error matrix {label})"


def sliding_output_matrix(params: ParameterSet) -> NDArray[np.float64]:
    """``C = [0, C_m]``: the output of the sliding error ``z = (f, x~3)`` (force error unseen)."""
    return np.hstack([np.zeros((params.m, params.n)), np.asarray(params.output, dtype=float)])


@dataclass(frozen=True)
class SlidingModes:
    """Unstable modes of the open-loop sliding error ``B(W0)`` and what the output sees of them.

    Attributes
    ----------
    eigenvalues : ndarray
        The eigenvalues with ``Re >= 0``.
    velocity_measure : ndarray
        ``||C_m e3|| / (||C_m||_2 ||e3||)`` of each (e3: the slip-rate part of the mode), the
        scale-free share of the mode's slip-rate shape the sensors see.
    unobservable : ndarray of bool
        PBH decision (balanced coordinates, ``passivity_cert.checks.observer.unobservable_modes``).
    shapes : ndarray
        Slip-rate shapes e3 (unit norm, real part of the phase-aligned vector), one column per
        mode.
    """

    eigenvalues: NDArray[np.complex128]
    velocity_measure: NDArray[np.float64]
    unobservable: NDArray[np.bool_]
    shapes: NDArray[np.float64] = field(repr=False)


def sliding_modes(params: ParameterSet,
                  schur: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                  ) -> SlidingModes:
    """The unstable modes of ``B(W0)`` without output injection and the PBH test on them.

    Parameters
    ----------
    params : ParameterSet
    schur : (ndarray, ndarray) or None
        The real Schur form ``(T, U)`` of the balanced ``B(W0)`` (:func:`balance_matrix` of
        ``sliding_error_enclosure(params, 1.0, gains=False).value``) when the caller has it;
        the eigenvectors are then ``U`` times those of the quasi-triangular ``T`` (no second
        dense reduction of ``B(W0)``).
    """
    n = params.n
    A = sliding_error_enclosure(params, 1.0, gains=False).value
    Ab, exps = balance_matrix(A)
    Cb = np.ldexp(sliding_output_matrix(params), exps[None, :])
    T, U = scipy.linalg.schur(Ab, output="real") if schur is None else schur
    w, VT = np.linalg.eig(T)
    V = U @ VT
    modes = unobservable_modes(Ab, Cb, eigen=(w, V))
    unstable = np.flatnonzero(w.real >= 0)
    e3 = V[n:, unstable] * np.ldexp(1.0, exps[n:, None])
    e3 = e3 / np.linalg.norm(e3, axis=0)
    Cm = np.asarray(params.output, dtype=float)
    measure = np.linalg.norm(Cm @ e3, axis=0) / np.linalg.norm(Cm, 2)
    hidden = np.array([np.any(np.abs(modes.eigenvalues - lam) <= 1e-9 * max(abs(lam), 1.0))
                       for lam in w[unstable]], dtype=bool)
    phase = np.exp(-1j * np.angle(e3[np.argmax(np.abs(e3), axis=0), np.arange(e3.shape[1])]))
    shapes = (e3 * phase).real
    return SlidingModes(w[unstable], measure, hidden, shapes)


def _mirror_fraction(params: ParameterSet, shape: NDArray[np.float64]) -> float | None:
    """Share of a mode shape antisymmetric under the fault's along-strike reflection."""
    if params.element_x is None or params.element_z is None:
        return None
    x, z = np.asarray(params.element_x), np.asarray(params.element_z)
    mirror = np.lexsort((-x, z))
    order = np.lexsort((x, z))
    perm = np.empty(params.n, dtype=int)
    perm[order] = mirror
    if not np.allclose(x[perm], x.min() + x.max() - x, rtol=1e-9, atol=1e-9 * np.ptp(x)):
        return None
    anti = 0.5 * (shape - shape[perm])
    return float(np.linalg.norm(anti) / np.linalg.norm(shape))


def check_observer_sliding_detectable(params: ParameterSet) -> Check:
    """observer_sliding_detectable: the declared output sees every unstable sliding mode.

    Detectability of ``(C, B(W0))`` (``C = [0, C_m]``, no gain), proved by an injection that
    makes ``B(W0) - L C`` certified Hurwitz (:func:`stabilizing_injection`,
    :func:`passivity_cert.verify.decay.certify_decay`).  Margin: the smallest scale-free PBH
    measure ``||C_m e3|| / (||C_m|| ||e3||)`` of an unstable mode minus ``PBH_TOLERANCE``.
    Witness on failure: the unstable modes the output cannot see (eigenvalue, measure, slip-rate
    shape, its antisymmetric share under the fault's mirror symmetry).
    """
    method = ("PBH on the unstable modes of the sliding error " + _PHYSICAL + " at the onset "
              "slip; pass proved by a stabilising injection (Schur reordering + Riccati on the "
              "unstable block, retried with other weights and shifts) certified Hurwitz by "
              "Lyapunov + Rump's test, balanced or in the Schur basis with the unstable block "
              "scaled (passivity_cert.checks.sliding_injection)")
    if 2 * params.n > DENSE_SPECTRUM_LIMIT:
        return _detectable_by_stiffness(params)
    try:
        A = sliding_error_enclosure(params, 1.0, gains=False)
    except TypeError as exc:
        return Check(id=DETECTABLE_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf,
                     "PBH measure"), method=method, detail=f"no linearisation: {exc}")
    if not all_finite(A.value, A.radius):
        return overflow_failure(DETECTABLE_ID, sliding_error_overflow(params, gains=False),
                                "PBH measure")
    Ab, exps = balance_matrix(A.value)
    schur = scipy.linalg.schur(Ab, output="real")     # one reduction for both uses below
    if not all_finite(*schur):
        return overflow_failure(DETECTABLE_ID, "the real Schur form of the balanced B(W0)",
                                "PBH measure")
    modes = sliding_modes(params, schur)
    k = modes.eigenvalues.size
    smallest = float(np.min(modes.velocity_measure)) if k else math.inf
    values: dict[str, Any] = {
        "unstable_count": k, "unobservable_unstable_count": int(modes.unobservable.sum()),
        "unstable_eigenvalues": [{"re": float(v.real), "im": float(v.imag)}
                                 for v in modes.eigenvalues],
        "velocity_pbh_measures": modes.velocity_measure, "outputs": params.m}
    margin = Margin(smallest - PBH_TOLERANCE, 1.0 - PBH_TOLERANCE / smallest
                    if smallest > 0 else -math.inf, "PBH measure")
    hidden = np.flatnonzero(modes.unobservable | (modes.velocity_measure <= PBH_TOLERANCE))
    # retried (other Riccati weights, a mode-adapted basis) only when every mode is seen
    proof = certified_injection(A, sliding_output_matrix(params), retry=not hidden.size,
                                balanced=(Ab, exps), schur=schur)
    cert = proof.certificate
    values["injection_attempts"] = list(proof.attempts)
    if proof.passed:
        detail = (f"all {k} unstable sliding modes seen by the {params.m} output(s) (smallest "
                  f"PBH measure {smallest:.3g}); an injection making the sliding error Hurwitz "
                  f"(alpha = {cert.alpha:.3g} 1/s) is certified")
        values["constructed_injection_alpha"] = cert.alpha
        return Check(id=DETECTABLE_ID, status=Status.PASS, margin=margin, method=method,
                     detail=detail, values=values)
    witness = {"unobservable_unstable_modes": [
        {"eigenvalue": {"re": float(modes.eigenvalues[j].real),
                        "im": float(modes.eigenvalues[j].imag)},
         "velocity_pbh_measure": float(modes.velocity_measure[j]),
         "antisymmetric_share": _mirror_fraction(params, modes.shapes[:, j]),
         "slip_rate_shape": modes.shapes[:, j]} for j in hidden]}
    if hidden.size:
        rates = ", ".join(f"{modes.eigenvalues[j].real:.3g}" for j in hidden)
        detail = (f"{hidden.size} of {k} unstable sliding modes (growth {rates} 1/s) are not "
                  f"seen by the {params.m} output(s) (PBH measure <= {PBH_TOLERANCE:g}): no gain "
                  f"can stabilise the observer error while the fault slides")
    else:
        detail = (f"{k} unstable sliding modes, all with PBH measure > {PBH_TOLERANCE:g} "
                  f"(smallest {smallest:.3g}, PBH margin {smallest - PBH_TOLERANCE:.3g} above "
                  f"the tolerance), but no stabilising injection could be certified after "
                  f"{len(proof.attempts)} attempts ({'; '.join(proof.attempts)}): "
                  f"detectability not proved")
        witness["certificate"] = None if cert is None else cert.method
        witness["injection_attempts"] = list(proof.attempts)
    return Check(id=DETECTABLE_ID, status=Status.FAIL, margin=margin, method=method,
                 detail=detail, witness=witness, values=values)


def _onset_stiffness(params: ParameterSet, scale: float = 1.0) -> EnclosedMatrix:
    """``K0^or + scale W0`` (the error's stiffness, no injection; scale 1: the onset),
    enclosed."""
    w0 = onset_weakening(params)
    S = np.array(params.nominal_stiffness, dtype=float)
    diagonal = np.diag_indices_from(S)
    S[diagonal] += scale * w0.value               # K + diag(w): the same sums, in place
    radius = np.abs(S)
    radius *= 2 * UNIT_ROUNDOFF
    radius[diagonal] += scale * w0.radius         # diag(r) + 2 u |S|, entry by entry
    return EnclosedMatrix(S, inflate_in_place(radius))


def _unseen_negative_directions(params: ParameterSet, S: NDArray[np.float64]
                                ) -> list[dict[str, Any]]:
    """Directions of negative onset stiffness (``S phi = nu M0 phi``, nu < 0) with the share of
    their slip-rate shape the sensors see: the unstable sliding modes of a large system."""
    M = np.asarray(params.nominal_mass, dtype=float)
    exact = exactly_symmetric(S) and np.max(np.abs(S)) < np.finfo(float).max / 2
    nu, phi = symmetric_eigh(S if exact else 0.5 * (S + S.T), M)    # mirror halves if set
    Cm = np.asarray(params.output, dtype=float)
    out = []
    for j in np.flatnonzero(nu < 0):
        shape = phi[:, j] / np.linalg.norm(phi[:, j])
        out.append({"stiffness_eigenvalue": float(nu[j]),
                    "velocity_pbh_measure": float(np.linalg.norm(Cm @ shape)
                                                  / np.linalg.norm(Cm, 2)),
                    "antisymmetric_share": _mirror_fraction(params, shape),
                    "slip_rate_shape": shape})
    return out


def _detectable_by_stiffness(params: ParameterSet) -> Check:
    """Detectability for a system too large for the dense Schur form: a passive injection
    ``gamma C_m^T C_m`` that makes ``K0^or + W0 + gamma C_m^T C_m`` positive definite (Rump's
    test) together with any damping ``delta C_m^T C_m`` makes the sliding error decay (error
    energy, LaSalle), hence the pair is detectable.  When no such gamma is proved the check
    fails (detectability not proved), with the negative-stiffness directions as witness."""
    method = (f"above {DENSE_SPECTRUM_LIMIT} states: a passive injection gamma C_m^T C_m with "
              f"K0^or + W0 + gamma C_m^T C_m > 0 proved by Rump's test (with a damping "
              f"injection the error energy then decays: LaSalle), sufficient for detectability")
    S = _onset_stiffness(params)
    directions = _unseen_negative_directions(params, S.value)
    values: dict[str, Any] = {"negative_stiffness_directions": len(directions),
                              "outputs": params.m, "route": "passive injection (large system)"}
    unseen = [d for d in directions if d["velocity_pbh_measure"] <= PBH_TOLERANCE]
    if not directions:
        gammas: tuple[float, ...] = (0.0,)
    elif unseen:                        # C_m^T C_m cannot lift a direction it does not see
        gammas = ()
    else:
        top = float(np.max(np.abs(S.value)))
        gammas = tuple(top * 4.0**k for k in range(-2, 12))
    if gammas:
        C = np.asarray(params.output, dtype=float)
        CtC = C.T @ C
        rC = inflate(gamma_bound(params.m) * (np.abs(C).T @ np.abs(C)))
    for gamma in gammas:
        X = S.value + gamma * CtC
        radius = inflate(S.radius + gamma * rC + UNIT_ROUNDOFF * (np.abs(X) + gamma * CtC))
        test = verify_positive_definite(X, radius=radius, symmetrize=True)
        if test.passed:
            values["gamma"] = gamma
            lower = float(test.lower_bound)
            return Check(id=DETECTABLE_ID, status=Status.PASS,
                         margin=Margin(lower, lower / (float(np.linalg.norm(X)) or 1.0), "Pa/m"),
                         method=method, values=values,
                         detail=(f"{len(directions)} negative-stiffness directions of the onset, "
                                 f"all removed by the passive injection gamma = {gamma:.4g} "
                                 f"Pa/m (lambda_min > {lower:.4g} Pa/m certified): detectable"))
    return Check(id=DETECTABLE_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf,
                 "Pa/m"), method=method, values=values,
                 witness={"unobservable_unstable_modes": unseen or directions},
                 detail=(f"detectability not proved: no passive injection makes K0^or + W0 "
                         f"positive definite ({len(directions)} negative-stiffness directions, "
                         f"{len(unseen)} with PBH measure <= {PBH_TOLERANCE:g}: the sensors "
                         f"cannot see them)"))


def _hurwitz_by_energy(params: ParameterSet, L1: NDArray[np.float64] | None,
                       L2: NDArray[np.float64] | None, high_gain: bool,
                       weakening_scale: float) -> Check | None:
    """``observer_sliding_hurwitz`` for L1 = 0 by the error energy, in n x n matrices.

    With L1 = 0 the error's stiffness ``K0^or + s W0`` is symmetric and decreasing in s; with
    ``sym(D)``, ``D = H0^or + M0 G2 C_m``, positive definite, ``V = f^T S^{-1} f / 2 +
    x~3^T M0 x~3 / 2`` decays by ``-x~3^T D x~3``: Hurwitz for every s in [0, scale] once
    ``K0^or + scale W0 > 0`` (LaSalle).  A negative direction of that stiffness is the failing
    witness (with dissipative damping the energy cannot return from below zero).  None when
    L1 != 0 (no such structure)."""
    if np.any(np.asarray(params.L1 if L1 is None else L1) != 0):
        return None
    d_test = damping_test(params, L1, L2, high_gain=high_gain).test
    S = _onset_stiffness(params, weakening_scale)
    method = (f"L1 = 0 above {DENSE_SPECTRUM_LIMIT} states: error energy V = f^T S^-1 f/2 + "
              f"x~3^T M0 x~3/2 with S = K0^or + s W0 (symmetric, smallest at s = "
              f"{weakening_scale:g}), dV/dt = -x~3^T D x~3 (LaSalle); Rump's test on S and on "
              f"sym(D)")
    s_test = verify_positive_definite(S.value, radius=S.radius, symmetrize=True)
    if d_test.passed and s_test.passed:
        lower = float(s_test.lower_bound)
        return Check(id=HURWITZ_ID, status=Status.PASS, margin=Margin(lower, lower / (
            float(np.linalg.norm(S.value)) or 1.0), "Pa/m"), method=method,
            values={"route": "error energy (large system)"},
            detail=(f"sliding error Hurwitz for every s in [0, {weakening_scale:g}] by its "
                    f"energy (stiffness lambda_min > {lower:.4g} Pa/m, dissipation lambda_min "
                    f"> {float(d_test.lower_bound):.4g} Pa s/m); no decay rate certified"))
    if not d_test.passed:
        return None
    # the smallest eigenpair of sym(S), from the failed test's witness (none: S not finite)
    nu = float(s_test.eigenvalue_estimate) if s_test.witness else -math.inf
    witness: dict[str, Any] = {"s": weakening_scale, "stiffness_eigenvalue": nu}
    if s_test.witness:
        phi = np.asarray(s_test.witness["eigenvector"])
        witness["direction"] = phi / np.linalg.norm(phi)
    else:
        witness["reason"] = s_test.reason
    return Check(id=HURWITZ_ID, status=Status.FAIL, margin=Margin(nu, -math.inf,
                 "Pa/m"), method=method, witness=witness,
                 detail=(f"the error's stiffness K0^or + W0 has a negative direction "
                         f"({nu:.4g} Pa/m): with dissipative damping and L1 = 0 the "
                         f"estimate cannot converge to a sliding fault"))


@dataclass(frozen=True)
class SegmentCertificate:
    """``B(s)`` Hurwitz for every s in [0, 1], proved on sub-intervals (common Lyapunov).

    ``intervals`` lists ``(a, b, alpha)``: on [a, b] one Lyapunov matrix is verified at both
    ends with decay ``alpha`` (so every ``B(s)``, s in [a, b], has ``Re lambda < -alpha``).
    ``alpha`` is the smallest over the intervals.  On failure ``witness`` names the
    sub-interval that could not be certified at the deepest level, and the rightmost eigenvalue
    there if a matrix is not Hurwitz.
    """

    status: Status
    alpha: float
    intervals: tuple[tuple[float, float, float], ...]
    method: str
    witness: dict[str, Any] | None = None

    @property
    def passed(self) -> bool:
        return self.status is Status.PASS


class _Rebalance(Exception):
    """The common balancing cannot be applied at some s: redo the proof unbalanced."""


def certify_segment(matrix: Any, *, max_anchors: int = MAX_ANCHORS,
                    exponents: NDArray[np.int64] | None = None) -> SegmentCertificate:
    """Prove ``matrix(s)`` Hurwitz for every s in [0, 1], ``matrix`` affine in s.

    ``matrix(s)`` returns an :class:`~passivity_cert.verify.rigorous.EnclosedMatrix` (enclosing the
    exact matrix at that s).  A matrix, its radius or a spectrum or Lyapunov matrix formed
    from them with an inf or NaN entry (floating-point overflow) fails the proof with the
    witness ``{"overflow": what, "s": s}``.  Every matrix is balanced by the same
    power-of-two similarity (of the midpoint matrix; ``exponents`` fixes it, zeros when it
    cannot be applied at every s).
    [0, 1] is covered from the left by sub-intervals [a, b]: an anchor c gets the Lyapunov
    matrix P of ``(B(c) + alpha I)^T P + P (B(c) + alpha I) = -I`` (alpha a fraction
    ``ANCHOR_DECAY_FRACTION`` of its decay rate); since
    ``S(s) = -(B(s)^T P + P B(s) + 2 alpha P) = I - (s - c) (dB^T P + P dB)`` is affine in s,
    the s where S stays positive definite follow in floating point from the eigenvalues of
    ``dB^T P + P dB``, and the interval is then proved by Rump's test at its
    two ends with the rounding enclosed
    (:func:`~passivity_cert.verify.rigorous.verify_lyapunov_decay`):
    S affine in s, positive at both ends, is positive in between.
    """
    ends: dict[float, EnclosedMatrix] = {}

    def at(s: float) -> EnclosedMatrix:
        if s not in ends:
            ends[s] = matrix(s)
            finite_or_raise(s, "B(s)", ends[s].value, ends[s].radius)
        return ends[s]

    exps = exponents
    try:
        if exps is None:
            _, _, exps = balanced_enclosure(at(0.5).value, at(0.5).radius)
        return _cover_balanced(at, exps, max_anchors)
    except Overflow as exc:
        return SegmentCertificate(
            Status.FAIL, math.nan, (), f"not proved: {exc.what} at s = {exc.s:g} has an inf "
            f"or NaN entry (floating-point overflow)",
            witness={"overflow": exc.what, "s": exc.s})


def _cover_balanced(at: Any, exps: NDArray[np.int64], max_anchors: int) -> SegmentCertificate:
    """:func:`_cover` with every matrix balanced by ``exps`` (unbalanced again when that
    cannot be applied at some s)."""

    def balanced(s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        enc = at(s)
        value, radius, used = balanced_enclosure(enc.value, enc.radius, exps)
        if not np.array_equal(used, exps):
            raise _Rebalance
        return value, radius

    try:
        return _cover(at, balanced, max_anchors)
    except _Rebalance:
        if not np.any(exps):
            raise
        return _cover_balanced(at, np.zeros_like(exps), max_anchors)


def _not_hurwitz(at: Any, s: float, w: NDArray[np.complex128],
                 proved: list[tuple[float, float, float]]) -> SegmentCertificate:
    """The failure at s, ``w`` the spectrum of B(s) (of its balanced similarity)."""
    pair = eigenpair_witness(at(s).value, complex(w[int(np.argmax(w.real))]))
    return SegmentCertificate(
        Status.FAIL, math.nan, tuple(proved), f"eigenvalues of B(s) at s = {s:g}: not Hurwitz",
        witness={"s": s, "eigenvalue": pair["eigenvalue"], "eigenvector": pair["eigenvector"]})


def _cover(at: Any, balanced: Any, max_anchors: int) -> SegmentCertificate:
    """The anchored covering of :func:`certify_segment` (``balanced(s)``: value, radius)."""
    proved: list[tuple[float, float, float]] = []
    for s in SCREEN_POINTS:                      # a matrix that is not Hurwitz fails at once
        w = np.linalg.eigvals(balanced(s)[0])
        finite_or_raise(s, "the eigenvalues of B(s)", w)
        if not np.max(w.real) < 0:
            return _not_hurwitz(at, s, w, proved)
    slope = balanced(1.0)[0] - balanced(0.0)[0]
    lo, width = 0.0, 1.0
    for _ in range(max_anchors):
        if lo >= 1.0:
            break
        c = min(lo + 0.5 * width, 1.0)
        lyap = ShiftedLyapunov(balanced(c)[0])
        finite_or_raise(c, "the eigenvalues of B(s)", lyap.eigenvalues())
        decay = -float(np.max(lyap.eigenvalues().real))
        if not decay > 0:
            return _not_hurwitz(at, c, lyap.eigenvalues(), proved)
        alpha = ANCHOR_DECAY_FRACTION * decay
        P = lyap.solve(alpha)
        if P is None:
            width *= 0.5
            continue
        T = slope.T @ P
        finite_or_raise(c, "the Lyapunov matrix P of B(s) or dB^T P", P, T + T.T)
        mu = np.linalg.eigvalsh(T + T.T)           # S(c + t) = I - t (T + T^T)
        reach_right = 1.0 / mu[-1] if mu[-1] > 0 else math.inf
        reach_left = -1.0 / mu[0] if mu[0] < 0 else math.inf
        if c - 0.9 * reach_left > lo:               # the anchor does not reach back to lo
            width = max(1.8 * (c - lo) * min(1.0, reach_left / (c - lo)), 0.0)
            if width <= 1e-12:
                break
            continue
        b = min(1.0, c + 0.9 * reach_right)
        B_lo, R_lo = balanced(lo)
        B_b, R_b = balanced(b)
        if (verify_lyapunov_decay(B_lo, P, alpha, A_radius=R_lo).passed
                and verify_lyapunov_decay(B_b, P, alpha, A_radius=R_b).passed):
            proved.append((lo, b, alpha))
            width, lo = 1.5 * (b - lo), b
        else:
            width = 0.5 * (b - lo)
    if lo < 1.0:
        return SegmentCertificate(
            Status.FAIL, math.nan, tuple(proved),
            f"[0, {lo:.6g}] proved, no Lyapunov matrix verified beyond s = {lo:.6g} "
            f"({len(proved)} sub-intervals, limit {max_anchors} anchors)",
            witness={"covered_up_to": lo, "last_width": width})
    return SegmentCertificate(
        Status.PASS, min(p[2] for p in proved), tuple(proved),
        f"B affine in s: [0, 1] covered by {len(proved)} sub-interval(s), each with one "
        f"Lyapunov matrix (Bartels-Stewart at an anchor) verified at both ends by Rump's test, "
        f"rounding enclosed, exact power-of-two balancing")


def check_observer_sliding_hurwitz(params: ParameterSet, L1: NDArray[np.float64] | None = None,
                                   L2: NDArray[np.float64] | None = None, *,
                                   high_gain: bool = True, weakening_scale: float = 1.0) -> Check:
    """observer_sliding_hurwitz: with the declared gains the sliding error decays at every slip.

    ``B(s W0)`` (module docstring) certified Hurwitz for every s in [0, 1] by
    :func:`certify_segment`: every uniform slip from the onset to full weakening, at the
    unpressurised effective stress sigma'.  ``weakening_scale`` widens the family to
    s in [0, scale] (e.g. a box of d_c or of the stress gradient, which scale W0 along the
    same direction).  Margin: the smallest certified decay rate (1/s).
    """
    values: dict[str, Any] = {"family": f"W = s W0, s in [0, {weakening_scale:g}] (uniform slip, "
                                        f"sigma' at p = 0)",
                              "epsilon": params.epsilon, "high_gain": high_gain}
    missing = [k for k, v in (("L1", L1 if L1 is not None else params.L1),
                              ("L2", L2 if L2 is not None else params.L2)) if v is None]
    if missing:
        return Check(id=HURWITZ_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf,
                     "1/s"), method="input check", detail=f"observer.{missing[0]}: no observer "
                     f"gain given; nothing to certify", values=values)
    if 2 * params.n > DENSE_SPECTRUM_LIMIT:
        energy = _hurwitz_by_energy(params, L1, L2, high_gain, weakening_scale)
        if energy is not None:
            return energy
    if 2 * params.n > DENSE_DECAY_LIMIT:
        return Check.not_available(
            HURWITZ_ID, params.n, f"the error energy applies to L1 = 0 with a dissipative "
            f"damping only, and the covering of s in [0, 1] needs Lyapunov matrices of "
            f"{2 * params.n} x {2 * params.n} (up to {DENSE_DECAY_LIMIT} states, "
            f"observer.DENSE_DECAY_LIMIT)", units="1/s")
    try:
        cert = certify_segment(lambda s: sliding_error_enclosure(params, s * weakening_scale,
                                                                 L1, L2,
                                                                 high_gain=high_gain))
    except TypeError as exc:
        return Check(id=HURWITZ_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf,
                     "1/s"), method="input check", detail=f"no linearisation: {exc}",
                     values=values)
    values["intervals"] = [list(iv) for iv in cert.intervals]
    if cert.witness is not None and "overflow" in cert.witness:
        s_at = cert.witness["s"] * weakening_scale
        what = (sliding_error_overflow(params, s_at, L1, L2, high_gain=high_gain)
                if cert.witness["overflow"] == "B(s)" else
                f"{cert.witness['overflow']} (B(s W0), the sliding error matrix with gains)")
        return overflow_failure(HURWITZ_ID, what, "1/s", values=values,
                                witness={"s": s_at})
    if cert.passed:
        return Check(id=HURWITZ_ID, status=Status.PASS, margin=Margin(cert.alpha, 1.0, "1/s"),
                     method=cert.method, values=values,
                     detail=(f"sliding error {_PHYSICAL} certified Hurwitz for every uniform "
                             f"slip (s = 0..{weakening_scale:g}), decay rate >= "
                             f"{cert.alpha:.4g} 1/s on "
                             f"{len(cert.intervals)} sub-interval(s)"))
    witness = cert.witness or {}
    if "eigenvalue" in witness:
        lam = witness["eigenvalue"]
        detail = (f"the sliding error grows at s = {witness['s']:g} (eigenvalue "
                  f"{lam['re']:.4g} {lam['im']:+.4g}i 1/s): with these gains the estimate "
                  f"diverges from a sliding fault")
        margin = Margin(-lam["re"], -math.inf, "1/s")
    else:
        detail = f"not certified: {cert.method}"
        margin = Margin(-math.inf, -math.inf, "1/s")
    return Check(id=HURWITZ_ID, status=Status.FAIL, margin=margin, method=cert.method,
                 detail=detail, witness=witness, values=values)


def check_observer_friction_well_posed(params: ParameterSet,
                                       L1: NDArray[np.float64] | None = None,
                                       L2: NDArray[np.float64] | None = None, *,
                                       high_gain: bool = True) -> Check:
    """observer_friction_well_posed: the estimate's own friction problem has a unique solution.

    The observer carries the nominal set-valued friction F^_r(x^) (eq. observer): at every
    instant its stuck forces solve a complementarity problem whose matrix, in the implicit step
    of h that any simulation or implementation takes, is ``(M0 + theta h D + theta^2 h^2 K0^or
    B)^{-1}`` (:func:`passivity_cert.checks.observer.estimate_mechanics`).  With M0, the symmetric
    parts of ``D = H0^or + M0 G2 C_m`` and of ``K0^or B = K0^or (I - G1 C_m)`` positive
    definite, that matrix has a positive definite symmetric part for every h, so the box LCP
    has exactly one solution (a P-matrix); a position injection that makes ``K0^or B``
    indefinite leaves the estimate's stick/slip ambiguous at large steps.  Sufficient, proved
    with Rump's test on the enclosed symmetric parts.  Margin: the smaller certified
    ``lambda_min`` of the two, relative to the norm (Pa/m for the stiffness).
    """
    method = ("Rump's test on the symmetric parts of the estimate's stiffness K0^or (I - "
              "lambda1 L1 C_m) and damping H0^or + M0 lambda2 L2 C_m, rounding enclosed "
              "(sufficient for a unique friction LCP at every step size)")
    try:
        scaled_gains(params, L1, L2, high_gain)
    except ValueError as exc:
        return Check(id=WELL_POSED_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf,
                     ""), method="input check", detail=f"{exc}; nothing to certify")
    results: dict[str, PDVerification | None] = {}
    stiffness = estimate_stiffness(params, L1, L2, high_gain=high_gain)
    scale = float(np.linalg.norm(stiffness.value)) or 1.0
    finite = bool(np.all(np.isfinite(stiffness.value)) and np.all(np.isfinite(stiffness.radius)))
    results["stiffness K0^or B"] = (verify_positive_definite(stiffness.value,
                                                             radius=stiffness.radius,
                                                             symmetrize=True)
                                    if finite else None)
    del stiffness                                 # one n x n enclosure at a time
    damping = damping_test(params, L1, L2, high_gain=high_gain)   # shared with the others
    results["damping D"] = damping.test if damping.finite else None
    failed = [k for k, r in results.items() if r is None or not r.passed]
    if not failed:
        lower = float(results["stiffness K0^or B"].lower_bound)
        return Check(id=WELL_POSED_ID, status=Status.PASS, margin=Margin(lower, lower / scale,
                     "Pa/m"), method=method,
                     detail=(f"the estimate's stiffness and damping have positive definite "
                             f"symmetric parts (lambda_min > {lower:.4g} Pa/m and > "
                             f"{float(results['damping D'].lower_bound):.4g} Pa s/m): its "
                             f"friction problem is well posed at every step size"))
    name = failed[0]
    res = results[name]
    if res is None or res.method == "input check":        # an inf or NaN entry
        which = {"stiffness K0^or B": "the estimate's stiffness K0^or (I - lambda1 L1 C_m)",
                 "damping D": "the estimate's damping D = H0^or + M0 lambda2 L2 C_m"}[name]
        how = "" if res is None else f" ({res.reason})"
        return overflow_failure(WELL_POSED_ID, f"{which} or its rounding bound{how}", "Pa/m",
                                witness={"matrix": name})
    witness: dict[str, Any] = {"matrix": name}
    estimate = math.nan
    if res is not None:
        estimate = float(res.eigenvalue_estimate)
        witness.update({"reason": res.reason, **(res.witness or {})})
    return Check(id=WELL_POSED_ID, status=Status.FAIL,
                 margin=Margin(estimate if math.isfinite(estimate) else -math.inf,
                               estimate / scale if math.isfinite(estimate) else -math.inf,
                               "Pa/m"), method=method, witness=witness,
                 detail=(f"the estimate's {name} has an indefinite symmetric part "
                         f"(lambda_min ~ {estimate:.4g}): the observer's stick/slip is not "
                         f"unique at large steps (a position injection lambda1 L1 that is "
                         f"not passive)"))
