"""Event-driven (exact stick/slip) integration of a ``FrictionSystem``.

In each stick/slip mode the dynamics is a smooth ODE (``sim.modes.ModeDynamics``), integrated by
scipy's ``Radau`` (L-stable, order 5) stepped by hand with the analytic Jacobian of the mode
(``sim.jacobian``).  After every accepted step one vectorised event function (slipping
velocities s_i v_i, stuck margins F_s,i - |r_i|) is checked on the step's dense output, at
``samples`` interior points, exactly at the slipping velocities' interior extrema, and the
earliest crossing located by ``brentq`` (``sim.event_location``).

At the event the velocities of the elements that stopped are set to zero and the new mode set
is decided for all elements at once by the box LCP of ``sim.mode_set.consistent_modes``; the
integrator restarts from there.  An interval where every element is stuck and no controller
runs is jumped: without an external force nothing can change, so the run ends; with one, only
f_ext(t) changes the stuck forces and the first threshold crossing is found on f_ext alone.

A controller with ``switching_functions`` (``sim.closed_loop``) adds k more event columns:
s_j g_j with s_j the sign of g_j held for the mode (passed to the controller as ``switches``),
or, on a surface held in Filippov sliding (s_j = 0, the controller's equivalent value), the
sliding margin min(-dg/dt|+1, dg/dt|-1).  A crossing restarts Radau there; the new s_j is
decided from dg_j/dt with the sign held at +1 and -1 (``sim.mode_set.switch_selection``): both
pointing into the surface gives sliding (logged ``slide``), else the side the field goes to
(``switch+`` / ``switch-``, element = surface index; ``force``/``threshold`` = the two rates).
A plant event that carries a held sign across its surface (a stopping element's v set to 0)
re-decides it too.  Switches count as transitions for the chattering limit.

Chattering / Zeno protection: more than ``chatter_limit`` transitions within a sliding window of
``chatter_window`` seconds stops the run with status ``"chattering"``, a message naming the
elements involved, and everything computed so far (the auto policy of ``sim.policy`` then
hands over to time-stepping).

Cost: the modes of one run share a ``sim.modes.ModeLayout`` (K and H with the slipping elements
first, the load of the frozen stuck displacements), so a mode change costs O(n) per element
that changes, and symmetric K_SS, H_SS are applied by BLAS ``dsymv`` (one triangle read). The
stuck forces on the dense output cost no further products (``sim.event_location.FullDense``).
After an event of the plant alone Radau restarts with half the step size it proposed for its
next step (the state and, for the elements still slipping, the field are continuous there)
instead of the cut step's length, and, without a Jacobian, from the cut step's interpolant
corrected for the elements that stopped (``sim.warm_start``: two fixed-point iterations
instead of three in most steps after a stop).  The event's applied force (computed for the
mode decision) seeds the new mode, whose first right-hand side then needs no products.

Energy terms are integrated exactly on the dense output of each step (3-point Gauss-Legendre):
friction power F_r . v, viscous v^T H v, external f_ext . v and pressure work
(F_r(p) - F_r(0)) . v.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import Radau

from sim._threads import single_threaded
from sim.event_location import FullDense, jump_all_stuck, locate_event
from sim.jacobian import mode_jacobian, use_schur_complement, use_zero_jacobian
from sim.lcp import warm_up
from sim.mode_set import consistent_modes, switch_name, switch_selection, transition_name
from sim.modes import STUCK, ModeDynamics, ModeLayout
from sim.result import EventRecord, PeakRate, SimulationResult, empty_counters, peak_of_rows
from sim.system import FrictionSystem
from sim.warm_start import restart_interpolant

if TYPE_CHECKING:
    from sim.closed_loop import Controller

__all__ = ["EventsError", "check_initial_state", "integrate"]

CHATTER_LIMIT = 200
"""Default number of transitions allowed inside one chattering window."""

CHATTER_WINDOW_FRACTION = 1e-3
"""Default chattering window as a fraction of the time span."""

_MAX_COLLAPSED = 20
"""Consecutive Radau steps below ``min_step`` before the run is stopped as failed."""

_MAX_STALLS = 20
"""Events in a row at the same time with no mode change before the run is called Zeno."""

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(3)


class EventsError(ValueError):
    """Invalid input to the event-driven integrator; ``field`` names the offending argument."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


