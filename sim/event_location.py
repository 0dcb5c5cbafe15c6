"""Event location of the event-driven integrator on Radau's dense output.

After every accepted Radau step of a mode (``sim.events``), one vectorised event function
(slipping velocities s_i v_i, stuck margins F_s,i - |r_i|, the controller's switching
functions) is checked on the step's dense output (``FullDense``, ``locate_event``):

* at ``samples`` interior points for every element, and exactly for the slipping velocities,
  whose dense output is a cubic polynomial: its interior minima are found in closed form, so a
  velocity that reverses and recovers inside one step is not missed;
* the earliest crossing over all elements is located by ``brentq`` on the dense interpolant;
  elements crossing within the time tolerance of it are treated as simultaneous.

The applied force is a cubic on each step's dense output (``ModeDynamics.force_cubic``),
evaluated only for the stuck elements whose margin the step can use up
(``ModeDynamics.crossing_candidates``: a bound on the force change), which gives their forces
at the samples and in ``brentq`` without further products.  While every element is stuck and
no controller runs, only f_ext(t) can change the stuck forces: ``jump_all_stuck`` finds the
first threshold crossing on f_ext alone.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from sim.modes import ModeDynamics

__all__ = ["FullDense", "jump_all_stuck", "locate_event"]


class FullDense:
    """Full states, applied forces and viscous forces from Radau's dense output of the reduced
    state of a mode.

    The applied force is a cubic in the step's normalised time like the state
    (``ModeDynamics.force_cubic``); its coefficients are computed on first use, once per
    step, for the stuck elements whose threshold can be crossed within the step
    (``ModeDynamics.crossing_candidates``; NaN for the others, whose event function then
    stays unflagged), and every later evaluation costs O(n).

    Parameters
    ----------
    dyn : ModeDynamics
    raw : Radau's dense output of the step (reduced state)
    force : (n,) the applied force at the step start, exact on the stuck elements (None:
        computed)
    margins : (n,) the event function at the step start (None: every stuck element is a
        candidate)
    """

    def __init__(self, dyn: ModeDynamics, raw: object, force: NDArray | None = None,
                 margins: NDArray | None = None) -> None:
        self.dyn = dyn
        self.raw = raw
        self.force = force
        self.margins = margins
        self._cubic: NDArray | None = None
        self._vcubic: tuple[NDArray, NDArray, NDArray, NDArray] | None = None
        self._critical: NDArray | None = None

    def __call__(self, t: float | NDArray) -> NDArray:
        """(size,) at a scalar time, (m, size) rows at m times."""
        return self.dyn.full(self.raw(t))  # type: ignore[operator]

    def applied(self, ts: ArrayLike) -> NDArray:
        """The applied force -K u - H v + f_ext(t) (m, n) at times ``ts`` (NaN except for the
        stuck elements that can cross their threshold, and all elements when the mass couples
        the stuck forces to the slipping ones)."""
        raw, dyn = self.raw, self.dyn
        if self._cubic is None:
            # a zero-length step or an empty reduced state: scipy's constant dense output
            constant = not hasattr(raw, "Q")
            x_old = raw.value if constant else raw.y_old  # type: ignore[attr-defined]
            Q = np.zeros((x_old.size, 3)) if constant else raw.Q  # type: ignore[attr-defined]
            t_old = raw.t_old  # type: ignore[attr-defined]
            force = (dyn.applied(t_old, dyn.full(x_old))[0] if self.force is None
                     else self.force)
            rows = (dyn.stuck if self.margins is None
                    else dyn.crossing_candidates(self.margins, force, Q))
            self._cubic = dyn.force_cubic(force, t_old, Q, rows)
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        h = raw.t - raw.t_old  # type: ignore[attr-defined]
        s = (ts - raw.t_old) / h if h else np.zeros(ts.size)  # type: ignore[attr-defined]
        force = (s[:, None] ** np.arange(4)) @ self._cubic
        if dyn.system.external_force is not None:
            force += np.array([dyn.system.external(t) for t in ts])
        return force

    def velocity(self, x: NDArray) -> NDArray:
        """The slipping velocities v_S at normalised times ``x`` (ns, m), row i at x[i]."""
        c0, c1, c2, c3 = self._velocity_cubic()
        return c0 + x * (c1 + x * (c2 + x * c3))

    def velocity_critical_points(self) -> NDArray:
        """Interior critical points (ns, 2) of the slipping velocities' cubics in the step's
        normalised time (``_critical_points``), computed once per step."""
        if self._critical is None:
            self._critical = _critical_points(*(c[:, 0] for c in self._velocity_cubic()[1:]))
        return self._critical

    def _velocity_cubic(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Coefficients (ns, 1) of the v_S rows of Radau's cubic interpolant."""
        if self._vcubic is None:
            rows = slice(self.dyn.ns, 2 * self.dyn.ns)
            Q = self.raw.Q[rows]  # type: ignore[attr-defined]
            if Q.shape[1] != 3:  # pragma: no cover - Radau's dense output is always cubic
                raise RuntimeError("unexpected dense output order")
            self._vcubic = (self.raw.y_old[rows][:, None],  # type: ignore[attr-defined]
                            Q[:, 0:1], Q[:, 1:2], Q[:, 2:3])
        return self._vcubic

    def viscous(self, ts: ArrayLike) -> NDArray:
        """(H v)_S (m, ns), the viscous force on the slipping elements, at times ``ts``."""
        ns = self.dyn.ns
        v_s = np.atleast_2d(self.raw(np.atleast_1d(ts)).T[:, ns:2 * ns])  # type: ignore[operator]
        return self.dyn.viscous_force(v_s)


