"""``pressure_feasibility`` on a mirror-symmetric fault: the validated continuation on halves.

When the equilibrium of :mod:`passivity_cert.checks.feasibility` commutes with the along-strike
mirror (element i -> P i, :func:`passivity_cert.model.mirror.mirror_partner`, and well k ->
P_w k): K^or, the law's parameters, delta_0, A and sigma' unchanged by P, and
``C_p[P i, P_w k] = C_p[i, k]`` (so C_t and the residual commute too) and C_h unchanged by P_w,
all checked bit for bit, then with R the representatives (i < P i), R_w those of the wells, and
every matrix X that commutes with the mirror split into ``X_rr = X[R, R]``, ``X_rp = X[R, PR]``:

* a symmetric z (x[PR] = x[R], p[P_w R_w] = p[R_w]) is a root iff its representatives solve the
  **symmetric half** of the equilibrium, the same equations with K_S = K_rr + K_rp,
  C_p,S = C_p[R, R_w] + C_p[R, P_w R_w] and C_t,S the left inverse of C_p,S (it is the
  restriction of C_t; eq. Ct), n/2 + q/2 unknowns;
* at a symmetric z the Jacobian is, in the orthogonal basis of symmetric and antisymmetric
  vectors, block diagonal: J_S (the symmetric half's Jacobian) and
  J_A = [[K_A + diag(d), -diag(mu A) C_p,A], [C_t,A, 0]] with K_A = K_rr - K_rp,
  C_p,A = C_p[R, R_w] - C_p[R, P_w R_w], C_t,A its left inverse, d and mu A those of the
  representatives (exact in real arithmetic).

:func:`~passivity_cert.checks.feasibility_enclosure.enclose_path` on the symmetric half proves
a continuous curve of symmetric roots from the loop's start, each segment's root unique among
the symmetric points of its box, and :class:`AntisymmetricTest` proves on every tube that
every matrix of the interval J_A over the tube's box is nonsingular (a w > 0 with
|I - Y_A J_A| w < w, Y_A an approximate inverse reused while it proves).  Then the full
Jacobian is nonsingular at every root of the curve, and by the implicit function theorem the
curve is the branch the loop starts on: a continuous branch of roots through z = 0 that left
it would do so at a root of the curve, where the roots form a single curve nearby.  Along it
dz/dr = J^-1 (0, 1_q) is symmetric, J_S^-1 (0, 1_(q/2)), so the stresses and well pressures
of the representatives are those of their partners (:meth:`MirrorHalves.lift`).

K_S and K_A are the float sums K_rr +- K_rp: the exact halves lie within ``2u |K_S|``
(``EquilibriumData.stiffness_rel_rad``, one rounding each, u the unit roundoff); C_p,S,
C_p,A and C_h's half are required exact (checked with TwoSum; on a layout where every element
feeds one well at most they are).  Cost: two dense halves of (n + q)/2 instead of one of
n + q, an inverse and product per preconditioner 1/8 of the flops, 1/4 of the memory.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from passivity_cert.checks.feasibility_enclosure import SegmentBounds, Tube, floors
from passivity_cert.checks.feasibility_equilibrium import (
    EquilibriumData,
    equilibrium_data,
    float_jacobian,
    interval_jacobian,
    left_inverse,
)
from passivity_cert.checks.feasibility_linear import (
    IterationMatrix,
    Preconditioner,
    PreconditionerSource,
    absolute,
)
from passivity_cert.model.friction import FrictionLaw
from passivity_cert.model.mirror import mirror_partner
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.verify.rigorous import UNIT_ROUNDOFF, inflate

__all__ = ["MIRROR_SIZE", "AntisymmetricTest", "EquilibriumModel", "MirrorHalves",
           "mirror_halves"]

Vector = NDArray[np.float64]
Index = NDArray[np.intp]
MIRROR_SIZE = 1000
"""Elements from which ``pressure_feasibility`` runs on the mirror halves when the set is
mirror symmetric (below, on the whole Jacobian, as before)."""
# Rounds of the search for w with |I - Y_A J_A| w < w (w_(k+1) = |M| w_k + floor, the Neumann
# series of |M| applied to the floor: it converges to such a w whenever rho(|M|) < 1).
NEUMANN_ROUNDS = 30
# |K_rr +- K_rp - fl(K_rr +- K_rp)| <= u / (1 - u) |fl(.)| <= 2u |fl(.)| (one rounding)
HALF_ROUNDING = 2.0 * UNIT_ROUNDOFF


@dataclass(frozen=True)
class EquilibriumModel:
    """The floating-point data of the equilibrium a ParameterSet gives the feasibility check
    (:func:`~passivity_cert.checks.feasibility_equilibrium.equilibrium_data`, the guides), here
    of the symmetric half (n/2 elements, q/2 wells)."""

    stiffness: Vector
    friction: FrictionLaw
    area: Vector
    normal_stress: Vector
    initial_slip: Vector
    relation_matrix: Vector
    diffusion: Vector
    equilibrium_friction: Vector
    d_max: float
    t_op: float
    effective_stress_margin: float
    well_pressure_min: Vector | None
    well_pressure_max: Vector | None
    """None in a half: the check's conditions are decided on the lifted bounds."""

    @property
    def n(self) -> int:
        return self.stiffness.shape[0]

    @property
    def q(self) -> int:
        return self.relation_matrix.shape[1]


