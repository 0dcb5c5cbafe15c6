"""The theta step of a friction system, with the set-valued friction solved exactly per step.

The scheme (for the plant; the observer uses the same step with output injection)::

    v_theta = (1 - theta) v0 + theta v1,       u1 = u0 + h (B v_theta + a),
    M (v1 - v0) = h (-K u_theta - H v_theta + f_theta) + P,      u_theta = u0 + theta (u1 - u0),
    delta1 = delta0 + h |v_theta|,

with P the friction impulse over the step.  Per element, the box complementarity of eq. (Fr)::

    v1_i = 0           and  |P_i| <= h F_s,i(delta1, p1)        (stuck), or
    v1_i != 0          and  P_i = -h F_i(delta1, p1) sign(v1_i)  (slipping, kinetic value),

is a box LCP  v1 = W P + W r  with W = (M + theta h H + theta^2 h^2 K B)^{-1}  (``sim.lcp``),
solved exactly at each step, no regularisation.  For a linear first-order system x' = A x + B
lambda this is exactly Siconos's Euler-Moreau theta scheme (theta applied to the whole state,
the relay impulse at the end of the step), which ``tests/test_siconos.py`` reproduces.

The coefficient mu(delta) and the thresholds are taken at the END of the step (a fixed point
on delta1, ``theta_step``).  ``StepOperator`` holds W per step size (one eigendecomposition
for every step size on the generated faults); the high-gain observer of ``sim.controllers``
takes the same step with output injection.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from passivity_cert.model.friction import FrictionLaw
from sim.lcp import FactorCache, LCPResult, factor_cache_bytes, solve_box_lcp, solve_warm
from sim.lcp_operator import KrylovFailure, krylov_solve, solve_operator_lcp
from sim.timestepping.products import LowRank, ModalProducts, ProductStepOperator

__all__ = ["MODAL_MIN_N", "MODAL_W_KEPT", "STEP_MATRICES", "LCPStarts", "MechanicalStep",
           "PreparedStep", "StepFailure", "StepOperator", "cached_step_sizes", "max_abs",
           "step_operator", "step_operator_bytes", "theta_step"]


class StepFailure(RuntimeError):
    """A step could not be solved (fixed point or Newton); the integrator halves h."""


class _SetCycle(StepFailure):
    """The active-set iteration revisited a set (degenerate, non-unique step)."""


_MODAL_TOL = 1e-12
"""Largest entry of D~ V - V diag(gamma) (the damping off the stiffness's eigenbasis), relative
to max |gamma|, for which ``StepOperator`` uses the modal form of W (measured on the generated
faults, whose modal damping 2 zeta sqrt(m) K^(1/2) commutes with K: about 1e-15)."""


MODAL_MIN_N = 200
"""Smallest n for which ``StepOperator`` looks for the modal form: below it the inverse per step
size costs well under a millisecond (n = 100: 0.3 ms), and the closed loops' step sequences
change with the rounding of W (docs/simulator.md, Performance), so small systems keep the
plain inverse."""


_EIGH: dict[bytes, tuple[NDArray, NDArray]] = {}
"""eigh of the last stiffness matrices seen (keyed by a digest of their bytes): the plant and
the observer's nominal model share K on the generated faults."""

_MODAL: dict[bytes, tuple[NDArray, NDArray, NDArray] | None] = {}
"""``_modal_basis`` of the last (M, K, D) seen, keyed by a digest of their bytes: the plant and
the observer's nominal model (M0, K0, H0) are the same matrices by default, so their
operators share one basis and, through ``_MODAL_W``, the modal W of each step size."""

_MODAL_W: dict[tuple[bytes, float, float], NDArray] = {}
"""The last modal ``Q diag(1 / g) Q^T`` built, per (basis digest, h, theta): the plant builds
W of a new step size, and the observer's operator on the same basis takes it (adding its
low-rank Woodbury term) instead of a second n x n product."""

MODAL_W_KEPT = 2
"""Entries ``_MODAL_W`` keeps."""

STEP_CACHE_BYTES = 6e8
"""Bytes of W and What that a ``StepOperator`` keeps across its step sizes, above its minimum
of two step sizes (``cached_step_sizes``; n = 2500: 6 step sizes)."""


def cached_step_sizes(n: int, cache_size: int = 8) -> int:
    """Step sizes a ``StepOperator`` of n elements keeps: ``cache_size``, at least 2, and at
    most as many as ``STEP_CACHE_BYTES`` hold (two n x n arrays each)."""
    return max(2, min(cache_size, int(STEP_CACHE_BYTES // (16 * n * n + 1))))


def step_operator_bytes(n: int) -> float:
    """Most bytes of the arrays a dense ``StepOperator`` of n elements keeps per step size
    (W, What and the ``sim.lcp.FactorCache`` of W), over all its step sizes.

    Parameters
    ----------
    n : int
        Elements of the operator (W is n x n).

    Returns
    -------
    float
        ``cached_step_sizes(n)`` times (two n x n float64 arrays and
        ``sim.lcp.factor_cache_bytes(n)``).
    """
    return cached_step_sizes(n) * (16.0 * n * n + factor_cache_bytes(n))


def _digest(*matrices: NDArray) -> bytes:
    sha = hashlib.sha1()
    for matrix in matrices:
        sha.update(str(matrix.shape).encode())
        sha.update(np.ascontiguousarray(matrix).reshape(-1).view(np.uint8))  # no n x n copy
    return sha.digest()


def _remember(store: dict, key: object, value: object, size: int) -> None:
    """Keep ``value`` under ``key`` in ``store``, dropping the oldest beyond ``size`` entries."""
    if len(store) >= size:
        store.pop(next(iter(store)))
    store[key] = value


def _eigh(matrix: NDArray) -> tuple[NDArray, NDArray]:
    key = _digest(matrix)
    hit = _EIGH.get(key)
    if hit is None:
        hit = np.linalg.eigh(matrix)
        _remember(_EIGH, key, hit, 2)
    return hit


def _shared_modal_basis(mass: NDArray, stiffness: NDArray, damping: NDArray
                        ) -> tuple[bytes, tuple[NDArray, NDArray, NDArray] | None]:
    """(digest of (M, K, D), ``_modal_basis``), computed once for equal matrices."""
    if mass.shape[0] < MODAL_MIN_N:
        return b"", None
    key = _digest(mass, stiffness, damping)
    if key not in _MODAL:
        _remember(_MODAL, key, _modal_basis(mass, stiffness, damping), 2)
    return key, _MODAL[key]


_SPECTRA: dict[bytes, tuple[NDArray, NDArray, NDArray, NDArray] | None] = {}
"""``modal_spectrum`` of the last (M, K, D) seen, for the product step operators: with
M = m I the plant's and the observer's hold the one eigenvector array of ``_EIGH``."""


def _shared_modal_spectrum(mass: NDArray, stiffness: NDArray, damping: NDArray
                           ) -> tuple[NDArray, NDArray, NDArray, NDArray] | None:
    """``modal_spectrum`` of (M, K, D) at any size, computed once for equal matrices."""
    key = _digest(mass, stiffness, damping)
    if key not in _SPECTRA:
        _remember(_SPECTRA, key, modal_spectrum(mass, stiffness, damping, 1), 2)
    return _SPECTRA[key]


def _modal_basis(mass: NDArray, stiffness: NDArray, damping: NDArray
                 ) -> tuple[NDArray, NDArray, NDArray] | None:
    """(Q, lambda, gamma) with ``M + a D + b K = Q^-T diag(1 + a gamma + b lambda) Q^-1``:
    Q = M^(-1/2) V from ``modal_spectrum``, so that ``(M + a D + b K)^{-1} = Q diag(1 / (1 +
    a gamma + b lambda)) Q^T`` for every step.  None when the structure is absent or n <
    ``MODAL_MIN_N`` (then every step size costs an inverse)."""
    spectrum = modal_spectrum(mass, stiffness, damping, MODAL_MIN_N)
    if spectrum is None:
        return None
    V, scale, lam, gamma = spectrum
    return scale[:, None] * V, lam, gamma


_CHECK_ROWS = 1024
"""Rows per block of the modal check D~ V - V diag(gamma) (no n x n temporary)."""


def modal_spectrum(mass: NDArray, stiffness: NDArray, damping: NDArray, min_n: int
                   ) -> tuple[NDArray, NDArray, NDArray, NDArray] | None:
    """(V, M^(-1/2) diagonal, lambda, gamma) of the modal decomposition of (M, K, D).

    For a diagonal M > 0 and symmetric K, D that commute after the scaling M^(-1/2) (D a
    function of K, as the modal damping of the fault generator): K~ = M^(-1/2) K M^(-1/2)
    = V diag(lambda) V^T and D~ V = V diag(gamma), checked to ``_MODAL_TOL``.  With M = m I,
    V is the eigenvector array of K itself, shared (``_EIGH``) by operators on the same K.
    None when the structure is absent or n < ``min_n``.
    """
    m = np.diag(mass)
    # M diagonal: with every m_i > 0, no other nonzero entry (no n x n temporary)
    if (m.size < min_n or not np.all(m > 0) or np.count_nonzero(mass) != m.size
            or not np.array_equal(stiffness, stiffness.T)
            or not np.array_equal(damping, damping.T)):
        return None
    scale = 1.0 / np.sqrt(m)
    if np.all(m == m[0]):
        # M = m I: the eigenvectors of K itself (shared with another operator on the same K)
        lam, V = _eigh(stiffness)
        lam = lam / m[0]
    else:
        lam, V = np.linalg.eigh(scale[:, None] * stiffness * scale[None, :])
    scaled = scale[:, None] * damping
    scaled *= scale[None, :]
    DV = scaled @ V
    del scaled
    gamma = np.einsum("ij,ij->j", V, DV)
    off = max((np.max(np.abs(DV[i:i + _CHECK_ROWS] - V[i:i + _CHECK_ROWS] * gamma))
               for i in range(0, m.size, _CHECK_ROWS)), default=0.0)
    if off > _MODAL_TOL * max(np.max(np.abs(gamma)), 1e-300):
        return None
    return V, scale, lam, gamma


class StepOperator:
    """The linear part of the theta step, cached per (h, theta).

    ``M (v1 - v0) = h(-K u_theta - D v_theta + f) + P`` with ``u1 = u0 + h (B v_theta + a)``:
    ``W = (M + theta h D + theta^2 h^2 K B)^{-1}`` and ``G = D + theta h K B``.
    ``coupling`` B defaults to the identity (the plant); the observer has B = I - lambda1 L1 C_m.
    ``damping_update`` = (U, V) adds the low-rank term U V to D (the observer's output
    injection M0 lambda2 L2 C_m).  Each cached (h, theta) also keeps a ``sim.lcp.FactorCache``
    of its W (with What = W^{-1}), so that the friction LCPs of every step with that h reuse
    their free-set factorisations.

    When M is diagonal and D commutes with K (``_modal_basis``; B the identity) one
    eigendecomposition at construction gives W of every step size as ``Q diag(g) Q^T`` (a
    matrix product instead of an inverse per step size), plus a Woodbury correction for the
    low-rank damping.  Operators on equal (M, K, D) (the plant and the observer's nominal
    model) share the basis and the product of each step size (``_MODAL_W``).
    """

    def __init__(self, mass: NDArray, stiffness: NDArray, damping: NDArray,
                 coupling: NDArray | None = None, cache_size: int = 8, *,
                 damping_update: tuple[NDArray, NDArray] | None = None) -> None:
        self.mass = np.asarray(mass, dtype=float)
        self.stiffness = np.asarray(stiffness, dtype=float)
        base = np.asarray(damping, dtype=float)
        self.update = None
        if damping_update is not None:
            self.update = tuple(np.asarray(x, dtype=float) for x in damping_update)
            self.damping = base + self.update[0] @ self.update[1]
        else:
            self.damping = base
        self.kb = self.stiffness if coupling is None else self.stiffness @ coupling
        self.coupling = coupling
        self.symmetric = bool(np.array_equal(self.damping, self.damping.T)
                              and np.array_equal(self.kb, self.kb.T))
        self._modal_key, self.modal = (_shared_modal_basis(self.mass, self.stiffness, base)
                                       if coupling is None else (b"", None))
        mass_diag = np.diag(self.mass)
        self._mass_diag = (mass_diag if np.array_equal(self.mass, np.diag(mass_diag))
                           else None)
        self._cache: dict[tuple[float, float], tuple[NDArray, NDArray, FactorCache]] = {}
        self._cache_size = cached_step_sizes(self.mass.shape[0], cache_size)

    def mass_times(self, v: NDArray) -> NDArray:
        """M v (by the diagonal when M is diagonal: the same numbers as the product)."""
        return self._mass_diag * v if self._mass_diag is not None else self.mass @ v

    def _modal_w(self, h: float, theta: float) -> NDArray:
        """``Q diag(1 / g) Q^T`` of the modal basis, shared by the operators on that basis."""
        key = (self._modal_key, float(h), float(theta))
        W = _MODAL_W.get(key)
        if W is None:
            Q, lam, gamma = self.modal
            g = 1.0 + theta * h * gamma + theta**2 * h**2 * lam
            if np.all(g > 0):
                R = Q * (1.0 / np.sqrt(g))
                W = R @ R.T  # a symmetric rank-k product: exactly symmetric
            else:
                W = (Q / g) @ Q.T
                W = 0.5 * (W + W.T)
            _remember(_MODAL_W, key, W, MODAL_W_KEPT)
        return W

    def _inverse(self, what: NDArray, h: float, theta: float) -> NDArray:
        """W = What^{-1}: modal (with the Woodbury term of ``update``) or by an inverse."""
        if self.modal is None:
            W = np.linalg.inv(what)
            return 0.5 * (W + W.T) if self.symmetric else W
        W = self._modal_w(h, theta)
        if self.update is not None:
            U, V = self.update
            a = theta * h
            WU = W @ U
            VW = V @ W
            cap = np.eye(V.shape[0]) + a * (V @ WU)
            W = W - a * (WU @ np.linalg.solve(cap, VW))
            if self.symmetric:
                W = 0.5 * (W + W.T)
        return W

    def entry(self, h: float, theta: float) -> tuple[NDArray, NDArray, FactorCache]:
        """(W, W^{-1}, factor cache of W) for step h."""
        key = (float(h), float(theta))
        hit = self._cache.pop(key, None)
        if hit is not None:
            self._cache[key] = hit  # least recently used first: h_max stays cached
            return hit
        what = self.mass + theta * h * self.damping + theta**2 * h**2 * self.kb
        W = self._inverse(what, h, theta)
        if len(self._cache) >= self._cache_size:
            self._cache.pop(next(iter(self._cache)))
        # W is exactly symmetric when the operator is (``_inverse``): no n x n test needed
        hit = (W, what, FactorCache(W, inverse=what, symmetric=True if self.symmetric else None))
        self._cache[key] = hit
        return hit

    def damping_times(self, h: float, theta: float, v: NDArray) -> NDArray:
        """G v with ``G = D + theta h K B`` (the velocity term of the step's right-hand side)."""
        return self.damping @ v + theta * h * (self.kb @ v)


STEP_MATRICES = ("dense", "krylov")
"""How a step operator holds W: ``dense`` arrays per step size (``StepOperator``) or products
through the modal basis with the LCP on operator products (``ProductStepOperator``)."""


def step_operator(mass: NDArray, stiffness: NDArray, damping: NDArray,
                  coupling: LowRank | None = None, damping_update: LowRank | None = None,
                  step_matrices: str = "dense") -> StepOperator | ProductStepOperator:
    """The step operator of a friction system: B = I + ``coupling``, D + ``damping_update``.

    ``step_matrices`` (``STEP_MATRICES``): ``dense``, or ``krylov`` (nothing n x n but the
    modal basis; it needs a diagonal M and a damping that commutes with K).

    Raises
    ------
    ValueError
        ``step_matrices`` unknown, or ``krylov`` for a system without the modal structure.
    """
    if step_matrices == "dense":
        n = np.shape(mass)[0]
        return StepOperator(mass, stiffness, damping,
                            None if coupling is None else np.eye(n) + coupling.dense(),
                            damping_update=None if damping_update is None
                            else (damping_update.scale * damping_update.left,
                                  damping_update.right))
    if step_matrices != "krylov":
        raise ValueError(f"step_matrices: expected one of {STEP_MATRICES}, got "
                         f"{step_matrices!r}")
    mass, stiffness, damping = (np.asarray(x, dtype=float) for x in (mass, stiffness, damping))
    modal = _shared_modal_spectrum(mass, stiffness, damping)
    if modal is None:
        raise ValueError("step_matrices: 'krylov' expects a diagonal positive mass and a "
                         "symmetric damping that commutes with the stiffness (the modal "
                         "structure of the generated faults); use 'dense'")
    return ProductStepOperator(mass, stiffness, damping, coupling, damping_update, modal)


@dataclass(frozen=True)
class MechanicalStep:
    """End of one theta step of a friction system."""

    slip: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    v_theta: NDArray[np.float64]
    impulse: NDArray[np.float64]
    modes: NDArray[np.int8]
    direction: NDArray[np.float64]
    static: NDArray[np.float64]
    kinetic: NDArray[np.float64]
    lcp_solves: int
    exact: bool = True
    starts: LCPStarts | None = None
    """Warm starts for another evaluation of the same step (``LCPStarts``)."""


@dataclass(frozen=True)
class LCPStarts:
    """(active set, impulse) of the two friction LCPs of a theta step without the exact slip:
    the predictor's (thresholds at the guessed slip) and the frozen-threshold one's (None
    before it has run), to warm-start each LCP of another evaluation of the same step.

    The joint plant-controller Newton evaluates one step under trial pressures that differ
    slightly: each LCP's solution is then close to its own earlier one, while the two LCPs'
    solutions differ by the slip of the step (on the 100 x 100 fault at h = 2e4 s 2348
    against 3666 free elements of the observer's).
    """

    predictor: tuple[NDArray[np.int8], NDArray[np.float64]]
    frozen: tuple[NDArray[np.int8], NDArray[np.float64]] | None = None


class PreparedStep:
    """The part of one theta step that does not depend on the friction thresholds.

    ``rhs = M v0 + h (f - K u0) - h G (1 - theta) v0 [- theta h^2 K a]`` and the free
    velocity ``W rhs``; inside the joint plant-controller Newton only the thresholds (through
    the pressure) change between evaluations, so this is computed once per step.  The
    friction coefficients at the predicted slip are memoised per law.
    """

    def __init__(self, op: StepOperator, h: float, theta: float, slip0: NDArray, u0: NDArray,
                 v0: NDArray, force: NDArray | None = None,
                 drift: NDArray | None = None) -> None:
        W, what, factors = op.entry(h, theta)
        self.op, self.h, self.theta = op, h, theta
        self.W, self.what, self.factors = W, what, factors
        self.slip0, self.u0, self.v0 = slip0, u0, v0
        self.c = (1.0 - theta) * v0
        rhs = op.mass_times(v0) - h * (op.stiffness @ u0)
        if theta != 1.0:
            rhs -= h * op.damping_times(h, theta, self.c)
        if force is not None:
            rhs += h * force
        if drift is not None:
            rhs -= theta * h * h * (op.stiffness @ drift)
        self.rhs = rhs
        self.free = W @ rhs
        self.drift = drift
        self.slip_guess = slip0 + h * np.abs(self.c + theta * v0)
        self._coefficients: dict[int, tuple[FrictionLaw, NDArray, NDArray]] = {}

    def guess_coefficients(self, law: FrictionLaw) -> tuple[NDArray, NDArray]:
        """(mu_static, mu) at the predicted end-of-step slip."""
        hit = self._coefficients.get(id(law))
        if hit is None or hit[0] is not law:
            mu_k = np.asarray(law.mu(self.slip_guess), dtype=float)
            hit = (law, _static(law, self.slip_guess, mu_k), mu_k)
            self._coefficients[id(law)] = hit
        return hit[1], hit[2]


Thresholds = Callable[[NDArray], tuple[NDArray, NDArray, NDArray]]
"""slip1 -> (static F_s, kinetic F, dF/d(delta)) per element at the end of the step."""


def _static(law: FrictionLaw, slip: NDArray, mu_k: NDArray) -> NDArray:
    """mu_static(slip), reusing mu(slip) for laws without a static jump."""
    if type(law).mu_static is FrictionLaw.mu_static:
        return mu_k
    return np.asarray(law.mu_static(slip), dtype=float)


def _thresholds(law: FrictionLaw, strength: NDArray) -> Thresholds:
    """slip1 -> (F_s, F, dF/d delta) for a law and a strength A sigma'(p)."""

    def thresholds(slip1: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        mu_k = np.asarray(law.mu(slip1), dtype=float)
        return (_static(law, slip1, mu_k) * strength, mu_k * strength,
                law.slope(slip1) * strength)

    return thresholds


_EPS = float(np.finfo(float).eps)


def max_abs(x: NDArray) -> float:
    """max |x| (0 for an empty array)."""
    return float(np.abs(x).max()) if x.size else 0.0


def _lcp(factors: FactorCache | ModalProducts, free: NDArray, bound: NDArray,
         lam: NDArray | None, active: NDArray | None, rhs: NDArray) -> LCPResult:
    """The friction LCP of a step (box +-bound), warm-started from ``active`` when known;
    on operator products (``sim.lcp_operator``) for a ``ProductStepOperator``'s step."""
    if isinstance(factors, ModalProducts):
        return solve_operator_lcp(factors, free, -bound, bound, lam, active0=active,
                                  inverse_b=rhs)
    if active is None:
        return solve_box_lcp(factors.W, free, -bound, bound, lam, factors=factors,
                             inverse_b=rhs)
    return solve_warm(factors, free, -bound, bound, lam, active, rhs)


def theta_step(op: StepOperator, h: float, theta: float, slip0: NDArray, u0: NDArray,
               v0: NDArray, mode0: NDArray, force: NDArray | None, law: FrictionLaw,
               strength: NDArray, impulse_guess: NDArray | None = None,
               drift: NDArray | None = None, max_sets: int = 50, exact_slip: bool = True,
               *, prepared: PreparedStep | None = None, extra_rhs: NDArray | None = None,
               extra_free: NDArray | None = None,
               active_guess: NDArray | None = None,
               starts: LCPStarts | None = None) -> MechanicalStep:
    """One theta step with the friction solved exactly and mu at the end of the step.

    The box LCP (``sim.lcp``) with the thresholds at the predicted slip identifies the stuck
    and slipping sets; when the thresholds depend on the slip (slip weakening) an active-set
    Newton method then solves the step with F(delta1) exactly: on the slipping set S with signs
    s, ``What_SS v_S = r_S - h s F(delta0 + h |c + theta v_S|)`` by Newton (Jacobian
    ``What_SS + h^2 theta diag(s sign(v_theta) F')``), the stuck set carries
    ``P_T = (What v1 - r)_T`` and sets are updated until ``|P_T| <= h F_s`` and the slip signs
    are consistent (the set test is exact; a cycle raises ``StepFailure``).

    Parameters
    ----------
    op : StepOperator
    h, theta : step and theta (1 = implicit Euler, 1/2 = Siconos/trapezoidal)
    slip0, u0, v0, mode0 : start of the step (mode 0 stuck, +-1 slipping)
    force : (n,) applied force averaged over the step (f_theta, besides -K u - D v), or None
    law, strength : the friction law and A sigma'(p) per element: the thresholds at the end
        of the step are ``mu_static(delta1) strength`` (static) and ``mu(delta1) strength``
    impulse_guess : warm start for the impulse (e.g. previous step's P scaled to h)
    drift : (n,) the ``a`` of u1 = u0 + h (B v_theta + a) (observer injection), default 0
    exact_slip : solve F(delta1) exactly (active-set Newton); False takes the thresholds at
        the slip of the predictor LCP (one fixed-point pass on delta1, a continuous function
        of the pressure, which the joint plant-controller Newton needs)
    prepared : the ``PreparedStep`` of (op, h, theta, slip0, u0, v0, force, drift), reused
        across calls that differ only in the thresholds (then force and drift are ignored)
    extra_rhs, extra_free : a force impulse added to the prepared ``rhs`` and its free
        velocity ``W extra_rhs`` (the observer's output injection)
    active_guess : the LCP active set of a previous solution (-1 / 0 / +1; e.g. -modes)
    starts : the ``MechanicalStep.starts`` of an earlier evaluation of this step (other
        thresholds): each LCP starts from its own earlier solution (instead of
        ``impulse_guess`` and ``active_guess``)

    Raises
    ------
    StepFailure
        When the LCP or the active-set Newton method fails.
    """
    prep = prepared if prepared is not None else PreparedStep(op, h, theta, slip0, u0, v0,
                                                              force, drift)
    drift = prep.drift
    what, factors = prep.what, prep.factors
    c = prep.c
    rhs, free = prep.rhs, prep.free
    if extra_rhs is not None:
        rhs = rhs + extra_rhs
        free = free + extra_free
    vtiny = 64 * _EPS * (max_abs(free) + max_abs(v0))
    stuck0 = mode0 == 0
    mu_s, mu_k = prep.guess_coefficients(law)
    fs, fk = mu_s * strength, mu_k * strength
    kinetic_bound = h * fk
    bound = np.where(stuck0, h * fs, kinetic_bound)
    lam = None if impulse_guess is None else np.asarray(impulse_guess, dtype=float)
    active = active_guess
    if starts is not None:
        active, lam = starts.predictor
    solves = 0
    while True:
        res = _lcp(factors, free, bound, lam, active, rhs)
        solves += 1
        if not res.solved:
            raise StepFailure(f"friction LCP not solved (residual {res.residual:.2e})")
        lam, active = res.lam, res.active
        broke = (active != 0) & (np.abs(res.w) > vtiny) & (bound > kinetic_bound)
        if not broke.any():
            break
        bound = np.where(broke, kinetic_bound, bound)
    predictor = (active, lam)
    frozen_start = None if starts is None else starts.frozen
    v1 = res.w.copy()
    stuck = (active == 0) | (np.abs(v1) <= vtiny)
    v1[stuck] = 0.0
    slip1 = slip0 + h * np.abs(c + theta * v1)
    mu_k1 = np.asarray(law.mu(slip1), dtype=float)
    fs1, fk1 = _static(law, slip1, mu_k1) * strength, mu_k1 * strength
    scale = 1e-13 * ((fs1.max() if fs1.size else 0.0) + 1e-300)
    exact = True
    if max_abs(fs1 - fs) > scale or max_abs(fk1 - fk) > scale:
        solved = None
        if exact_slip:
            try:
                solved = _active_set_newton(_newton_blocks(what), rhs, h, theta, c, slip0,
                                            stuck0, v1, ~stuck,
                                            _thresholds(law, strength), vtiny, max_sets)
            except _SetCycle:
                solved = None
        if solved is not None:
            v1, lam, stuck, fs1 = solved
            fk1 = law.mu(slip0 + h * np.abs(c + theta * v1)) * strength
        else:
            # Degenerate sliding along the threshold (non-monotone weakening at large h), or
            # asked for: the LCP with the thresholds frozen at the predicted end-of-step slip.
            exact = False
            frozen = h * np.where(stuck0, fs1, fk1)
            if frozen_start is not None:
                active, lam = frozen_start
            res = _lcp(factors, free, frozen, lam, active, rhs)
            solves += 1
            if not res.solved:
                raise StepFailure("friction LCP not solved") from None
            lam, active = res.lam, res.active
            frozen_start = (active, lam)
            v1 = res.w.copy()
            stuck = (active == 0) | (np.abs(v1) <= vtiny)
            v1[stuck] = 0.0
    v_theta = c + theta * v1
    slip1 = slip0 + h * np.abs(v_theta)
    step_u = v_theta if op.coupling is None else op.coupling @ v_theta
    if drift is not None:
        step_u = step_u + drift
    sign1 = np.sign(v1)
    modes = np.where(stuck, 0, sign1).astype(np.int8)
    direction = np.where(stuck, np.where(lam > 0, -1.0, 1.0), sign1)
    return MechanicalStep(slip=slip1, u=u0 + h * step_u, v=v1, v_theta=v_theta, impulse=lam,
                          modes=modes, direction=direction, static=fs1, kinetic=fk1,
                          lcp_solves=solves, exact=exact,
                          starts=LCPStarts(predictor, frozen_start))


class _DenseBlocks:
    """What's principal blocks as arrays, for the active-set Newton method."""

    def __init__(self, what: NDArray) -> None:
        self.what = what
        self.block = what

    def free_velocity(self, rhs: NDArray) -> NDArray:
        return np.linalg.solve(self.what, rhs)

    def restrict(self, S: NDArray) -> None:
        self.block = self.what[np.ix_(S, S)]

    def times(self, v_s: NDArray) -> NDArray:
        return self.block @ v_s

    def newton_step(self, shift: NDArray, rhs: NDArray) -> NDArray:
        """(What_SS + diag(shift))^{-1} rhs."""
        try:
            return np.linalg.solve(self.block + np.diag(shift), rhs)
        except np.linalg.LinAlgError:
            raise StepFailure("slip-dependent friction: singular Newton matrix") from None

    def impulse(self, v1: NDArray, rhs: NDArray) -> NDArray:
        return self.what @ v1 - rhs


class _ProductBlocks:
    """What's principal blocks as operator products (``ProductStepOperator``): the Newton
    matrix by MINRES (symmetric, possibly indefinite under weakening) or GMRES, preconditioned
    by W's block (``sim.lcp_operator``)."""

    def __init__(self, products: ModalProducts) -> None:
        self.products = products

    def free_velocity(self, rhs: NDArray) -> NDArray:
        return self.products @ rhs

    def restrict(self, S: NDArray) -> None:
        self._what_ss = self.products.restricted_times(S, True)
        self._w_ss = self.products.restricted_times(S, False)

    def times(self, v_s: NDArray) -> NDArray:
        return self._what_ss(v_s)

    def newton_step(self, shift: NDArray, rhs: NDArray) -> NDArray:
        try:
            dv = krylov_solve(lambda x: self._what_ss(x) + shift * x, rhs,
                                 preconditioner=self._w_ss,
                                 kind="minres" if self.products.symmetric else "gmres").x
        except KrylovFailure as exc:
            raise StepFailure(f"slip-dependent friction: {exc}") from None
        return dv

    def impulse(self, v1: NDArray, rhs: NDArray) -> NDArray:
        return self.products.inverse_times(v1) - rhs


def _newton_blocks(what: NDArray | ModalProducts) -> _DenseBlocks | _ProductBlocks:
    return _ProductBlocks(what) if isinstance(what, ModalProducts) else _DenseBlocks(what)


def _active_set_newton(blocks: _DenseBlocks | _ProductBlocks, rhs: NDArray, h: float,
                       theta: float, c: NDArray,
                       slip0: NDArray, stuck0: NDArray, v1: NDArray, slipping: NDArray,
                       thresholds: Thresholds, vtiny: float, max_sets: int,
                       force_rtol: float = 1e-7) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Solve the step with slip-dependent thresholds exactly (see ``theta_step``)."""
    v1 = v1.copy()
    sign = np.where(slipping, np.sign(v1), 0.0)
    vzero = 1e-11 * (np.max(np.abs(blocks.free_velocity(rhs)), initial=0.0) + vtiny)
    seen: set[bytes] = set()
    for _ in range(max_sets):
        key = sign.astype(np.int8).tobytes()
        if key in seen:
            raise _SetCycle("slip-dependent friction: the stick/slip set cycles")
        seen.add(key)
        S = np.flatnonzero(sign != 0)
        if S.size:
            blocks.restrict(S)
            s = sign[S]
            v_s = v1[S]
            v_s = np.where(v_s * s > 0, v_s, s * vtiny)
            for _ in range(50):
                v1[:] = 0.0
                v1[S] = v_s
                v_theta = c + theta * v1
                slip_trial = slip0 + h * np.abs(v_theta)
                slip_trial[S] = np.maximum(slip0[S] + h * s * v_theta[S], slip0[S])
                _, fk, dfk = thresholds(slip_trial)
                g = blocks.times(v_s) - rhs[S] + h * s * fk[S]
                dv = blocks.newton_step(h * h * theta * dfk[S], -g)
                v_s = v_s + dv
                if np.max(np.abs(dv)) <= 1e-12 * np.max(np.abs(v_s)) + vtiny:
                    break
            else:
                raise _SetCycle("slip-dependent friction: Newton did not converge")
        v1[:] = 0.0
        v1[S] = v_s if S.size else v1[S]
        v_theta = c + theta * v1
        fs, fk, _ = thresholds(slip0 + h * np.abs(v_theta))
        lam = blocks.impulse(v1, rhs)
        if S.size:
            lam[S] = -h * sign[S] * fk[S]
        stuck = sign == 0
        limit = h * np.where(stuck0, fs, fk)
        wrong = ~stuck & (v1 * sign < -vzero)
        breaks = stuck & (np.abs(lam) > limit * (1.0 + force_rtol))
        if not wrong.any() and not breaks.any():
            # velocities below the resolution vzero count as stuck (force at the threshold)
            stuck = stuck | (np.abs(v1) <= vzero)
            v1[stuck] = 0.0
            return v1, lam, stuck, fs
        sign = np.where(wrong, 0.0, sign)
        sign = np.where(breaks, -np.sign(lam), sign)
    raise StepFailure("slip-dependent friction: no consistent stick/slip set")
