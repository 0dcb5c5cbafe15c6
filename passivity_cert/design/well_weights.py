"""Per-well reference weights by depth row: the search behind ``design --reference``.

Per-well references r_i(t) = w_i r(t) (``reference.well_weights``) let the shallow wells hold
the weak top of the fault while the deep ones release the slip.  This module predicts how far
a weight profile carries the quasi-static path and searches the profile, one weight per depth
row of wells (element mean of C_p w equal to 1), that carries it furthest:

* :func:`predicted_reach` follows the equilibrium of ``passivity_cert.checks.feasibility``
  with C_t x = w r from x = 0, p = 0 by natural continuation in r (damped Newton from the
  previous root) and stops where an element's effective stress falls below the margin, a well
  pressure p_inf = p + C_h^-1 (dp/dr) r3 leaves its bounds, or Newton fails.  Floating point,
  a prediction only: natural continuation can step across a fold onto another branch;
* :func:`best_row_weights` maximises that reach by Nelder-Mead over the rows' log-weights.

What a profile reaches is then proved by ``pressure_feasibility`` on the set with the weights
(:mod:`passivity_cert.checks.per_well_reference`); ``design --reference`` does that.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from passivity_cert.checks.feasibility import _equilibrium, _solve, reference_path
from passivity_cert.model.parameters import ParameterSet

__all__ = ["RowWeights", "best_row_weights", "depth_rows", "predicted_reach", "unit_mean"]


def depth_rows(params: ParameterSet) -> NDArray[np.intp]:
    """Depth row of each well (0 = shallowest), from its elements' mean sigma'."""
    cp = params.relation_matrix
    load = np.round((cp.T @ params.normal_stress) / cp.sum(axis=0), 6)
    return np.searchsorted(np.unique(load), load)


def unit_mean(params: ParameterSet, w: NDArray[np.float64]) -> NDArray[np.float64]:
    """w scaled to an element mean of C_p w equal to 1 (r stays the fault's mean slip)."""
    return w / np.mean(params.relation_matrix @ w)


def predicted_reach(params: ParameterSet, w: NDArray[np.float64], d_max: float, steps: int
                    ) -> tuple[float, str]:
    """The largest mean slip r on the grid d_max k / steps the per-well path keeps every
    condition at (floating point), and what stops it at the next point.

    Parameters
    ----------
    params : ParameterSet
        The set, with one reference for every well (its ``well_weights`` are ignored).
    w : ndarray
        (q,) weights with unit element mean.
    d_max, steps : float, int
        The grid of mean slips tried.
    """
    params = dataclasses.replace(params, well_weights=None)
    eq = _equilibrium(params)
    n, cp = params.n, params.relation_matrix
    _, r_grid, r3_grid = reference_path(params, np.linspace(0.0, 1.0, 2001))
    scale = d_max / params.d_max
    inv_ch = np.linalg.inv(params.diffusion)
    low = -np.inf if params.well_pressure_min is None else params.well_pressure_min
    high = np.inf if params.well_pressure_max is None else params.well_pressure_max
    z, p_prev, best, lu = np.zeros(n + params.q), np.zeros(params.q), 0.0, None
    for k in range(1, steps + 1):
        r = d_max * k / steps
        z_new, lu = _solve(eq, z, w * r, lu)
        if z_new is None:
            return best, f"no equilibrium at r = {r:.4g} m (fold)"
        p = z_new[n:]
        stress = params.normal_stress - cp @ p
        if np.min(stress) < params.effective_stress_margin:
            i = int(np.argmin(stress))
            return best, f"element {i}: sigma' {stress[i] / 1e6:.3f} MPa at r = {r:.4g} m"
        r3 = scale * np.interp(r / scale, r_grid, r3_grid)
        p_inf = p + inv_ch @ ((p - p_prev) / (d_max / steps)) * r3
        excess = np.maximum(low - p_inf, p_inf - high)
        if np.any(excess > 0.0):
            j = int(np.argmax(excess))
            return best, f"well {j}: p_inf {p_inf[j] / 1e6:.2f} MPa at r = {r:.4g} m"
        z, p_prev, best = z_new, p, r
    return best, "reached"


@dataclass(frozen=True)
class RowWeights:
    """The profile :func:`best_row_weights` found and its predicted reach."""

    weights: NDArray[np.float64]
    """(q,) per well, unit element mean."""
    predicted: float
    """Predicted reach (m), floating point (:func:`predicted_reach`)."""
    why: str
    """What stops the prediction there."""
    evaluations: int

    def rows(self, params: ParameterSet) -> list[float]:
        """One weight per depth row, shallowest first."""
        rows = depth_rows(params)
        return [float(self.weights[rows == j][0]) for j in range(int(rows.max()) + 1)]


def best_row_weights(params: ParameterSet, d_max: float, steps: int = 240,
                     evaluations: int = 60) -> RowWeights:
    """Nelder-Mead on the rows' log-weights (the deepest row's fixed) for the largest
    :func:`predicted_reach` up to ``d_max``, from weights rising linearly 0.5 .. 1.5 with depth.
    """
    rows = depth_rows(params)
    count = int(rows.max()) + 1

    def weights(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return unit_mean(params, np.exp(np.append(v, 0.0))[rows])

    def run(w: NDArray[np.float64]) -> tuple[float, str]:
        return predicted_reach(params, w, d_max, steps)

    if count == 1:
        w = np.ones(params.q)
        return RowWeights(w, *run(w), evaluations=1)
    v0 = np.log(np.linspace(0.5, 1.5, count)[:-1] / 1.5)
    found = scipy.optimize.minimize(lambda v: -run(weights(v))[0], v0, method="Nelder-Mead",
                                    options={"maxfev": evaluations, "xatol": 0.02,
                                             "fatol": d_max / steps})
    w = weights(found.x)
    return RowWeights(w, *run(w), evaluations=int(found.nfev))
