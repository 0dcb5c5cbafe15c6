"""The equilibrium of ``pressure_feasibility`` as enclosures: data, Jacobian and residual.

The quasi-static equilibrium of :mod:`passivity_cert.checks.feasibility`,

    F1(z) = K^or x + mu(delta_0 + x) A (sigma' - C_p p) - F_s* = 0,
    F2(z, r) = C_t x - r 1_q = 0,                     z = (x, p) in R^(n + q),

for one parameter set or every set of a box: its data as balls (:class:`EquilibriumData`), the
Jacobian over a box as an interval matrix in parts (:func:`jacobian_terms`,
:func:`interval_jacobian`), its floating-point value at a point (the preconditioners'
:func:`float_jacobian`) and the residual at a point for a ball of r (:func:`residual`).  The
validated continuation that uses them is :mod:`passivity_cert.checks.feasibility_enclosure`.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
from flint import arb, arb_mat
from numpy.typing import NDArray

from passivity_cert.checks.feasibility_drift import BITS, law_balls
from passivity_cert.checks.feasibility_linear import (
    StructuredJacobian,
    absolute,
    ball_mid_rad,
    elementwise,
    interval_product,
    mid_rad,
    product,
    rounded,
    upper_product,
)
from passivity_cert.model.friction import FrictionLaw
from passivity_cert.model.parameters import LAW_KEYS, ParameterSet
from passivity_cert.verify.enclosure import point, precision
from passivity_cert.verify.rigorous import inflate

__all__ = ["EquilibriumData", "box_terms", "equilibrium_data", "float_jacobian",
           "interval_jacobian", "jacobian_terms", "left_inverse", "residual",
           "stress_interval"]

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class EquilibriumData:
    """The equilibrium's data as enclosures: one set, or every set of a parameter box.

    ``law``, ``prm``, ``delta0``, ``area``, ``stress`` (sigma') per element as balls;
    ``ct`` and ``ch_inv`` as (midpoint, radius) matrices enclosing C_t =
    (C_p^T C_p)^-1 C_p^T and C_h^-1; ``d_max`` and ``t_op`` balls; ``margin`` the largest
    required effective stress; ``guide`` a floating-point set whose roots guide the boxes;
    ``starts_at_rest`` whether z = 0 is a root at r = 0 for every set (no static drop);
    ``stiffness_rel_rad``: the exact K^or lies within that multiple of |``stiffness``| (0: the
    float matrix is exact; a mirror half rounded once,
    :mod:`passivity_cert.checks.feasibility_mirror`); ``labels``: the original element and
    well of each unknown when the data are such a half (None: the unknowns themselves).
    """

    stiffness: Vector
    relation: Vector
    law: type[FrictionLaw]
    prm: tuple[dict[str, arb], ...]
    delta0: tuple[arb, ...]
    area: tuple[arb, ...]
    stress: tuple[arb, ...]
    ct: tuple[Vector, Vector]
    ch_inv: tuple[Vector, Vector]
    d_max: arb
    t_op: arb
    margin: float
    well_min: Vector | None
    well_max: Vector | None
    guide: ParameterSet
    starts_at_rest: bool
    stiffness_rel_rad: float = 0.0
    labels: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None

    @property
    def n(self) -> int:
        return self.stiffness.shape[0]

    @functools.cached_property
    def abs_stiffness(self) -> Vector:
        """|K^or| (:func:`~passivity_cert.checks.feasibility_linear.absolute`)."""
        return absolute(self.stiffness)

    @functools.cached_property
    def area_mid_rad(self) -> tuple[Vector, Vector]:
        """A as floats (mid, rad)."""
        return ball_mid_rad(self.area)

    @functools.cached_property
    def stress_mid_rad(self) -> tuple[Vector, Vector]:
        """sigma' as floats (mid, rad)."""
        return ball_mid_rad(self.stress)

    @property
    def q(self) -> int:
        return self.relation.shape[1]


def _arb_matrix_mid_rad(matrix: arb_mat) -> tuple[Vector, Vector]:
    rows, cols = matrix.nrows(), matrix.ncols()
    entries = [matrix[i, j] for i in range(rows) for j in range(cols)]
    mid, rad = ball_mid_rad(entries)
    return mid.reshape(rows, cols), rad.reshape(rows, cols)


def left_inverse(relation: Vector) -> tuple[Vector, Vector]:
    """C_t = (C_p^T C_p)^-1 C_p^T enclosed (eq. Ct)."""
    cp = arb_mat(relation.tolist())
    try:
        return _arb_matrix_mid_rad((cp.transpose() * cp).solve(cp.transpose()))
    except ZeroDivisionError:
        raise np.linalg.LinAlgError("C_p^T C_p is not proved invertible") from None


def _inverse(matrix: Vector) -> tuple[Vector, Vector]:
    """C_h^-1 enclosed (ZeroDivisionError-free: a singular C_h raises LinAlgError)."""
    try:
        inv = arb_mat(np.asarray(matrix, dtype=float).tolist()).inv()
    except ZeroDivisionError:
        raise np.linalg.LinAlgError("the diffusion matrix C_h is not proved invertible") \
            from None
    return _arb_matrix_mid_rad(inv)


def equilibrium_data(params: ParameterSet, *, guide: ParameterSet | None = None,
                     balls: dict[str, arb] | None = None, stress_scale: arb | None = None,
                     margin: float | None = None) -> EquilibriumData:
    """The equilibrium's enclosed data of one set, or of a box around it.

    Parameters
    ----------
    params : ParameterSet
        The set (for a box: its reference point, whose matrices hold over the box).
    guide : ParameterSet or None
        Where the floating-point roots are computed (default ``params``; a box's centre).
    balls : dict or None
        Box keys as balls: ``friction.<law key>``, ``friction.initial_slip``,
        ``reference.d_max``, ``reference.t_op``.
    stress_scale : arb or None
        sigma' over the box divided by ``params``' sigma' (a uniform scaling), or None.
    margin : float or None
        The largest required effective stress over the box (default the set's own).
    """
    balls = balls or {}
    n = params.n
    law = params.friction
    fields = [f.name for f in dataclasses.fields(law)]
    by_key = dict(zip(fields, LAW_KEYS[law.name], strict=True))
    columns = law.parameter_columns(n)
    delta0 = np.broadcast_to(params.initial_slip, (n,))
    area = np.broadcast_to(params.area, (n,))
    sigma = np.broadcast_to(params.normal_stress, (n,))
    with precision(BITS):
        prm = tuple({k: balls.get(f"friction.{by_key[k]}", point(columns[k][i]))
                     for k in columns} for i in range(n))
        d0 = tuple(balls.get("friction.initial_slip", point(v)) for v in delta0)
        areas = tuple(point(v) for v in area)
        scale = arb(1) if stress_scale is None else stress_scale
        stress = tuple(point(v) * scale for v in sigma)
        cls = type(law)
        # z = 0 is a root at r = 0 for every set when the drop at x = 0 is exactly 0
        at_rest = all(cls.drop_enclosure(prm[i], d0[i], arb(0)) == 0 for i in range(n))
        d_max = balls.get("reference.d_max", point(params.d_max))
        t_op = balls.get("reference.t_op", point(params.t_op))
    return EquilibriumData(
        stiffness=np.asarray(params.stiffness, dtype=float),
        relation=np.asarray(params.relation_matrix, dtype=float), law=cls, prm=prm,
        delta0=d0, area=areas, stress=stress,
        ct=left_inverse(np.asarray(params.relation_matrix, dtype=float)),
        ch_inv=_inverse(params.diffusion), d_max=d_max, t_op=t_op,
        margin=params.effective_stress_margin if margin is None else margin,
        well_min=params.well_pressure_min, well_max=params.well_pressure_max,
        guide=params if guide is None else guide,
        starts_at_rest=at_rest)


# ------------------------------------------------------------------ the Krawczyk test
def box_terms(data: EquilibriumData, lo: Vector, hi: Vector
              ) -> tuple[tuple[Vector, Vector, Vector, Vector],
                         tuple[tuple[Vector, Vector], tuple[Vector, Vector], NDArray[np.bool_]],
                         tuple[Vector, Vector]]:
    """Over the box Z = [lo, hi]: the Jacobian's terms (mu(delta_0 + x) A and the diagonal
    d = mu'(delta_0 + x) A (sigma' - C_p p), mid and rad each), the law's balls over its
    slips (mu' A, mu'' A and where mu'' exists,
    :func:`~passivity_cert.checks.feasibility_drift.law_balls`) and sigma' - C_p p over its
    pressures."""
    n = data.n
    stress = stress_interval(data, *mid_rad(lo[n:], hi[n:]))
    area = data.area_mid_rad
    balls = law_balls(data.law.name, data.prm, data.delta0, area, lo[:n], hi[:n])
    x_mid, x_rad = mid_rad(lo[:n], hi[:n])
    enclose = data.law.mu_enclosure
    with precision(BITS):
        mus = [enclose(prm, d0 + arb(m, w)) for prm, d0, m, w in
               zip(data.prm, data.delta0, x_mid.tolist(), x_rad.tolist(), strict=True)]
    a_mid, a_rad = elementwise(*ball_mid_rad(mus), *area)
    d_mid, d_rad = elementwise(*balls[0], *stress)
    return (a_mid, a_rad, d_mid, d_rad), balls, stress


def float_jacobian(data: EquilibriumData, z: Vector,
                   other: tuple[Vector, Vector, Vector, tuple[Vector, Vector]] | None = None
                   ) -> StructuredJacobian:
    """The Jacobian at z in floating point (the guide's law), for the preconditioner Y;
    ``other`` = (K, |K|, C_p, C_t) for the same d and mu A with another K, C_p, C_t (a mirror
    half's antisymmetric block; the stress is always sigma' - C_p p of ``data``)."""
    n = data.n
    law, guide = data.guide.friction, data.guide
    k, abs_k, relation, ct = other or (data.stiffness, data.abs_stiffness, data.relation,
                                       data.ct)
    slip = guide.initial_slip + z[:n]
    stress = guide.normal_stress - data.relation @ z[n:]
    block = -(law.mu(slip) * guide.area)[:, None] * relation
    return StructuredJacobian(k, abs_k, (law.slope(slip) * guide.area * stress, np.zeros(n)),
                              (block, np.zeros_like(block)), ct, data.stiffness_rel_rad)


def stress_interval(data: EquilibriumData, p_mid: Vector, p_rad: Vector
                     ) -> tuple[Vector, Vector]:
    """sigma' - C_p p over p in [p_mid -+ p_rad] (mid, rad)."""
    cpp_mid, cpp_rad = product(data.relation, p_mid, p_rad)
    sig_mid, sig_rad = data.stress_mid_rad
    mid = sig_mid - cpp_mid
    return mid, rounded(mid, sig_rad + cpp_rad)


def jacobian_terms(data: EquilibriumData, lo: Vector, hi: Vector
                   ) -> tuple[Vector, Vector, Vector, Vector]:
    """mu(delta_0 + x) A and the diagonal d over the box X = [lo, hi] (mid, rad each)."""
    return box_terms(data, lo, hi)[0]


def interval_jacobian(terms: tuple[Vector, Vector, Vector, Vector], stiffness: Vector,
                      abs_stiffness: Vector, relation: Vector, ct: tuple[Vector, Vector],
                      k_rel: float) -> StructuredJacobian:
    """[[K + diag(d), -diag(mu A) C_p], [C_t, 0]] over a box from its ``terms``
    (:func:`jacobian_terms`), for the given K, C_p and C_t (the set's, or a mirror half's)."""
    a_mid, a_rad, d_mid, d_rad = terms
    block = -a_mid[:, None] * relation
    return StructuredJacobian(stiffness, abs_stiffness, (d_mid, d_rad),
                              (block, rounded(block, a_rad[:, None] * np.abs(relation))),
                              ct, k_rel)


def residual(data: EquilibriumData, z: Vector, r: arb) -> tuple[Vector, Vector]:
    """F(z, r) for the point z, every r in the ball ``r`` and every parameter of the data.

    F1 is written K^or x - A sigma' (mu_static(delta_0) - mu(delta_0 + x)) - mu A C_p p, the
    law's drop enclosed without cancellation (``FrictionLaw.drop_enclosure``): sigma' and
    the law's parameters then enter once per element, so a box's balls do not widen the
    residual at x = 0 (where F1 = 0 for every set without a static drop).
    """
    n = data.n
    x, p = z[:n], z[n:]
    kx_mid, kx_rad = product(data.stiffness, x, abs_a=data.abs_stiffness)
    if data.stiffness_rel_rad:
        kx_rad = inflate(kx_rad + inflate(data.stiffness_rel_rad
                                          * upper_product(data.abs_stiffness, np.abs(x))))
    cpp_mid, cpp_rad = product(data.relation, p)
    law = data.law
    with precision(BITS):
        slips = [arb(v) for v in x.tolist()]
        mus = [law.mu_enclosure(prm, d0 + v) * a
               for prm, d0, v, a in zip(data.prm, data.delta0, slips, data.area, strict=True)]
        drops = [law.drop_enclosure(prm, d0, v) * a * sig for prm, d0, v, a, sig
                 in zip(data.prm, data.delta0, slips, data.area, data.stress, strict=True)]
    mp_mid, mp_rad = elementwise(*ball_mid_rad(mus), cpp_mid, cpp_rad)
    dr_mid, dr_rad = ball_mid_rad(drops)
    f1 = kx_mid - dr_mid
    f1_rad = rounded(f1, kx_rad + dr_rad)
    f1_mid = f1 - mp_mid
    f1_rad = rounded(f1_mid, f1_rad + mp_rad)
    ct_mid, ct_rad = data.ct
    cx_mid, cx_rad = interval_product(ct_mid, ct_rad, x, np.zeros_like(x))
    (r_mid,), (r_rad,) = ball_mid_rad([r])
    f2_mid = cx_mid - r_mid
    f2_rad = rounded(f2_mid, cx_rad + r_rad)
    return np.concatenate([f1_mid, f2_mid]), np.concatenate([f1_rad, f2_rad])