def _exact(a: Vector, b: Vector, sign: float) -> Vector | None:
    """fl(a + sign b) when it is exact (TwoSum error zero everywhere), else None."""
    b = sign * b
    s = a + b
    bb = s - a
    err = (a - (s - bb)) + (b - bb)
    return s if np.all(np.isfinite(s)) and not np.any(err) else None


def _commutes(matrix: Vector, perm: Index, block: int = 512) -> bool:
    """Whether ``matrix[perm][:, perm] == matrix`` bit for bit (in row blocks: no n x n copy)."""
    for start in range(0, matrix.shape[0], block):
        rows = np.arange(start, min(start + block, matrix.shape[0]))
        if not np.array_equal(matrix[perm[rows]][:, perm], matrix[rows]):
            return False
    return True


def _well_partner(relation: Vector, partner: Index) -> Index | None:
    """P_w with C_p[P i, P_w k] = C_p[i, k] (a fixed-point-free involution), or None."""
    mirrored = relation[partner]
    q = relation.shape[1]
    pw = np.full(q, -1)
    for k in range(q):
        match = [j for j in range(q) if np.array_equal(mirrored[:, j], relation[:, k])]
        if len(match) != 1:
            return None
        pw[k] = match[0]
    if np.any(pw == np.arange(q)) or not np.array_equal(pw[pw], np.arange(q)):
        return None
    return pw


def _restricted_law(law: FrictionLaw, rows: Index) -> FrictionLaw:
    """The law on the elements ``rows`` (per-element parameters restricted)."""
    return dataclasses.replace(law, **{f.name: (np.asarray(v)[rows] if np.size(v) > 1 else v)
                                       for f in dataclasses.fields(law)
                                       for v in [getattr(law, f.name)]})


@dataclass(frozen=True)
class MirrorHalves:
    """A mirror-symmetric set's equilibrium split (module docstring): ``elements`` R and
    ``partners`` P R, ``wells`` R_w and ``well_partners`` P_w R_w; ``symmetric`` the symmetric
    half's enclosed data; ``antisymmetric`` (K_A, |K_A|, C_p,A, C_t,A) of J_A."""

    n: int
    q: int
    elements: Index
    partners: Index
    wells: Index
    well_partners: Index
    symmetric: EquilibriumData
    antisymmetric: tuple[Vector, Vector, Vector, tuple[Vector, Vector]]

    def lift(self, b: SegmentBounds) -> SegmentBounds:
        """A segment's bounds on the representatives, for every element and well."""

        def full(v: Vector, size: int, rows: Index, partners: Index) -> Vector:
            out = np.empty(size)
            out[rows] = v
            out[partners] = v
            return out

        e, w = (self.n, self.elements, self.partners), (self.q, self.wells, self.well_partners)
        return dataclasses.replace(
            b, stress_lo=full(b.stress_lo, *e), stress_hi=full(b.stress_hi, *e),
            well_lo=full(b.well_lo, *w), well_hi=full(b.well_hi, *w),
            slip_lo=full(b.slip_lo, *e))


