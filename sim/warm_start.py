"""The start of Radau's collocation after an event of the event-driven integrator.

Radau's simplified Newton iteration starts from its previous step's interpolant, extrapolated
over the new step; a fresh solver has none and starts from zero, which costs the fault's
fixed-point collocation (``jacobian="none"``, ``sim.events``) five iterations instead of two
after every event (with the mode's Jacobian, Newton needs two either way).  The state is
continuous at the event, so the cut step's cubic restricted to the elements still slipping
is the natural start; an element that starts slipping starts from its frozen displacement at
rest.

The cut step's cubic continues the *old* mode, in which the elements J that stop at the event
went on moving.  In the new mode they are frozen at u_J(t), v_J = 0, so the applied force on
the slipping elements S differs from the old mode's by K_SJ Delta u_J + H_SJ Delta v_J with
Delta u_J(tau) = u_J^old(t + tau) - u_J(t) and Delta v_J(tau) = v_J^old(t + tau) (eq. Fe:
f = -K u - H v), and their accelerations by M_SS^{-1} of it.  ``restart_interpolant`` adds the
first-order effect of that change to the prediction of S,

    delta v_S(tau) = int_0^tau M_SS^{-1} (K_SJ Delta u_J + H_SJ Delta v_J),
    delta u_S(tau) = int_0^tau delta v_S,

in closed form (Delta u_J, Delta v_J are the cut step's cubics, so the integrals are
polynomials), at the collocation nodes t + h c_k where Radau evaluates its start.  What it
leaves out is second order in the step (the response of S to its own correction through
K_SS, H_SS, and the friction's change with slip), so the start is closer to the collocation
solution by a factor of the step's h times the coupling: on the 30 x 30 fault the median
first correction of the fixed-point iteration fell from 24 to 4 (tolerance units) and the
steps needing three iterations from 276 of 561 to 82 of 560.  Only the start of the iteration
changes: the collocation solution it converges to is Radau's, to its Newton tolerance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.integrate._ivp.radau import C as RADAU_NODES
from scipy.integrate._ivp.radau import RadauDenseOutput

from sim.event_location import FullDense
from sim.modes import ModeDynamics

__all__ = ["restart_interpolant", "stopped_correction"]

_POWERS = np.arange(4)
_NODE_POWERS = RADAU_NODES[None, :] ** np.arange(1, 4)[:, None]
"""[c_k, c_k^2, c_k^3] in column k: the cubic of a RadauDenseOutput at the nodes."""


def _taylor(raw: RadauDenseOutput, rows: NDArray, x: float) -> NDArray:
    """Coefficients (rows, 4) of the cut step's cubics about the normalised time ``x``:
    p(x + d) = sum_k out[:, k] d^k."""
    q1, q2, q3 = raw.Q[rows].T  # type: ignore[attr-defined]
    c0 = raw.y_old[rows]  # type: ignore[attr-defined]
    return np.column_stack([c0 + x * (q1 + x * (q2 + x * q3)),
                            q1 + x * (2.0 * q2 + 3.0 * x * q3),
                            q2 + 3.0 * x * q3, q3])


def stopped_correction(dense: FullDense, dyn: ModeDynamics, t: float,
                       h: float) -> NDArray:
    """The correction (2 ns, 3) of the prediction of the new mode ``dyn``'s slipping
    elements at the collocation nodes t + h c_k (module docstring: delta u_S, then delta v_S)
    for the elements that slipped in the cut step's mode and are stuck in ``dyn``.

    Parameters
    ----------
    dense : the cut step's dense output (its mode ``dense.dyn``)
    dyn : the mode after the event at ``t``
    t : the event time; h : the new step's length
    """
    old, raw, ns = dense.dyn, dense.raw, dyn.ns
    out = np.zeros((2 * ns, RADAU_NODES.size))
    rows = np.flatnonzero(dyn.modes[old.slipping] == 0)  # J, as rows of the old state
    if rows.size == 0 or ns == 0:
        return out
    h_old = raw.t - raw.t_old  # type: ignore[attr-defined]
    x = (t - raw.t_old) / h_old  # type: ignore[attr-defined]
    rho = h / h_old
    du = _taylor(raw, rows, x)
    du[:, 0] = 0.0  # Delta u_J = u_J^old - u_J(t)
    dv = _taylor(raw, old.ns + rows, x)  # Delta v_J = v_J^old - 0
    # tau = h s: the monomial (rho s)^k integrates to h rho^k s^(k+1) / (k+1) once and to
    # h^2 rho^k s^(k+2) / ((k+1)(k+2)) twice, here at s = c
    scaled = rho ** _POWERS[:, None] * RADAU_NODES[None, :] ** (_POWERS[:, None] + 1)
    once = h * scaled / (_POWERS[:, None] + 1)
    twice = h * once * RADAU_NODES[None, :] / (_POWERS[:, None] + 2)
    layout = dyn.layout
    at = layout.position[old.slipping[rows]]
    # the columns J of K and H on the rows S; for symmetric ones the rows J (contiguous)
    k_sj, h_sj = ((m[at, :ns].T for m in (layout.stiffness, layout.viscosity))
                  if layout.symmetric else
                  (m[:ns, at] for m in (layout.stiffness, layout.viscosity)))
    out[:ns] = dyn.apply_minv(k_sj @ (du @ twice) + h_sj @ (dv @ twice))
    out[ns:] = dyn.apply_minv(k_sj @ (du @ once) + h_sj @ (dv @ once))
    return out


def restart_interpolant(dense: FullDense, dyn: ModeDynamics, t: float, h: float,
                        x_start: NDArray) -> RadauDenseOutput:
    """The start of the new mode ``dyn``'s first Radau step [t, t + h] from ``x_start`` (its
    reduced state at the event): the cut step's cubic on the new reduced state, corrected for
    the elements that stopped (``stopped_correction``), as the cubic through ``x_start`` and
    the corrected prediction at the three collocation nodes (module docstring).
    """
    old, raw, ns = dense.dyn, dense.raw, dyn.ns
    n = dyn.system.n
    where = np.full(n, -1)
    where[old.slipping] = np.arange(old.ns)
    index = where[dyn.slipping]
    kept = index >= 0
    rows = np.concatenate([index, old.ns + index, 2 * old.ns + np.arange(dyn.k)])
    mask = np.concatenate([kept, kept, np.ones(dyn.k, bool)])
    x_old = np.where(mask, raw.y_old[rows], 0.0)  # type: ignore[attr-defined]
    x_old[:ns][~kept] = dyn.base[n + dyn.slipping[~kept]]
    Q = np.where(mask[:, None], raw.Q[rows], 0.0)  # type: ignore[attr-defined]
    cut = RadauDenseOutput(raw.t_old, raw.t, x_old, Q)  # type: ignore[attr-defined]
    nodes = cut(t + h * RADAU_NODES)  # (size, 3)
    nodes[:2 * ns] += stopped_correction(dense, dyn, t, h)
    return RadauDenseOutput(t, t + h, x_start,
                            np.linalg.solve(_NODE_POWERS.T, (nodes - x_start[:, None]).T).T)
