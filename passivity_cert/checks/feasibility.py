"""Physical feasibility of the pressures the actuated law needs, before any simulation.

The law of Theorem 3 drives the fault towards ``C_t (r3 - x3) = 0`` (eq. Ct): each well's
elements slide on average with the reference r(t) of eq. (ref).  Slowly enough for inertia and
viscosity to vanish (r3 ~ 1e-8 m/s), the closed loop follows the quasi-static equilibrium

    K^or x + mu(delta_0 + x) A (sigma' - C_p p) = F_s*,     C_t x = r 1_q,

with x = x1 = x2 (the elements sliding from the origin, Assumption A1) and p the fault
pressure: n + q equations for the n slips and q pressures.  Along that path the well
pressure is ``p_inf = p + C_h^{-1} dp/dt`` (eq. pinfnom at p = p_bar), ``dp/dt = (dp/dr) r3``.

:func:`check_pressure_feasibility` (``pressure_feasibility``) proves, by a validated
continuation (:mod:`passivity_cert.checks.feasibility_enclosure`), that the branch of this
equilibrium the loop starts on (x = 0, p = 0 at r = 0) reaches d_max, and that along all of
it every element's effective normal stress ``sigma' - C_p p`` is at least
``actuation.effective_stress_margin`` (the fault stays closed and its friction positive, the
premise of eq. Coulomb and of A4) and every well pressure lies within
``actuation.well_pressure_min``/``max``.  The floating-point Newton machinery below guides
the enclosure (roots at the segments' midpoints) and gives the earlier grid prediction
(:func:`quasi_static_path`); the controlled experiments monitor the same quantities on the
simulated trajectory (``experiments.monitors``).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
from numpy.typing import NDArray

from passivity_cert.checks.feasibility_enclosure import (
    MAX_BISECTIONS,
    PathEnclosure,
    SegmentBounds,
    enclose_path,
)
from passivity_cert.checks.feasibility_equilibrium import EquilibriumData, equilibrium_data
from passivity_cert.checks.feasibility_mirror import (
    MIRROR_SIZE,
    AntisymmetricTest,
    MirrorHalves,
    mirror_halves,
)
from passivity_cert.checks.per_well_reference import per_well_check
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.results import Check, Margin, Status
from passivity_cert.verify.enclosure import lower, upper

if TYPE_CHECKING:
    from passivity_cert.box.keys import BoxModel

__all__ = ["CHECK_ID", "QuasiStaticPath", "check_pressure_feasibility",
           "check_pressure_feasibility_box", "path_check", "prove_path", "quasi_static_path",
           "reference_path"]

CHECK_ID = "pressure_feasibility"
# Points of the continuation in s = t / t_op (uniform); refined where Newton needs it.
PATH_POINTS = 201
# Relative residual at which a Newton solve of the equilibrium counts as converged.
NEWTON_TOL = 1e-12
# Above this many unknowns (n + q) Newton keeps its LU factors as GMRES preconditioner while
# GMRES converges with them (below, a fresh factorisation is cheaper).
CHORD_SIZE = 300
# GMRES: relative preconditioned residual of a Newton direction, most steps before fresh LU
# factors instead.  1e-11 is not enough: near a fold two roots lie close together and the
# continuation from the previous root lands on the other one (n = 2500, path point 43); at
# 1e-13 the path is the one fresh factorisations give at every step, to 1e-11.
KRYLOV_TOL = 1e-13
KRYLOV_ITERATIONS = 20


def reference_path(params: ParameterSet, s: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(t, r, r3) of eq. (ref) at s = t / t_op (s in [0, 1])."""
    s = np.asarray(s, dtype=float)
    r = params.d_max * s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    r3 = params.d_max / params.t_op * 30.0 * s**2 * (1.0 - s) ** 2
    return s * params.t_op, r, r3


@dataclass(frozen=True)
class QuasiStaticPath:
    """The quasi-static equilibrium along r(t) (module docstring), one row per point.

    ``converged`` is False when Newton failed at some point (``message`` says where); the rows
    up to that point are valid.
    """

    time: NDArray[np.float64]
    reference: NDArray[np.float64]
    slip: NDArray[np.float64] = field(repr=False)
    pressure: NDArray[np.float64] = field(repr=False)
    well_pressure: NDArray[np.float64] = field(repr=False)
    effective_stress: NDArray[np.float64] = field(repr=False)
    converged: bool
    message: str