def mirror_halves(params: ParameterSet) -> MirrorHalves | str:
    """The mirror split of the set's equilibrium, or why the set has none (module docstring:
    every condition checked bit for bit)."""
    partner = mirror_partner(params.element_x, params.element_z)
    if partner is None:
        return "the element centres have no along-strike mirror (or none are known)"
    n = params.n
    rows = np.flatnonzero(np.arange(n) < partner)
    pr = partner[rows]
    law = params.friction
    columns = [np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in
               (params.area, params.normal_stress, params.initial_slip,
                *law.parameter_columns(n).values())]
    if not all(np.array_equal(c[partner], c) for c in columns):
        return "the area, sigma', delta_0 or the friction law differ between mirror partners"
    relation = np.asarray(params.relation_matrix, dtype=float)
    pw = _well_partner(relation, partner)
    if pw is None:
        return "the wells (C_p's columns) are not mirror pairs"
    diffusion = np.asarray(params.diffusion, dtype=float)
    K = np.asarray(params.stiffness, dtype=float)
    if not (np.array_equal(diffusion[pw][:, pw], diffusion) and _commutes(K, partner)):
        return "K^or or C_h does not commute with the mirror"
    wells = np.flatnonzero(np.arange(params.q) < pw)
    wp = pw[wells]
    halves = [_exact(relation[rows][:, wells], relation[rows][:, wp], s) for s in (1.0, -1.0)]
    ch = _exact(diffusion[np.ix_(wells, wells)], diffusion[np.ix_(wells, wp)], 1.0)
    if halves[0] is None or halves[1] is None or ch is None:
        return "C_p's or C_h's halves are not exact in binary64"
    k_rr, k_rp = K[np.ix_(rows, rows)], K[np.ix_(rows, pr)]
    k_s = k_rr + k_rp
    k_rr -= k_rp
    del k_rp

    model = EquilibriumModel(
        stiffness=k_s, friction=_restricted_law(law, rows), area=columns[0][rows],
        normal_stress=columns[1][rows], initial_slip=columns[2][rows],
        relation_matrix=halves[0], diffusion=ch,
        equilibrium_friction=np.asarray(params.equilibrium_friction)[rows],
        d_max=params.d_max, t_op=params.t_op,
        effective_stress_margin=params.effective_stress_margin,
        well_pressure_min=None, well_pressure_max=None)
    data = dataclasses.replace(equilibrium_data(model), stiffness_rel_rad=HALF_ROUNDING,  # type: ignore[arg-type]
                               labels=(rows, wells))
    return MirrorHalves(n=n, q=params.q, elements=rows, partners=pr, wells=wells,
                        well_partners=wp, symmetric=data,
                        antisymmetric=(k_rr, absolute(k_rr), halves[1], left_inverse(halves[1])))


class AntisymmetricTest:
    """On each tube of the symmetric half: every matrix of J_A over the tube's box is
    nonsingular (module docstring), with Y_A reused while it proves and made afresh at the
    tube's centre when it does not.  Call it on a tube: None when proved, else what failed."""

    def __init__(self, halves: MirrorHalves) -> None:
        self.halves = halves
        self.floor = floors(halves.symmetric)
        self.pre: Preconditioner | None = None
        self.source = PreconditionerSource(self.floor)

    def _fresh(self, centre: Vector) -> Preconditioner | None:
        self.pre = None
        try:
            self.pre = self.source.fresh(float_jacobian(self.halves.symmetric, centre,
                                                        self.halves.antisymmetric), centre)
        except np.linalg.LinAlgError:
            return None
        return self.pre

    def _contracts(self, iteration: IterationMatrix) -> bool:
        """Whether a w > 0 with (an upper bound of) |M| w < w is found: then rho(|M|) < 1,
        and every J of the interval matrix behind M = I - Y_A J is nonsingular.  The search
        gives up once the bound B w >= w everywhere (min_i (B w)_i / w_i bounds the spectral
        radius of a nonnegative B from below, Collatz-Wielandt: no w would pass)."""
        w = self.floor
        for _ in range(NEUMANN_ROUNDS):
            image = inflate(iteration.abs_times(w))
            if not np.all(np.isfinite(image)):
                return False
            if np.all(image < w):
                return True
            if np.all(image >= w):
                return False
            w = image + self.floor
        return False

    def __call__(self, tube: Tube) -> str | None:
        k, abs_k, relation, ct = self.halves.antisymmetric
        jac = interval_jacobian(tube.terms, k, abs_k, relation, ct, HALF_ROUNDING)
        with np.errstate(over="ignore", invalid="ignore"):
            pre = self.pre
            if pre is not None and self._contracts(pre.iteration(jac)):
                return None
            if pre is None or not pre.made_at(tube.centre):
                del pre
                pre = self._fresh(tube.centre)
                if pre is not None and self._contracts(pre.iteration(jac)):
                    return None
        return ("the antisymmetric half of the Jacobian is not proved nonsingular over the "
                "box (a symmetry-breaking bifurcation is not excluded)")