def check_initial_state(system: FrictionSystem, x0: object) -> tuple[NDArray, NDArray, NDArray]:
    """Validate ``x0 = (slip, displacement, velocity)``: three finite (n,) arrays, slip >= 0.

    Scalars are broadcast to all elements.  Raises ``EventsError`` naming the field.
    """
    n = system.n
    try:
        parts = list(x0)  # type: ignore[call-overload]
    except TypeError:
        raise EventsError("x0", "expected a tuple (slip, displacement, velocity)") from None
    if len(parts) != 3:
        raise EventsError("x0", f"expected 3 arrays (slip, displacement, velocity), got "
                                f"{len(parts)}")
    out = []
    for name, part in zip(("slip", "displacement", "velocity"), parts, strict=True):
        try:
            arr = np.array(part, dtype=float)
        except (TypeError, ValueError):
            raise EventsError(f"x0.{name}", "expected numbers") from None
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise EventsError(f"x0.{name}", f"expected a number or a vector of length {n}, "
                                            f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise EventsError(f"x0.{name}", "expected finite values")
        out.append(arr)
    if np.any(out[0] < 0):
        raise EventsError("x0.slip", "expected non-negative accumulated slip")
    return out[0], out[1], out[2]


def check_time_span(t_span: ArrayLike) -> tuple[float, float]:
    """Validate ``t_span = (t0, t1)`` with finite t0 < t1."""
    try:
        t0, t1 = (float(x) for x in t_span)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise EventsError("t_span", "expected two numbers (t0, t1)") from None
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
        raise EventsError("t_span", f"expected finite t0 < t1, got ({t0:g}, {t1:g})")
    return t0, t1


@dataclass
class _Recorder:
    """Rows of the trajectory and the cumulative energy terms."""

    system: FrictionSystem
    controller: Controller | None
    t: list[float] = field(default_factory=list)
    y: list[NDArray] = field(default_factory=list)
    modes: list[NDArray] = field(default_factory=list)
    pressure: list[NDArray] = field(default_factory=list)
    t_eval: NDArray | None = None
    work: NDArray = field(default_factory=lambda: np.zeros(4))
    cumulative: list[NDArray] = field(default_factory=list)
    peak: PeakRate | None = None

    def add(self, t: float, y: NDArray, modes: NDArray, dyn: ModeDynamics,
            forced: bool = False) -> None:
        """Save a row (with ``t_eval`` only rows at the requested times, or ``forced``)."""
        if self.t_eval is not None and not forced:
            return
        self.t.append(float(t))
        self.y.append(np.array(y, dtype=float))
        self.modes.append(np.array(modes, dtype=np.int8))
        if self.controller is not None:
            self.pressure.append(dyn.pressure(t, y))
        self.cumulative.append(self.work.copy())

    def advance(self, dyn: ModeDynamics, dense: FullDense | None, t_a: float, t_b: float,
                y_b: NDArray, modes: NDArray, save_end: bool = True) -> None:
        """Account for the interval [t_a, t_b] of one mode: energy terms and saved rows.

        ``dense`` is the step's dense output (None: the state is frozen at ``y_b``).
        """
        if self.t_eval is not None:
            inside = self.t_eval[(self.t_eval > t_a) & (self.t_eval <= t_b)]
            start = self.work.copy()
            for tk in inside:
                if dense is not None:
                    self.work = start + self._power_integral(dyn, dense, t_a, tk)
                self.add(tk, y_b if dense is None else dense(tk), modes, dyn, forced=True)
            self.work = start
        if dense is not None:
            self.work = self.work + self._power_integral(dyn, dense, t_a, t_b)
            self._track_peak(dyn, dense, t_a, t_b)
        if save_end:
            self.add(t_b, y_b, modes, dyn)

    def _track_peak(self, dyn: ModeDynamics, dense: FullDense, t_a: float, t_b: float) -> None:
        """Update the run's peak |v_i| with its exact maximum over [t_a, t_b] on the dense output.

        The slipping velocities are cubic in x = (t - t_old) / h (Radau's interpolant): the
        maximum of |v_i| is at an end of the interval or where dv_i/dt = 0 inside it.
        """
        S = dyn.slipping
        if S.size == 0 or t_b <= t_a:
            return
        raw = dense.raw
        h, t_old = raw.h, raw.t_old  # type: ignore[attr-defined]
        x_a, x_b = (t_a - t_old) / h, (t_b - t_old) / h
        critical = dense.velocity_critical_points()
        x = np.empty((S.size, 4))
        x[:, 0], x[:, 1] = x_a, x_b
        # a critical point outside [x_a, x_b] (or none, NaN) is replaced by x_a
        x[:, 2:] = np.where((critical >= x_a) & (critical <= x_b), critical, x_a)
        v = np.abs(dense.velocity(x))
        i, j = divmod(int(np.argmax(v)), v.shape[1])
        if self.peak is None or v[i, j] > self.peak.value:
            self.peak = PeakRate(float(v[i, j]), float(t_old + x[i, j] * h), int(S[i]))

    def _power_integral(self, dyn: ModeDynamics, dense: FullDense, t_a: float,
                        t_b: float) -> NDArray:
        """Integrals of the four power terms over [t_a, t_b] on the dense output."""
        if t_b <= t_a:
            return np.zeros(4)
        system, n = self.system, self.system.n
        half = 0.5 * (t_b - t_a)
        ts = t_a + half * (_GAUSS_X + 1.0)
        Y = dense(ts)  # (3, size) full states
        v = Y[:, 2 * n:3 * n]
        S = dyn.slipping
        # stuck elements have v = 0: the friction power is that of the slipping ones
        friction, P = dyn.slipping_friction(ts, Y)
        power = np.zeros((ts.size, 4))
        power[:, 0] = np.einsum("ij,ij->i", friction, v[:, S])
        power[:, 1] = np.einsum("ij,ij->i", dense.viscous(ts), v[:, S])  # v_T = 0
        if system.external_force is not None:
            power[:, 2] = np.einsum("ij,ij->i", np.array([system.external(t) for t in ts]), v)
        if P is not None:
            unloaded = (system.kinetic_friction(Y[:, :n]) * dyn.sign)[:, S]
            power[:, 3] = np.einsum("ij,ij->i", friction - unloaded, v[:, S])
        return half * (_GAUSS_W @ power)

    def result(self, *, events: list[EventRecord], counters: dict[str, int], wall_s: float,
               status: str, message: str, compile_s: float = 0.0) -> SimulationResult:
        system, n = self.system, self.system.n
        Y = np.array(self.y)
        u, v = Y[:, n:2 * n], Y[:, 2 * n:3 * n]
        work = np.array(self.cumulative)
        energy = {
            "elastic": 0.5 * _quadratic(u, system.stiffness),
            "kinetic": 0.5 * _quadratic(v, system.mass),
            "friction_dissipated": work[:, 0],
            "viscous_dissipated": work[:, 1],
            "external_work": work[:, 2],
            "pressure_work": work[:, 3],
        }
        k = Y.shape[1] - 3 * n
        return SimulationResult(
            t=np.array(self.t), slip=Y[:, :n], displacement=u, velocity=v,
            modes=np.array(self.modes, dtype=np.int8),
            controller_state=Y[:, 3 * n:] if k else None,
            pressure=np.array(self.pressure) if self.controller is not None else None,
            events=tuple(events), energy=energy, counters=counters, wall_s=wall_s,
            method="events", status=status, message=message, compile_s=compile_s,
            peak_slip_rate=self.peak if self.peak is not None else peak_of_rows(
                np.array(self.t), v))


def _quadratic(X: NDArray, A: NDArray, rows: int = 1024) -> NDArray:
    """x_k^T A x_k for every row x_k of X: BLAS products in blocks of rows (a three-operand
    einsum loops in C; the blocks keep the temporary at rows x n)."""
    out = np.empty(X.shape[0])
    for k in range(0, X.shape[0], rows):
        block = X[k:k + rows]
        out[k:k + rows] = np.einsum("ij,ij->i", block @ A, block)
    return out


def _label(record: EventRecord) -> str:
    """Element (plant transition) or ``surface j`` (controller switch) of an event record."""
    if record.transition.startswith("switch") or record.transition == "slide":
        return f"surface {record.element}"
    return str(record.element)


JACOBIANS = ("auto", "dense", "none")

DENSE_JACOBIAN_LIMIT = 400
"""``jacobian="auto"``: modes with a reduced state larger than this (200 slipping elements),
and no controller, are stepped without a Jacobian (below)."""


def _radau_jacobian(dyn: ModeDynamics, size: int, jacobian: str) -> object:
    """Radau's ``jac``: the mode's analytic Jacobian, or a zero sparse matrix.

    With the zero matrix Radau's simplified Newton iteration is a fixed-point iteration on the
    collocation system: no dense (2 ns)^2 Jacobian and no O(ns^3) factorisation per step-size
    change or event, only right-hand sides.  It converges where h times the mode's spectral
    radius is small, which the accuracy already demands for the plant alone (stuck elements
    are not in the state, so the friction adds no stiffness); Radau shrinks h where it does
    not.  ``auto`` uses it for large modes without a controller (a controller, e.g. a
    high-gain observer, can be stiff).
    """
    if jacobian == "none" or (jacobian == "auto" and dyn.controller is None
                              and size > DENSE_JACOBIAN_LIMIT):
        from scipy.sparse import csc_matrix

        return csc_matrix((size, size))
    return lambda tt, xx, d=dyn: mode_jacobian(d, tt, xx)


def _initial_switches(dyn: ModeDynamics, t: float, y: NDArray) -> NDArray:
    """Signs of the controller's switching functions at the start (Filippov rule where g = 0)."""
    if not dyn.has_surfaces:
        return np.zeros(0)
    g = dyn.switching_values(t, y)[0]
    out = np.sign(g)
    for j in np.flatnonzero(g == 0):
        plus, minus = dyn.surface_rates(t, y, int(j))
        out[j] = switch_selection(plus, minus, 0.0, can_slide=dyn.uses_switches)
    return out


def integrate(system: FrictionSystem, t_span: ArrayLike, x0: object,
              controller: Controller | None = None, *, rtol: float = 1e-6,
              atol: float | ArrayLike | None = None, max_events: int = 100_000,
              max_step: float = np.inf, first_step: float | None = None,
              chatter_limit: int = CHATTER_LIMIT, chatter_window: float | None = None,
              samples: int = 8, event_tol: float = 1e-12,
              controller_state0: ArrayLike | None = None,
              modes0: ArrayLike | None = None,
              t_eval: ArrayLike | None = None,
              max_steps: int | None = None, jacobian: str = "auto") -> SimulationResult:
    """Integrate ``system`` over ``t_span`` from ``x0`` with exact stick/slip events.

    Parameters
    ----------
    system : FrictionSystem
    t_span : (t0, t1)
    x0 : (slip, displacement, velocity), each (n,) or a scalar
    controller : Controller or None
        Its states are integrated with the plant; its pressure sets the thresholds.
    rtol, atol : Radau tolerances (default atol = 1e-3 rtol, per state component)
    max_events : stop with status ``"max_events"`` after this many transitions
    max_step : largest Radau step (also the scan spacing of an all-stuck jump with f_ext)
    first_step : initial step size (None: Radau's estimate)
    chatter_limit, chatter_window : stop with status ``"chattering"`` when more than
        ``chatter_limit`` transitions fall within ``chatter_window`` seconds (default window
        ``1e-3 (t1 - t0)``)
    samples : interior points per step at which the event function is checked
    event_tol : absolute time tolerance of event location (at least 4 eps |t|)
    controller_state0 : initial controller state (default ``controller.initial_state()``)
    modes0 : (n,) modes to start from (continuing a run); default: decided by the LCP
    t_eval : times at which to save the state (from the dense output); None saves every
        accepted step and every event
    max_steps : Radau step budget (status ``"failed"`` with a message when exhausted; the
        auto policy uses it to hand over when the event-driven run becomes inefficient)
    jacobian : "dense" (the mode's analytic Jacobian), "none" (fixed-point collocation, no
        factorisation: large non-stiff modes) or "auto" ("none" for modes of more than
        ``DENSE_JACOBIAN_LIMIT`` reduced states without a controller, else "dense")

    Returns
    -------
    SimulationResult
        ``method="events"``; status ``success``, ``chattering``, ``max_events`` or ``failed``.
    """
    with single_threaded():
        return _integrate(system, t_span, x0, controller, rtol=rtol, atol=atol,
                          max_events=max_events, max_step=max_step, first_step=first_step,
                          chatter_limit=chatter_limit, chatter_window=chatter_window,
                          samples=samples, event_tol=event_tol,
                          controller_state0=controller_state0, modes0=modes0, t_eval=t_eval,
                          max_steps=max_steps, jacobian=jacobian)


def _integrate(system: FrictionSystem, t_span: ArrayLike, x0: object,
               controller: Controller | None, *, rtol: float, atol: float | ArrayLike | None,
               max_events: int, max_step: float, first_step: float | None,
               chatter_limit: int, chatter_window: float | None, samples: int,
               event_tol: float, controller_state0: ArrayLike | None,
               modes0: ArrayLike | None, t_eval: ArrayLike | None,
               max_steps: int | None, jacobian: str) -> SimulationResult:
    compile_s = warm_up()
    wall0 = time.perf_counter()
    t0, t1 = check_time_span(t_span)
    delta0, u0, v0 = check_initial_state(system, x0)
    if controller is not None:
        z0 = np.asarray(controller.initial_state() if controller_state0 is None
                        else controller_state0, dtype=float).reshape(-1)
        if z0.size != controller.n_states:
            raise EventsError("controller_state0", f"expected {controller.n_states} values, "
                                                   f"got {z0.size}")
    else:
        z0 = np.zeros(0)
    if not rtol > 0:
        raise EventsError("rtol", f"expected a positive tolerance, got {rtol!r}")
    if samples < 1:
        raise EventsError("samples", f"expected at least 1 sample per step, got {samples}")
    if jacobian not in JACOBIANS:
        raise EventsError("jacobian", f"expected one of {', '.join(JACOBIANS)}, got "
                                      f"{jacobian!r}")
    atol = 1e-3 * rtol if atol is None else atol
    window = CHATTER_WINDOW_FRACTION * (t1 - t0) if chatter_window is None else chatter_window
    n = system.n
    y = np.concatenate([delta0, u0, v0, z0])
    atol_full = np.array(np.broadcast_to(np.asarray(atol, dtype=float), y.shape))
    v_tol = atol_full[2 * n:3 * n].copy()
    counters = empty_counters()
    counters.update(event_evals=0, lu_decompositions=0, switching_surfaces=0,
                    controller_switches=0, sliding=0)
    rec = _Recorder(system, controller,
                    t_eval=None if t_eval is None else np.sort(np.asarray(t_eval, float)))
    events: list[EventRecord] = []
    recent: deque[EventRecord] = deque()

    t = t0
    layout = ModeLayout(system, u0)  # the K, H blocks of every mode of the run (O(n) updates)
    if modes0 is None:
        start = np.sign(v0).astype(np.int8)
        decision = consistent_modes(system, t, y[:n], y[n:2 * n], y[2 * n:3 * n],
                                    ModeDynamics(system, start, y, controller, t,
                                                 layout=layout).pressure(t, y), start)
        modes = decision.modes
        counters["lcp_solves"] += decision.lcp_solves
    else:
        modes = np.asarray(modes0, dtype=np.int8)
    switches = _initial_switches(ModeDynamics(system, modes, y, controller, t, layout=layout),
                                 t, y)
    dyn = ModeDynamics(system, modes, y, controller, t, switches, layout=layout)
    force: NDArray | None = None  # the applied force at (t, y) when known
    last_dense: FullDense | None = None  # the step an event cut, to warm-start the next one
    rec.add(t, y, modes, dyn, forced=rec.t_eval is None or t in rec.t_eval)
    status, message = "success", ""
    stalls = 0
    h_last = first_step
    spacing = min(max_step, (t1 - t0) / 1000.0)
    min_step = 1e-12 * max(t1 - t0, 1.0)
    while t < t1:
        hit: tuple[float, NDArray] | None = None
        if dyn.all_stuck and controller is None:
            t_next, triggered = jump_all_stuck(dyn, t, y, t1, spacing)
            if triggered is None:
                rec.advance(dyn, None, t, t_next, y, modes)
                t = t_next
                break
            rec.advance(dyn, None, t, t_next, y, modes, save_end=False)
            hit = (t_next, triggered)
            y_event = y.copy()
        else:
            first = None if h_last is None else min(h_last, t1 - t)
            x_start = dyn.reduce(y)
            jac = _radau_jacobian(dyn, x_start.size, jacobian)
            solver = Radau(dyn.rhs, t, x_start, t1, rtol=rtol,
                           atol=dyn.reduced_atol(atol_full), max_step=max_step,
                           first_step=first, jac=jac)
            if not callable(jac):
                use_zero_jacobian(solver)
            elif controller is None:
                use_schur_complement(solver)
            if last_dense is not None and not callable(jac):
                # the fixed-point collocation (no Jacobian) needs a good start
                solver.sol = restart_interpolant(
                    last_dense, dyn, t, min(solver.h_abs, solver.max_step, t1 - t), x_start)
            last_dense = None
            if force is None:
                force = dyn.applied(t, y)[0]
            g_start = dyn.event_values(t, y, force[None, :])[0]
            collapsed = 0
            # elements slipping from rest are armed once they move clear of zero velocity,
            # switching functions restarted on the wrong side by rounding once they move clear
            ncol = g_start.size
            unarmed = np.zeros(ncol, bool)
            unarmed[:n] = (modes != STUCK) & (np.abs(y[2 * n:3 * n]) <= v_tol)
            v_off = np.concatenate([v_tol, np.zeros(ncol - n)])
            held = np.flatnonzero(dyn.switches != 0)
            wrong = held[g_start[2 * n + held] <= 0]
            v_off[2 * n + wrong] = 2.0 * np.abs(g_start[2 * n + wrong]) + 1e-300
            unarmed[2 * n + wrong] = True
            while True:
                t_a = solver.t
                solver.step()
                counters["steps"] += 1
                if solver.status == "failed":
                    status = "failed"
                    message = f"Radau failed at t = {solver.t:.9g} s: step size too small"
                    break
                if max_steps is not None and counters["steps"] >= max_steps:
                    status = "failed"
                    message = (f"step budget of {max_steps} Radau steps exhausted at "
                               f"t = {solver.t:.9g} s")
                    break
                collapsed = collapsed + 1 if solver.step_size < min_step else 0
                if collapsed > _MAX_COLLAPSED:
                    status = "failed"
                    message = (f"step size collapsed: {collapsed} steps below {min_step:.3g} s "
                               f"at t = {solver.t:.9g} s (a discontinuity the mode does not "
                               f"resolve, e.g. in the controller)")
                    break
                dense = FullDense(dyn, solver.dense_output(), force, g_start[:n])
                y_end = dyn.full(solver.y)
                located = locate_event(dyn, dense, t_a, solver.t, g_start,
                                       np.where(unarmed, v_off, 0.0), samples,
                                       max(event_tol, 4 * np.finfo(float).eps * abs(solver.t)))
                counters["event_evals"] += samples
                if located is None:
                    rec.advance(dyn, dense, t_a, solver.t, y_end, modes)
                    force = dyn.applied(solver.t, y_end)[0]
                    g_start = dyn.event_values(solver.t, y_end, force[None, :])[0]
                    unarmed &= g_start <= v_off
                    h_last = solver.step_size
                    if solver.status == "finished":
                        break
                    continue
                t_event, triggered, _ = located
                y_event = np.array(dense(t_event), dtype=float)
                rec.advance(dyn, dense, t_a, t_event, y_event, modes, save_end=False)
                # the plant: half the step Radau proposed, at least the cut step's length
                # (the fresh solver has no error history for its step control; the full
                # proposal cost more Newton iterations and accuracy, n = 2500: 18,816
                # right-hand sides and a 2.3e-8 m mean-slip error at rtol 1e-6 against
                # 13,987 and 1.0e-9 m; the cut step's length alone: 2385 steps, not 1357).
                # With a controller the cut step's length, as before: its loops' step
                # sequences (switching surfaces at 1e-21 m/s) are not re-validated here
                if controller is None:
                    h_last = max(t_event - t_a, 0.5 * solver.h_abs)
                elif t_event > t_a:
                    h_last = max(t_event - t_a, solver.step_size * 1e-3)
                hit = (t_event, triggered)
                last_dense = dense
                break
            counters["rhs_evals"] += solver.nfev
            counters["jac_evals"] += solver.njev
            counters["lu_decompositions"] += solver.nlu
            # Radau's fun closure refers to the solver (a reference cycle): drop its dense
            # Jacobian and factorisations now, not at the next cyclic collection (at
            # n = 2500 each segment held ~0.8 GB, 14 GB resident after a few events)
            solver.J = solver.LU_real = solver.LU_complex = None
            if status == "failed":
                break
            if hit is None:
                t = solver.t
                y = dyn.full(solver.y)
                break
        # ------------------------------------------------------------ event
        progress = hit[0] > t
        t, triggered_all = hit
        # the direction surfaces (columns n..2n-1) only restart the mode; the controller's
        # switching functions (columns 2n..) are decided after the plant's modes
        triggered = triggered_all[:n]
        crossed = np.flatnonzero(triggered_all[2 * n:])
        y = y_event
        slipping_hit = triggered & (modes != STUCK)
        # elements released at this very time (still at v = 0) stay released: without this,
        # a second event at the same time makes them stuck candidates again and the modes
        # cycle slip <-> stick without time advancing
        fresh = (modes != STUCK) & (y[2 * n:3 * n] == 0.0) & ~slipping_hit
        y[2 * n + np.flatnonzero(slipping_hit)] = 0.0
        force = dyn.applied(t, y)[0]
        decision = consistent_modes(system, t, y[:n], y[n:2 * n], y[2 * n:3 * n],
                                    dyn.pressure(t, y), modes,
                                    released=(triggered & (modes == STUCK)) | fresh,
                                    force=force)
        counters["lcp_solves"] += decision.lcp_solves
        new = decision.modes
        for i in np.flatnonzero(new != modes):
            record = EventRecord(time=float(t), element=int(i),
                                 transition=transition_name(int(modes[i]), int(new[i])),
                                 force=float(decision.friction[i]),
                                 threshold=float(decision.threshold[i]))
            events.append(record)
            recent.append(record)
        new_switches = switches.copy()
        jumped = np.zeros(0, int)
        if switches.size:
            # a held sign the event itself carried across its surface (a stuck element's
            # velocity set to 0 jumps x3 - r3 from above r3 to -r3) takes the new side's sign
            g_now = dyn.switching_values(t, y)[0]
            jumped = np.setdiff1d(np.flatnonzero((switches != 0) & (switches * g_now < 0)),
                                  crossed)
        if crossed.size or jumped.size:
            probe = ModeDynamics(system, new, y, controller, t, switches, layout=layout)
            for j in np.union1d(crossed, jumped):
                plus, minus = probe.surface_rates(t, y, int(j))
                new_switches[j] = (np.sign(g_now[j]) if j in jumped else
                                   switch_selection(plus, minus, switches[j],
                                                    can_slide=probe.uses_switches))
                if new_switches[j] != switches[j]:
                    record = EventRecord(time=float(t), element=int(j),
                                         transition=switch_name(int(new_switches[j])),
                                         force=plus, threshold=minus)
                    events.append(record)
                    recent.append(record)
                    counters["controller_switches"] += 1
                    counters["sliding"] += int(new_switches[j] == 0)
        counters["events"] = len(events)
        changed = np.any(new != modes) or not np.array_equal(new_switches, switches)
        stalls = 0 if progress or changed else stalls + 1
        switches = new_switches
        restarted = ModeDynamics(system, new, y, controller, t, switches, layout=layout,
                                 applied=force)
        if not np.array_equal(restarted.direction, dyn.direction):
            counters["switching_surfaces"] += 1
        modes, dyn = new, restarted
        rec.add(t, y, modes, dyn)
        while recent and recent[0].time < t - window:
            recent.popleft()
        if len(recent) > chatter_limit:
            status = "chattering"
            worst = Counter(_label(ev) for ev in recent).most_common(8)
            names = ", ".join(f"{i} ({c})" for i, c in worst)
            message = (f"chattering: {len(recent)} transitions within {window:.6g} s before "
                       f"t = {t:.9g} s (limit {chatter_limit}); elements (transitions): "
                       f"{names}")
            break
        if stalls > _MAX_STALLS:
            status = "chattering"
            names = ", ".join(str(i) for i in np.flatnonzero(triggered))
            message = (f"Zeno point: {stalls} events without progress at t = {t:.9g} s, "
                       f"elements {names} cross their switching surface again at once")
            break
        if len(events) >= max_events:
            status = "max_events"
            message = f"stopped after {len(events)} transitions at t = {t:.9g} s (max_events)"
            break
    return rec.result(events=events, counters=counters, wall_s=time.perf_counter() - wall0,
                      status=status, message=message, compile_s=compile_s)