def _critical_points(c1: NDArray, c2: NDArray, c3: NDArray) -> NDArray:
    """Interior critical points x in (0, 1) of the cubics c0 + c1 x + c2 x^2 + c3 x^3 (one per
    row): (rows, 2), NaN where there is none."""
    # derivative c1 + 2 c2 x + 3 c3 x^2 = 0
    a, b, c = 3.0 * c3, 2.0 * c2, c1
    xs = np.full((c1.size, 2), np.nan)
    quad = np.abs(a) > 1e-300
    disc = b * b - 4.0 * a * c
    ok = quad & (disc >= 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        xs[:, 0] = np.where(ok, (-b - sq) / (2.0 * np.where(quad, a, 1.0)), np.nan)
        xs[:, 1] = np.where(ok, (-b + sq) / (2.0 * np.where(quad, a, 1.0)), np.nan)
        lin = ~quad & (np.abs(b) > 1e-300)
        xs[:, 0] = np.where(lin, -c / np.where(lin, b, 1.0), xs[:, 0])
    xs[(xs <= 0.0) | (xs >= 1.0)] = np.nan
    return xs


def locate_event(dyn: ModeDynamics, dense: FullDense, t_a: float, t_b: float,
                 g_start: NDArray, offset: NDArray, samples: int,
                 xtol: float) -> tuple[float, NDArray, NDArray] | None:
    """Earliest mode-invalidating crossing in (t_a, t_b] on the dense output.

    ``dense`` maps times to full states; ``dense.raw`` is Radau's cubic dense output of the
    reduced state.  ``offset`` (2n,) is added to the event function: a slipping element that
    started the mode at zero velocity is only called stopped once its velocity has reversed
    by more than the velocity tolerance, unless it first moved clear of zero (``integrate``).

    Returns None (no event; the step is accepted) or ``(t_event, triggered, g_end)`` with
    ``triggered`` the (2n + k,) bool mask of the event columns crossing at ``t_event`` (mode
    conditions, the controller's direction surfaces, then its switching functions).
    """
    h = t_b - t_a
    xs = np.arange(1, samples + 1) / samples
    Y = dense(t_a + xs * h)
    G = dyn.event_values(t_a + xs * h, Y, dense.applied(t_a + xs * h)) + offset
    g_start = g_start + offset
    flagged = (G < 0).any(axis=0) | (g_start < 0)
    S = dyn.slipping
    ncol = G.shape[1]
    extra_x = np.full((ncol, 2), np.nan)
    extra_g = np.full((ncol, 2), np.nan)
    raw = dense.raw  # type: ignore[attr-defined]
    row_of = np.full(ncol, -1)
    row_of[S] = dyn.ns + np.arange(dyn.ns)  # v_S in the reduced state
    if S.size:
        cx = dense.velocity_critical_points()
        extra_x[S] = cx
        extra_g[S] = dyn.sign[S, None] * dense.velocity(cx) + offset[S, None]
        flagged[S] |= np.nan_to_num(extra_g[S], nan=1.0).min(axis=1) < 0
    if not flagged.any():
        return None

    def g_of(i: int) -> object:
        if row_of[i] >= 0:
            row = row_of[i]
            c0 = raw.y_old[row]
            q1, q2, q3 = raw.Q[row]
            s, off = dyn.sign[i], offset[i]
            return lambda x: s * (c0 + x * (q1 + x * (q2 + x * q3))) + off
        return lambda x: dyn.event_value(t_a + x * h, dense(t_a + x * h), i,
                                         dense.applied(t_a + x * h)[0]) + offset[i]

    # per flagged column: its points (start, samples, interior extrema; no extremum: +inf,
    # sorted last, never negative) in time order, bracketing its first negative value
    cols = np.flatnonzero(flagged)
    finite = np.isfinite(extra_x[cols])
    px = np.column_stack([np.zeros(cols.size), np.broadcast_to(xs, (cols.size, xs.size)),
                          np.where(finite, extra_x[cols], np.inf)])
    pg = np.column_stack([g_start[cols], G[:, cols].T, np.where(finite, extra_g[cols], np.inf)])
    order = np.argsort(px, axis=1, kind="stable")
    px, negative = (np.take_along_axis(a, order, axis=1) for a in (px, pg < 0))
    first = np.argmax(negative, axis=1)
    brackets = [(0.0 if k == 0 else float(px[r, k - 1]), float(px[r, k]), int(cols[r]), k == 0)
                for r, k in zip(np.flatnonzero(negative.any(axis=1)),
                                first[negative.any(axis=1)], strict=True)]
    if not brackets:
        return None
    brackets.sort()
    roots: dict[int, float] = {}
    best = np.inf
    tol_x = xtol / h
    for left, right, i, at_start in brackets:
        if left > best + 10 * tol_x:
            break
        if at_start:
            x = 0.0
        else:
            gi = g_of(i)
            g_left, g_right = gi(left), gi(right)
            if g_right > 0:  # the sampled sign change was rounding (batched evaluation)
                continue
            if g_left <= 0:
                x = left
            else:
                x = brentq(gi, left, right, xtol=tol_x, rtol=4 * np.finfo(float).eps)
            # take the event on the far side of the surface (g <= 0), so that the new mode
            # starts where the old one is no longer valid
            if gi(x) > 0:
                x = min(right, x + 2 * tol_x) if gi(min(right, x + 2 * tol_x)) <= 0 else right
        roots[i] = x
        best = min(best, x)
    if not roots:
        return None
    triggered = np.zeros(ncol, bool)
    for i, x in roots.items():
        if x <= best + 10 * tol_x:
            triggered[i] = True
    t_event = t_a + best * h
    return t_event, triggered, G[-1]


def jump_all_stuck(dyn: ModeDynamics, t: float, y: NDArray, t1: float,
                   spacing: float) -> tuple[float, NDArray | None]:
    """All elements stuck and no controller: the state is frozen, only f_ext(t) can change.

    Returns ``(t_next, triggered)``: without an external force the thresholds can never be
    reached (``(t1, None)``); with one, the first time a stuck force reaches its threshold,
    found on the time-only event function (grid of ``spacing``, then ``brentq``).
    """
    if dyn.system.external_force is None:
        return t1, None
    g_prev = dyn.event_values(t, y)[0]
    ta = t
    while ta < t1:
        tb = min(ta + spacing, t1)
        g = dyn.event_values(tb, y)[0]
        if np.any(g < 0):
            best = tb
            for i in np.flatnonzero(g < 0):
                if g_prev[i] < 0:
                    best = ta
                    break
                root = brentq(lambda s, i=i: dyn.event_values(s, y)[0, i], ta, tb,
                              xtol=max(1e-12, 4e-16 * abs(tb)))
                best = min(best, root)
            # the far side of the surface, where the stuck mode is no longer valid
            far = min(tb, best + max(2e-12, 8e-16 * abs(best)))
            g_far = dyn.event_values(far, y)[0]
            if not np.any(g_far <= 0):
                far, g_far = tb, g
            return far, g_far[:dyn.system.n] <= 0
        ta, g_prev = tb, g
    return t1, None
