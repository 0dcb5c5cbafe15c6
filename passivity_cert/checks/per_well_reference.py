"""Per-well references r_i(t) = w_i r(t) in ``pressure_feasibility``, by a change of variables.

With ``reference.well_weights`` the loop follows C_t x = w r instead of C_t x = r 1_q (eqs. Ct,
ref).  That equilibrium is the uniform-reference equilibrium of the set with

    C_p' = C_p diag(w),    p' = diag(w)^-1 p,

because C_t' = (C_p'^T C_p')^-1 C_p'^T = diag(w)^-1 C_t, so C_t' x = r 1 is C_t x = w r, and
C_p' p' = C_p p: every effective stress sigma' - C_p p is the same.  With a diagonal C_h the
well pressure transforms the same way, p_inf' = p' + C_h^-1 dp'/dt = diag(w)^-1 p_inf, so the
pumps' bounds divided by w are the same condition; they are rounded inwards (the proved
condition implies the exact one).  C_p is binary (A6), so C_p' holds the weights exactly.  The
validated continuation on that set is therefore the proof of the per-well path.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from passivity_cert.model.parameters import ParameterSet
from passivity_cert.results import Check, Margin, Status

__all__ = ["per_well_check", "per_well_set"]


def per_well_set(params: ParameterSet) -> ParameterSet:
    """The uniform-reference set whose quasi-static path is ``params``' per-well path.

    Parameters
    ----------
    params : ParameterSet
        A set with ``well_weights`` and a diagonal ``diffusion`` C_h.

    Returns
    -------
    ParameterSet
        C_p diag(w), the pump bounds divided by w and rounded inwards, no weights.
    """
    w = params.well_weights
    if w is None:
        return params
    bounds = {}
    if params.well_pressure_min is not None:
        bounds["well_pressure_min"] = np.nextafter(params.well_pressure_min / w, np.inf)
    if params.well_pressure_max is not None:
        bounds["well_pressure_max"] = np.nextafter(params.well_pressure_max / w, -np.inf)
    return dataclasses.replace(params, relation_matrix=params.relation_matrix * w[None, :],
                               well_weights=None, **bounds)


def per_well_check(params: ParameterSet, check: Callable[[ParameterSet], Check]) -> Check:
    """``check`` (a ``pressure_feasibility``) of ``params``' per-well path, on :func:`per_well_set`.

    The verdict and the stress margin are those of the transformed set; its method says how it
    was reached, and well pressures in its detail and witness are p'_j = p_j / w_j.
    """
    ch = params.diffusion
    if not np.array_equal(ch, np.diag(np.diag(ch))):
        return Check(id="pressure_feasibility", status=Status.FAIL,
                     margin=Margin(-np.inf, -np.inf, "Pa"), method="not available",
                     detail="per-well references (reference.well_weights) are proved through "
                            "p' = p / w, which needs a diagonal C_h (actuation.diffusion)",
                     witness={"not_available": "reference.well_weights with a non-diagonal "
                                               "actuation.diffusion"})
    inner = check(per_well_set(params))
    weights = ", ".join(f"{v:.6g}" for v in params.well_weights)
    return dataclasses.replace(
        inner,
        method=(inner.method + f"; per-well references r_i = w_i r(t), w = [{weights}]: proved "
                "on the equivalent uniform-reference set C_p diag(w), p' = p / w (the same "
                "effective stresses; the pumps' bounds divided by w, rounded inwards)"),
        detail=inner.detail + ("" if inner.status is Status.PASS else
                               " (well pressures here are p'_j = p_j / w_j)"),
        values={**inner.values, "well_weights": params.well_weights.tolist()})