@dataclass(frozen=True)
class _Equilibrium:
    """The equilibrium's fixed data: parameters, ``C_t``, the residual's scale per row, and
    whether ``K^or`` is exactly symmetric (its products then read one triangle, BLAS
    ``dsymv``: half the memory traffic of a general product, the cost of every GMRES step
    and residual at n = 2500)."""

    params: ParameterSet
    ct: NDArray[np.float64]
    scale: NDArray[np.float64]
    symmetric: bool

    def stiffness(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """``K^or x``."""
        K = self.params.stiffness
        if self.symmetric:
            # the transpose of a C-ordered K is Fortran-ordered, no copy; K = K^T
            return scipy.linalg.blas.dsymv(1.0, K.T, x, lower=0)
        return K @ x


def _residual(eq: _Equilibrium, z: NDArray[np.float64], r: float, jacobian: bool = True
              ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Residual and (unless ``jacobian`` is False) Jacobian of the equilibrium in z = (x, p)."""
    params, ct = eq.params, eq.ct
    n = params.n
    cp = params.relation_matrix
    res = np.concatenate([eq.stiffness(z[:n]) + _mu_area(params, z) * _stress(params, z)
                          - params.equilibrium_friction, ct @ z[:n] - r])
    if not jacobian:
        return res, None
    jac = np.zeros((n + params.q, n + params.q))
    jac[:n, :n] = params.stiffness
    jac[np.arange(n), np.arange(n)] += _slope(params, z)
    jac[:n, n:] = -_mu_area(params, z)[:, None] * cp
    jac[n:, :n] = ct
    return res, jac


def _mu_area(params: ParameterSet, z: NDArray[np.float64]) -> NDArray[np.float64]:
    return params.friction.mu(params.initial_slip + z[:params.n]) * params.area


def _stress(params: ParameterSet, z: NDArray[np.float64]) -> NDArray[np.float64]:
    return params.normal_stress - params.relation_matrix @ z[params.n:]


def _slope(params: ParameterSet, z: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Jacobian's diagonal correction mu'(slip) A sigma' per element."""
    n = params.n
    return params.friction.slope(params.initial_slip + z[:n]) * params.area * _stress(params, z)


def _factor(jac: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int32]] | None:
    """LU factors of a Jacobian, None when singular."""
    lu = scipy.linalg.lu_factor(jac, overwrite_a=True, check_finite=False)
    return None if not np.all(np.isfinite(lu[0])) or np.any(np.diag(lu[0]) == 0) else lu


def _direction(eq: _Equilibrium, z: NDArray[np.float64], r: float, rhs: NDArray[np.float64],
               lu: Any) -> tuple[NDArray[np.float64] | None, Any, bool]:
    """``J(z)^-1 rhs``, the LU factors used (None when J(z) is singular) and whether they are
    fresh (of J(z) itself).

    ``lu``: the LU factors of an earlier Jacobian, or any approximate inverse as a function
    ``v -> ~J^-1 v`` (the validated continuation's preconditioner Y).  Above ``CHORD_SIZE``
    unknowns with such an ``lu``: GMRES on
    ``J(z)`` (products in O(n^2), J never formed) preconditioned by them, to a relative
    residual ``KRYLOV_TOL`` within ``KRYLOV_ITERATIONS`` steps (Newton directions; tangents
    are always solved fresh, :func:`_tangent`); otherwise (or when GMRES does not get there)
    fresh LU factors of J(z), an (n + q)^3 factorisation.  The tolerance is on the
    preconditioned residual ``|lu^-1 (rhs - J d)| / |lu^-1 rhs|`` (left preconditioning),
    i.e. on the direction itself: the rows of J differ in scale by some 20 orders of
    magnitude (forces in Pa against slips in m), so the plain residual of even a direct
    solve says little.
    """
    params, ct = eq.params, eq.ct
    n = params.n
    if lu is not None and z.size > CHORD_SIZE:
        slope, mu_a, cp = _slope(params, z), _mu_area(params, z), params.relation_matrix
        size = z.size

        def product(v: NDArray[np.float64]) -> NDArray[np.float64]:
            x, p = v[:n], v[n:]
            return np.concatenate([eq.stiffness(x) + slope * x - mu_a * (cp @ p), ct @ x])

        jac = scipy.sparse.linalg.LinearOperator((size, size), matvec=product, dtype=float)
        solve = lu if callable(lu) else functools.partial(scipy.linalg.lu_solve, lu,
                                                          check_finite=False)
        pre = scipy.sparse.linalg.LinearOperator((size, size), matvec=solve, dtype=float)
        # scipy reports |lu^-1 (rhs - J d)| / |rhs| (the preconditioned residual over the
        # unpreconditioned right-hand side: units of z over units of the residual); the test
        # is on |lu^-1 (rhs - J d)| / |lu^-1 rhs|, the one its own inner iteration stops at
        history: list[float] = []
        step, _ = scipy.sparse.linalg.gmres(jac, rhs, rtol=KRYLOV_TOL, atol=0.0, M=pre,
                                            restart=KRYLOV_ITERATIONS, maxiter=1,
                                            callback=history.append, callback_type="pr_norm")
        reference = float(np.linalg.norm(pre.matvec(rhs))) / float(np.linalg.norm(rhs))
        if (history and history[-1] <= KRYLOV_TOL * reference
                and np.all(np.isfinite(step))):
            return step, lu, False
    lu = _factor(_residual(eq, z, r)[1])
    if lu is None:
        return None, None, True
    return scipy.linalg.lu_solve(lu, rhs, check_finite=False), lu, True


def _tangent(eq: _Equilibrium, z: NDArray[np.float64], r: float
             ) -> tuple[NDArray[np.float64] | None, Any]:
    """``-dz/dr = J(z)^-1 (0, -1)`` at a root and the fresh LU factors of J(z) (None, None when
    singular).

    Always a fresh factorisation: dp/dr gives the well pressures (``p + C_h^-1 dp/dt``), and
    near a fold, where J is nearly singular, a Krylov solve leaves its residual amplified by
    the conditioning (on an 18 x 18 fault the well pressures off by 1e-5 relative at a
    preconditioned residual of 1e-11, 4e-9 at 1e-14, against 1e-13 with fresh factors).  The
    factors then precondition the continuation from this root.
    """
    rhs = np.concatenate([np.zeros(eq.params.n), -np.ones(eq.params.q)])
    tangent, lu, _ = _direction(eq, z, r, rhs, None)
    return tangent, lu


def _solve(eq: _Equilibrium, z: NDArray[np.float64], r: float, lu: Any = None
           ) -> tuple[NDArray[np.float64] | None, Any]:
    """Damped Newton on the equilibrium at r from z, each direction by :func:`_direction`
    (the LU factors ``lu`` of an earlier Jacobian reused as GMRES preconditioner while it
    converges: an (n + q)^3 factorisation is the cost at n = 2500; a step whose line search
    fails is retried with fresh factors); backtracking keeps the iteration in the basin of
    the root nearest z.  Returns (solution or None, the factors)."""
    scale = eq.scale
    res, _ = _residual(eq, z, r, jacobian=False)
    size = float(np.max(np.abs(res) / scale))
    for _ in range(80):
        if size <= NEWTON_TOL:
            return z, lu
        dz, lu, fresh = _direction(eq, z, r, res, lu)
        if dz is None:
            return None, None
        step, accepted = 1.0, None
        for _ in range(30):
            trial = z - step * dz
            res_t, _ = _residual(eq, trial, r, jacobian=False)
            size_t = float(np.max(np.abs(res_t) / scale))
            if size_t < (1.0 - 1e-4 * step) * size:
                accepted = (trial, res_t, size_t)
                break
            step *= 0.5
        if accepted is None:
            if fresh:
                return None, lu
            lu = None                      # retry the step with fresh factors of J(z)
            continue
        z, res, size = accepted
    return (z if size <= 1e3 * NEWTON_TOL else None), lu


def _march(eq: _Equilibrium, z: NDArray[np.float64], dz: NDArray[np.float64], r0: float,
           r1: float, lu: Any = None, max_halvings: int = 6
           ) -> tuple[NDArray[np.float64] | None, Any]:
    """Continuation from the root z at r0 to r1 in 2^k equal sub-steps (tangent predictor),
    k = 0..max_halvings, when a solve from the uniform-slip guess fails (near a fold of the
    weakening equilibrium)."""
    for k in range(max_halvings + 1):
        zk, dzk = z, dz
        step = (r1 - r0) / 2**k
        subs = np.linspace(r0, r1, 2**k + 1)[1:]
        for j, r_sub in enumerate(subs):
            zk, lu = _solve(eq, zk + dzk * step, float(r_sub), lu)
            if zk is None or j + 1 == subs.size:
                break
            tangent, lu = _tangent(eq, zk, float(r_sub))
            if tangent is None:
                zk = None
                break
            dzk = -tangent
        if zk is not None:
            return zk, lu
    return None, None


def _uniform_guess(params: ParameterSet, ct: NDArray[np.float64], r: float
                   ) -> NDArray[np.float64]:
    """x = r 1 and the well pressures that would let every element slide there on average:
    p = C_t (sigma' - sigma_req), sigma_req,i = (F_s* - r K^or 1)_i / (mu_i(delta_0 + r) A_i)."""
    mu_a = params.friction.mu(params.initial_slip + r) * params.area
    needed = (params.equilibrium_friction - r * params.stiffness.sum(axis=1)) / mu_a
    return np.concatenate([np.full(params.n, r), ct @ (params.normal_stress - needed)])


def _equilibrium(params: ParameterSet) -> _Equilibrium:
    """The equilibrium's fixed data of a parameter set (floating point)."""
    if getattr(params, "well_weights", None) is not None:
        raise ValueError("the equilibrium here is C_t x = r 1_q: a set with per-well references "
                         "goes through per_well_reference.per_well_set")
    cp = params.relation_matrix
    ct = np.linalg.solve(cp.T @ cp, cp.T)
    scale = np.concatenate([np.full(params.n, max(float(np.max(np.abs(
        params.equilibrium_friction))), 1.0)), np.full(params.q, max(abs(params.d_max), 1e-300))])
    K = np.asarray(params.stiffness, dtype=float)
    return _Equilibrium(params, ct, scale, symmetric=bool(K.flags.c_contiguous
                                                          and np.array_equal(K, K.T)))


def quasi_static_path(params: ParameterSet, points: int = PATH_POINTS) -> QuasiStaticPath:
    """The quasi-static equilibrium at ``points`` values of s = t/t_op in [0, 1].

    Each point is solved by damped Newton from the uniform-slip guess (:func:`_uniform_guess`):
    the root nearest uniform slip, the branch the controlled runs follow (a continuation from
    r = 0 can cross to another branch: with slip weakening the equilibrium is not unique);
    from the previous point when that fails.  dp/dr comes from the Jacobian (implicit
    function theorem).  With slip weakening the equilibrium is not unique and some elements
    may slide backward in it at small r (they would stick instead); the pressures are what
    the check needs.  Past a fold of that all-sliding equilibrium (some element would have
    to stick, which the model does not represent) the path ends and the check fails as not
    predictable.

    This is the floating-point prediction of the earlier grid check (kept for the comparison
    in ``benchmarks/bench_feasibility.py`` and as the roots' reference in tests); the check
    itself proves the branch from r = 0 (:func:`check_pressure_feasibility`).
    """
    n, q = params.n, params.q
    cp = params.relation_matrix
    eq = _equilibrium(params)
    ct = eq.ct
    s_grid = np.linspace(0.0, 1.0, points)
    t, r, r3 = reference_path(params, s_grid)
    rows_z: list[NDArray[np.float64]] = []
    rows_dz: list[NDArray[np.float64]] = []
    message = ""
    previous = np.zeros(n + q)
    # Two sets of LU factors kept as GMRES preconditioners (above CHORD_SIZE unknowns): those
    # of the solves from the uniform-slip guess and those along the path of roots (tangents,
    # continuation), which moves slowly; one set for both would be refactorised at nearly
    # every switch between the two.
    lu_guess = lu_path = None
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(points):
            sol, lu_guess = _solve(eq, _uniform_guess(params, ct, float(r[k])), float(r[k]),
                                   lu_guess)
            if sol is None and k:
                sol, lu_path = _march(eq, previous, rows_dz[-1], float(r[k - 1]), float(r[k]),
                                      lu_path)
            if sol is None:
                message = f"no equilibrium found at r = {r[k]:.6g} m (s = {s_grid[k]:.4g})"
                break
            tangent, lu_path = _tangent(eq, sol, float(r[k]))
            if tangent is None:
                message = f"singular equilibrium at r = {r[k]:.6g} m (s = {s_grid[k]:.4g})"
                break
            dz = -tangent
            rows_z.append(sol)
            rows_dz.append(dz)
            previous = sol
    m = len(rows_z)
    zs = np.array(rows_z).reshape(m, n + q)
    dzs = np.array(rows_dz).reshape(m, n + q)
    pressure = zs[:, n:]
    dp_dt = dzs[:, n:] * r3[:m, None]
    well = pressure + np.linalg.solve(params.diffusion, dp_dt.T).T
    stress = params.normal_stress[None, :] - pressure @ cp.T
    return QuasiStaticPath(time=t[:m], reference=r[:m], slip=zs[:, :n], pressure=pressure,
                           well_pressure=well, effective_stress=stress,
                           converged=not message, message=message)


Guide = Callable[[NDArray[np.float64], float, float, Any], NDArray[np.float64] | None]


def _guides(params: ParameterSet) -> Guide:
    """Floating-point roots along the branch: continuation (tangent predictor, damped Newton,
    halved steps near a fold, :func:`_march`) from a root at s_from to s_to.

    ``precondition`` (v -> ~J^-1 v, or None) preconditions the GMRES solves of the tangent
    and of Newton's directions above ``CHORD_SIZE`` unknowns (fresh LU factors when GMRES does
    not converge with it); the roots are only guides, the enclosure proves what it uses."""
    eq = _equilibrium(params)
    rhs = np.concatenate([np.zeros(params.n), -np.ones(params.q)])

    def guide(z: NDArray[np.float64], s_from: float, s_to: float, precondition: Any = None
              ) -> NDArray[np.float64] | None:
        _, (r0, r1), _ = reference_path(params, np.array([s_from, s_to]))
        with np.errstate(over="ignore", invalid="ignore"):
            tangent, lu, _ = _direction(eq, z, float(r0), rhs, precondition)
            if tangent is None:
                return None
            return _march(eq, z, -tangent, float(r0), float(r1), lu)[0]

    return guide


def _conditions(data: EquilibriumData, *, proved: bool
                ) -> Callable[[SegmentBounds], dict[str, Any] | None]:
    """The check's conditions on a segment's bounds: with ``proved`` the first one broken for
    every r of the segment (a proved violation), otherwise the first one not proved."""

    def first(b: SegmentBounds) -> dict[str, Any] | None:
        stress = b.stress_hi if proved else b.stress_lo
        # not proved: any bound that is not >= the margin, a NaN bound included
        bad = np.flatnonzero(stress < data.margin if proved else ~(stress >= data.margin))
        if bad.size:
            i = int(bad[0])
            return {"condition": "effective stress below the margin", "element": i,
                    "effective_stress_Pa": float(stress[i]),
                    "effective_stress_enclosure_Pa": [float(b.stress_lo[i]),
                                                      float(b.stress_hi[i])]}
        for bound, sign, name in ((data.well_min, -1.0, "below its minimum"),
                                  (data.well_max, 1.0, "above its maximum")):
            if bound is None:
                continue
            # proved: the whole enclosure beyond the bound; else: some of it
            near, far = (b.well_lo, b.well_hi) if sign > 0 else (b.well_hi, b.well_lo)
            value = near if proved else far
            excess = sign * (value - bound)
            bad = np.flatnonzero(excess > 0 if proved else ~(excess <= 0))
            if bad.size:
                j = int(bad[0])
                return {"condition": f"well pressure {name}", "well": j,
                        "well_pressure_Pa": float(value[j]), "bound_Pa": float(bound[j]),
                        "well_pressure_enclosure_Pa": [float(b.well_lo[j]),
                                                       float(b.well_hi[j])]}
        return None

    return first


def prove_path(data: EquilibriumData, points: int = PATH_POINTS,
               halves: MirrorHalves | None = None) -> PathEnclosure:
    """The validated continuation of the check (module docstring of
    :mod:`passivity_cert.checks.feasibility_enclosure`) over ``points - 1`` segments of s;
    with ``halves`` on the symmetric half of a mirror-symmetric set, the antisymmetric half's
    Jacobian proved nonsingular on every tube (:mod:`passivity_cert.checks.feasibility_mirror`).
    """
    lift, extra = (None, None) if halves is None else (halves.lift, AntisymmetricTest(halves))
    conditions = _conditions(data, proved=True), _conditions(data, proved=False)
    data = data if halves is None else halves.symmetric
    n, q = data.n, data.q
    start = np.zeros(n + q)
    guide = _guides(data.guide)
    if not data.starts_at_rest:        # a static drop: the sliding root at r = 0 nearest rest
        eq = _equilibrium(data.guide)
        with np.errstate(over="ignore", invalid="ignore"):
            root, _ = _solve(eq, start, 0.0)
        if root is None:
            return PathEnclosure((), {"status": "not proved", "condition": "path not enclosed",
                                      "what": "no sliding equilibrium at r = 0",
                                      "s_interval": [0.0, 0.0], "r_interval_m": [0.0, 0.0]},
                                 0)
        start = root
    return enclose_path(data, np.linspace(0.0, 1.0, points), guide, *conditions, start,
                        lift, extra)


def check_pressure_feasibility(params: ParameterSet, points: int = PATH_POINTS,
                               dense_limit: int | None = None) -> Check:
    """pressure_feasibility: the quasi-static pressures along r(t) are physically possible.

    Proved by validated continuation (module docstring): pass only when the whole branch
    from the loop's start is enclosed up to d_max and the bounds hold on the exact side.
    Margin: a proved lower bound of the smallest effective stress over the path minus the
    required margin (Pa), relative to the largest sigma'.  Witness on failure: the segment
    (reference slip interval, day) and the element or well that breaks a condition for every
    r of it (``status = "violated"``), or what could not be proved there (``"not proved"``).

    From ``MIRROR_SIZE`` elements a mirror-symmetric set is proved on its halves
    (:mod:`passivity_cert.checks.feasibility_mirror`); above ``dense_limit`` elements (None:
    no limit) a set without that symmetry gets "not available" (the whole Jacobian's
    (n + q)^3 inverses are out of reach there).
    """
    if params.well_weights is not None:
        return per_well_check(params, partial(check_pressure_feasibility, points=points,
                                              dense_limit=dense_limit))
    large = dense_limit is not None and params.n > dense_limit
    halves = mirror_halves(params) if params.n >= MIRROR_SIZE or large else None
    if isinstance(halves, str):
        if large:
            return Check.not_available(
                CHECK_ID, params.n,
                f"the validated continuation works on the whole (n + q) x (n + q) Jacobian, "
                f"one (n + q)^3 inverse per preconditioner, up to n = {dense_limit} "
                f"(certify.FEASIBILITY_LIMIT); above it only on the two halves of a "
                f"mirror-symmetric set, and this one has none: {halves}")
        halves = None
    return path_check(equilibrium_data(params), points, halves=halves)


def check_pressure_feasibility_box(model: BoxModel) -> Check:
    """pressure_feasibility over every set of a parameter box (``check --box``).

    The same enclosure with the box's keys as balls (law parameters, delta_0, the uniform
    scaling of sigma', d_max, t_op; the largest required margin), the floating-point roots
    at the box's centre guiding the boxes (:mod:`passivity_cert.box.certify` calls it).
    """
    ref = model.reference
    if ref.well_weights is not None:
        return Check(id=CHECK_ID, status=Status.FAIL, margin=Margin(-math.inf, -math.inf, "Pa"),
                     method="not available",
                     detail="pressure_feasibility over a box does not take per-well references "
                            "(reference.well_weights) yet: check the set without --box",
                     witness={"not_available": "reference.well_weights with --box"})
    balls = {a.key: a.ball() for a in model.box.axes}
    margin = model.box.axis("actuation.effective_stress_margin").hi \
        if "actuation.effective_stress_margin" in model.box.keys else None
    data = equilibrium_data(ref, guide=model.at(model.box.centre()), balls=balls,
                            stress_scale=model.stress, margin=margin)
    return path_check(data, PATH_POINTS, over=model.box.label())


def path_check(data: EquilibriumData, points: int, over: str | None = None,
               halves: MirrorHalves | None = None) -> Check:
    """The check's verdict from :func:`prove_path` (``over``: the box, for the texts;
    ``halves``: prove it on the mirror halves)."""
    start = time.perf_counter()
    path = prove_path(data, points, halves)
    elapsed = time.perf_counter() - start
    where = "" if over is None else f" for every set of the box {over}"
    method = (f"validated continuation of the quasi-static equilibrium along r(t){where} "
              f"(K^or x + mu A (sigma' - C_p p) = F_s*, C_t x = r): Krawczyk test with the "
              f"Jacobian enclosed over each box and r as an interval on {points - 1} segments "
              f"of t/t_op ({path.bisections} bisections, at most {MAX_BISECTIONS} levels), "
              f"the branch through the loop's start "
              + ("x = 0, p = 0" if data.starts_at_rest else
                 "(a static drop: the sliding root at r = 0 nearest x = 0, p = 0)")
              + "; stresses and p_inf = p + C_h^-1 (dp/dr) r3 bounded on every segment"
              + ("" if halves is None else
                 f"; on the symmetric half of the along-strike mirror ({halves.symmetric.n} + "
                 f"{halves.symmetric.q} unknowns), the antisymmetric half's Jacobian proved "
                 f"nonsingular on every segment"))
    segs = path.segments
    scale = max(upper(abs(v)) for v in data.stress) or 1.0
    values: dict[str, Any] = {"segments": len(segs), "bisections": path.bisections,
                              "proved": path.complete, "time_s": elapsed,
                              "required_margin_Pa": data.margin}
    if segs:
        stress = np.array([b.stress_lo for b in segs])
        k_w, i_w = np.unravel_index(int(np.argmin(stress)), stress.shape)
        worst = float(stress[k_w, i_w])
        values.update({
            "min_effective_stress_Pa": worst, "at_element": int(i_w),
            "at_reference_slip_m": [segs[k_w].r_lo, segs[k_w].r_hi],
            "well_pressure_range_Pa": [np.min([b.well_lo for b in segs], axis=0),
                                       np.max([b.well_hi for b in segs], axis=0)],
            "min_slip_m": float(np.min([b.slip_lo for b in segs])),
            "path_to_reference_slip_m": segs[-1].r_hi})
        margin = Margin(worst - data.margin, (worst - data.margin) / scale, "Pa")
    else:
        worst, i_w, k_w = math.nan, -1, 0
        margin = Margin(-math.inf, -math.inf, "Pa")
    if path.complete:
        return Check(id=CHECK_ID, status=Status.PASS, margin=margin, method=method,
                     values=values,
                     detail=(f"proved along r(t) up to d_max{where}: every element keeps an "
                             f"effective stress >= {worst:.4g} Pa (margin {data.margin:g} Pa, "
                             f"element {i_w} at r in [{segs[k_w].r_lo:.3g}, "
                             f"{segs[k_w].r_hi:.3g}] m)"
                             + ("" if data.well_min is None and data.well_max is None else
                                ", and every well stays within its bounds on that path (the "
                                "feed-forward C_h^-1 dp_bar/dt of eq. pinfnom at a dynamic "
                                "onset of slip is not bounded: docs/paper_notes.md #32)")))
    failure = dict(path.failure or {})
    r_lo, r_hi = failure["r_interval_m"]
    t_op = lower(data.t_op)
    failure["reference_slip_m"] = r_lo
    failure["time_days"] = float(failure["s_interval"][0] * t_op / 86400.0)
    if failure["status"] == "violated":
        if not margin.absolute < 0:
            margin = Margin(-math.inf, -math.inf, "Pa")
        text = _violation_text(failure)
        detail = (f"for every r in [{r_lo:.4g}, {r_hi:.4g}] m (day "
                  f"{failure['time_days']:.4g}){where} {text}; the pressures the law needs to "
                  f"follow r(t) are not physically possible")
    else:
        margin = Margin(-math.inf, -math.inf, "Pa")
        detail = (f"not proved: the equilibrium path from the start is enclosed up to r = "
                  f"{r_lo:.4g} m (day {failure['time_days']:.4g}){where}; on r in "
                  f"[{r_lo:.4g}, {r_hi:.4g}] m {failure['what']}")
    return Check(id=CHECK_ID, status=Status.FAIL, margin=margin, method=method, detail=detail,
                 witness=failure, values=values)


def _violation_text(failure: dict[str, Any]) -> str:
    if "element" in failure:
        return (f"element {failure['element']}'s effective stress is at most "
                f"{failure['effective_stress_Pa']:.4g} Pa (below the margin)")
    return (f"well {failure['well']} needs {failure['well_pressure_Pa']:.4g} Pa or beyond, "
            f"{failure['condition'].removeprefix('well pressure ')} {failure['bound_Pa']:.4g} Pa")
