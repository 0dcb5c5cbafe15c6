"""The paper's control laws, reference, and high-gain observer, assembled into controllers.

Laws (shifted coordinates x1 = delta - delta*, x2 = u - u*, x3 = v; the plant runs in original
coordinates and the controller converts):

* eq. (p), Theorem 1:       p = -lambda_delta C_p^T x1 - lambda_v C_p^T |x3|
* eq. (pt), Theorem 2:      p = -lambda_delta C_p^T x1 - lambda_v C_p^T |x3 - r3|
                                - lambda_v C_p^T |r3| + lambda_xi C_p^T sign(x3) C_p xi
* eq. (pinfnom) + (pinf), Theorem 3: p_inf = p_bar_inf - mu_min C_p^T |x3|, the fault pressure
  then follows the actuator dynamics dp/dt = C_h (p_inf - p), eq. (actdyn);

with d(xi)/dt = C_t (r3 - x3), eq. (integral), C_t = (C_p^T C_p)^{-1} C_p^T, eq. (Ct), and
the reference r3 = rdot(t) g, r = d_max s^3 (10 - 15 s + 6 s^2), s = t / t_op, eq. (ref), with
g = C_p w for per-well references r_i = w_i r (``reference.well_weights``; g = 1 in the paper)
(held at r = d_max after t_op).  Each law is fed either by the true state or by the estimate
of the high-gain observer of eq. (observer) (appendix) built on the NOMINAL plant.

Decisions (documented in the report and ``docs/simulator.md``):

* sign(x3_i) at x3_i = 0 (a stuck element) is set-valued.  With sign(0) = 0 the integral term
  vanishes at rest and can never start the motion; the time-stepping controller uses the
  selection sign(x3_i) := the sign of the element's last motion, +1 (the loading direction of
  the paper's forward-loaded fault) before it has moved, kept as a controller state
  (``PassivityController``); the event-driven integrator passes its own Filippov direction
  (the sign of the force a stuck element carries).  Either makes the law continuous across
  stick <-> slip in one direction, so stick/slip is a switching surface of the plant only and
  the implicit step converges instead of chattering; a selection that followed the stuck
  force's sign inside the joint Newton flipped back and forth and left the residual without
  a root (``docs/paper_notes.md`` #28).  sign(x3 - r3) and sign(r3) use the ordinary sign
  (they multiply terms that vanish with their argument).
* eq. (pinfnom) needs d(p_bar)/dt, with dx3/dt inside it.  In the implicit step the held well
  pressure is the sampled-data form of eq. (pinfnom): the input that carries p_bar of eq.
  (ptnom) from the start of the step to its end (``ControlGains.sampled_well_pressure``), so
  no acceleration is needed and p - p_bar follows Theorem 3's error dynamics exactly.  In
  ``state_derivative`` (continuous-time right-hand side) dx3/dt is the nominal model's
  acceleration with stuck elements held (Filippov).  Within a step sign(x3) is held at its
  end-of-step value at both ends, as eq. (pinfnom) omits d sign(x3)/dt.
* A pressure that would make an element's effective stress sigma' - C_p p negative is applied
  clamped (the element becomes frictionless); the integrator counts such steps in the
  counter ``stress_clamped``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sim.closed_loop import Actuator, IntegralAction, PlantState
from sim.lcp import solve_box_lcp
from sim.system import FrictionSystem, shifted_origin
from sim.timestepping.products import LowRank
from sim.timestepping.step import LCPStarts, PreparedStep, step_operator, theta_step

if TYPE_CHECKING:
    from passivity_cert.model.parameters import ParameterSet

__all__ = [
    "LAWS",
    "ClosedLoop",
    "ControlGains",
    "HighGainObserver",
    "PassivityController",
    "build_closed_loop",
    "passivity_controller",
    "reference",
]

LAWS = ("regulation", "tracking", "actuated")


def reference(t: float, d_max: float, t_op: float) -> tuple[float, float, float]:
    """(r, rdot, rddot) of eq. (ref) at time t (s clipped to [0, 1])."""
    s = min(max(t / t_op, 0.0), 1.0)
    r = d_max * s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    if not 0.0 < t < t_op:
        return r, 0.0, 0.0
    rdot = d_max / t_op * 30.0 * s**2 * (1.0 - s) ** 2
    rddot = d_max / t_op**2 * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return r, rdot, rddot


def filippov_sign(x3: NDArray[np.float64], direction: NDArray[np.float64] | None
                  ) -> NDArray[np.float64]:
    """sign(x3) with the stuck-element selection (``direction``, default +1) at x3 = 0."""
    fallback = np.ones_like(x3) if direction is None else np.asarray(direction, dtype=float)
    return np.where(x3 != 0.0, np.sign(x3), fallback)


def held_abs(x: NDArray[np.float64], selection: NDArray[np.float64] | None
             ) -> NDArray[np.float64]:
    """|x| with sign(x) held at ``selection`` (+-1; 0 or None: the plain |x|).

    Inside a mode of the event-driven integrator the sign of a switching function is held
    fixed, so that |x| = s x is smooth up to the located crossing.
    """
    if selection is None:
        return np.abs(x)
    return np.where(selection != 0, selection * x, np.abs(x))


def held_sign(x: NDArray[np.float64], selection: NDArray[np.float64] | None
              ) -> NDArray[np.float64]:
    """sign(x), or the held selection (+-1, or 0: the Filippov sliding value) when given."""
    return np.sign(x) if selection is None else np.asarray(selection, dtype=float)


@dataclass(frozen=True, eq=False)
class ControlGains:
    """Everything the laws need: C_p, C_t, C_h, the gains, mu_min and the reference."""

    relation_matrix: NDArray[np.float64]
    integral: IntegralAction
    actuator: Actuator
    lambda_delta: float
    lambda_v: float
    lambda_xi: float
    mu_min: float
    d_max: float
    t_op: float
    element_reference: NDArray[np.float64]
    """g (n,): element i follows g_i r(t) (``ParameterSet.element_reference``)."""
    pump_bounds: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    """(well_pressure_min, well_pressure_max) when the pumps saturate (``actuation.saturate``)."""

    @classmethod
    def from_parameters(cls, params: ParameterSet) -> ControlGains:
        mu_min = params.mu_min
        if mu_min is None:
            mu_min = float(np.min(params.friction.mu_lower_bound() * params.area))
        return cls(relation_matrix=np.asarray(params.relation_matrix, dtype=float),
                   integral=IntegralAction.from_relation_matrix(params.relation_matrix),
                   actuator=Actuator(params.diffusion), lambda_delta=params.lambda_delta,
                   lambda_v=params.lambda_v, lambda_xi=params.lambda_xi, mu_min=mu_min,
                   d_max=params.d_max, t_op=params.t_op,
                   element_reference=params.element_reference,
                   pump_bounds=((params.well_pressure_min, params.well_pressure_max)
                                if params.saturate else None))

    def r3(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(r3, dr3/dt) = (rdot g, rddot g), the elements' reference rates (eq. ref)."""
        _, rdot, rddot = reference(t, self.d_max, self.t_op)
        return rdot * self.element_reference, rddot * self.element_reference

    def reference_increment(self, t0: float, t1: float) -> NDArray[np.float64]:
        """(r(t1) - r(t0)) g: the elements' reference slip over [t0, t1] (eq. ref)."""
        return ((reference(t1, self.d_max, self.t_op)[0] - reference(t0, self.d_max, self.t_op)[0])
                * self.element_reference)

    # ------------------------------------------------------------------ laws
    def regulation(self, x1: NDArray, x3: NDArray, *, abs3: NDArray | None = None
                   ) -> NDArray:
        """eq. (p); ``abs3`` replaces |x3| (held signs, ``held_abs``)."""
        cpt = self.relation_matrix.T
        abs3 = np.abs(x3) if abs3 is None else abs3
        return -self.lambda_delta * (cpt @ x1) - self.lambda_v * (cpt @ abs3)

    def tracking(self, t: float, x1: NDArray, x3: NDArray, xi: NDArray,
                 sign3: NDArray, *, sign_e: NDArray | None = None) -> NDArray:
        """eq. (pt) = (ptnom); ``sign_e`` holds sign(x3 - r3) (None: from the state)."""
        cp = self.relation_matrix
        r3, _ = self.r3(t)
        return (-self.lambda_delta * (cp.T @ x1)
                - self.lambda_v * (cp.T @ held_abs(x3 - r3, sign_e))
                - self.lambda_v * (cp.T @ np.abs(r3))
                + self.lambda_xi * (cp.T @ (sign3 * (cp @ xi))))

    def well_pressure(self, t: float, x1: NDArray, x3: NDArray, xi: NDArray, dx3: NDArray,
                      sign3: NDArray, *, sign_e: NDArray | None = None,
                      abs3: NDArray | None = None) -> NDArray:
        """eq. (pinfnom) + (pinf): p_inf = p_bar_inf - mu_min C_p^T |x3|.

        ``sign_e`` holds sign(x3 - r3) (0: the Filippov value on the sliding surface
        x3 = r3, where sign(e) de/dt = d|e|/dt = 0), ``abs3`` replaces |x3|.
        """
        cp = self.relation_matrix
        ch = self.actuator.diffusion
        r3, dr3 = self.r3(t)
        abs3 = np.abs(x3) if abs3 is None else abs3
        rate = (-self.lambda_delta * (cp.T @ abs3)
                - self.lambda_v * (cp.T @ (held_sign(x3 - r3, sign_e) * (dx3 - dr3)))
                - self.lambda_v * (cp.T @ (np.sign(r3) * dr3))
                + self.lambda_xi * (cp.T @ (sign3 * (cp @ self.integral.derivative(r3, x3)))))
        p_bar_inf = (self.tracking(t, x1, x3, xi, sign3, sign_e=sign_e)
                     + np.linalg.solve(ch, rate))
        return p_bar_inf - self.mu_min * (cp.T @ abs3)

    def pumped(self, p_inf: NDArray) -> NDArray:
        """The well pressure the pumps deliver for the law's command ``p_inf``.

        Clipped to [well_pressure_min, well_pressure_max] when the pumps saturate
        (``actuation.saturate``): the standard protection of an output feedback against the
        peaking of a high-gain observer (Khalil, Nonlinear Systems, 3rd ed., Sec. 14.5); else
        ``p_inf`` unchanged (the paper's law).
        """
        if self.pump_bounds is None:
            return p_inf
        return np.clip(p_inf, *self.pump_bounds)

    def sampled_well_pressure(self, h: float, p_bar0: NDArray, p_bar1: NDArray,
                              x3: NDArray) -> NDArray:
        """eq. (pinfnom) + (pinf) for a well pressure held over a step of h (sampled data).

        ``p_bar_inf = p_bar + C_h^{-1} d(p_bar)/dt`` (eq. pinfnom) is the input under which the
        actuator (actdyn) reproduces p_bar exactly.  Held over [t0, t0 + h], the input that
        does so is ``(I - E)^{-1} (p_bar1 - E p_bar0)``, E = expm(-C_h h)
        (:meth:`~sim.closed_loop.Actuator.held_input`), with ``p_bar0``, ``p_bar1`` eq.
        (ptnom) at the two ends of the step with sign(x3) held at its end value (the
        law omits d sign(x3)/dt); eq. (pinf) adds ``-mu_min C_p^T |x3|`` at the end.
        The difference from ``well_pressure`` evaluated at one point is O(h d^2 p_bar/dt^2),
        which lambda_xi C_p^T C_p amplifies into tens of MPa of p - p_bar at h ~ 1e4 s
        (``docs/paper_notes.md`` #28); with this form p - p_bar obeys the discrete form of
        dp~/dt = C_h (p~_inf - p~) exactly.
        """
        cp = self.relation_matrix
        return (self.actuator.held_input(p_bar0, p_bar1, h)
                - self.mu_min * (cp.T @ np.abs(x3)))

    def sampled_command(self, h: float, p0: NDArray, p_bar0: NDArray, p_bar1: NDArray,
                        x3: NDArray) -> NDArray:
        """The law's well pressure over a step of h, before the pumps (:meth:`pumped`).

        Unsaturated pumps: :meth:`sampled_well_pressure` from p_bar0 (eq. pinfnom + pinf).
        Saturating pumps (``pump_bounds``): the same from the actuator's own state ``p0``
        instead of p_bar0, an anti-windup: while the pumps sit at a bound p lags p_bar, and
        this command brings p back onto p_bar at the end of the first step that does not
        saturate (deadbeat on p - p_bar; identical to eq. pinfnom once p = p_bar), where eq.
        (pinfnom) alone would let the lag decay at the actuator's 40-day rate.
        """
        start = p_bar0 if self.pump_bounds is None else p0
        return self.sampled_well_pressure(h, start, p_bar1, x3)


class HighGainObserver:
    """The high-gain observer of eq. (observer) on the nominal plant (M0, K0, H0).

    ``nominal`` is that plant (``FrictionSystem.from_parameters(params, nominal=True)``, built
    once by ``build_closed_loop``).

    States xhat = (xhat1, xhat2, xhat3) in shifted coordinates.  Its friction is the nominal
    set-valued friction in xhat3, so it is stepped with the same exact complementarity step
    as the plant (``sim.timestepping.step.theta_step``) with output injection:
    ``d xhat2/dt = xhat3 + lambda1 L1 (y_m - C_m xhat3)`` and
    ``M0 d xhat3/dt = -K0 xhat2 - H0 xhat3 - (F_r(xhat) - F_s*) + M0 lambda2 L2 (y_m - C_m xhat3)``,
    lambda1 = 1 / epsilon, lambda2 = 1 / epsilon^2, y_m = C_m x3 (+ ``sensor_noise(t)``, an
    (m,) measurement noise, when given).
    The step runs inside the joint plant-controller Newton on the pressure, so its
    slip-dependent thresholds are taken at the slip of the predictor LCP (``exact_slip=False``
    of ``theta_step``: a continuous function of the pressure; see ``exact_slip`` of
    ``sim.timestepping.integrate``).
    """

    def __init__(self, params: ParameterSet, nominal: FrictionSystem,
                 sensor_noise: Callable[[float], NDArray[np.float64]] | None = None,
                 step_matrices: str = "dense") -> None:
        if params.L1 is None or params.L2 is None:
            raise ValueError("observer: the parameter set has no gains observer.L1, observer.L2 "
                             "(n x m); design them first (passivity_cert.checks.observer)")
        self.nominal = nominal
        self.n = params.n
        self.output = np.asarray(params.output, dtype=float)
        self.sensor_noise = sensor_noise
        self.lambda1 = 1.0 / params.epsilon
        self.lambda2 = 1.0 / params.epsilon**2
        self.L1 = np.asarray(params.L1, dtype=float)
        self.L2 = np.asarray(params.L2, dtype=float)
        self.slip_star = np.asarray(params.initial_slip, dtype=float)
        self.load = np.asarray(params.equilibrium_friction, dtype=float)
        m0 = self.nominal.mass
        self.injection_v = self.lambda2 * (m0 @ self.L2)
        coupling = LowRank(self.L1, self.output, -self.lambda1) if np.any(self.L1) else None
        self.op = step_operator(m0, self.nominal.stiffness, self.nominal.viscosity, coupling,
                                LowRank(self.injection_v, self.output), step_matrices)
        self._impulse: NDArray[np.float64] | None = None
        self._starts: LCPStarts | None = None
        self._prep_key: tuple | None = None
        self._prep: tuple | None = None

    def measurement(self, t: float, v: NDArray) -> NDArray[np.float64]:
        """y_m = C_m v at time t, plus the sensor noise when the observer has one."""
        y = self.output @ np.asarray(v, dtype=float)
        return y if self.sensor_noise is None else y + self.sensor_noise(t)

    def step(self, h: float, theta: float, xhat0: NDArray, y_theta: NDArray,
             pressure: NDArray, direction_guess: NDArray | None = None):
        """One implicit step; returns the ``MechanicalStep`` of the estimate (shifted u, v).

        The part of the step that depends on neither the pressure nor the measurement (the
        joint Newton changes only those) is prepared once per (h, theta, xhat0); the output
        injection enters it linearly, through ``W M0 lambda2 L2`` kept with it.
        """
        n = self.n
        x1, x2, x3 = xhat0[:n], xhat0[n:2 * n], xhat0[2 * n:]
        prep, inject = self._prepared(h, theta, xhat0)
        y_theta = np.asarray(y_theta, dtype=float)
        nominal = self.nominal
        strength = nominal.area * nominal.effective_stress(pressure)
        modes0 = np.sign(x3).astype(np.int8)
        if np.any(self.L1):
            drift = self.lambda1 * (self.L1 @ y_theta)
            out = theta_step(self.op, h, theta, x1 + self.slip_star, x2, x3, modes0,
                             self.load + self.injection_v @ y_theta, nominal.friction,
                             strength, impulse_guess=self._impulse, drift=drift,
                             exact_slip=False, starts=self._starts)
        else:
            out = theta_step(self.op, h, theta, prep.slip0, x2, x3, modes0, None,
                             nominal.friction, strength, impulse_guess=self._impulse,
                             exact_slip=False, prepared=prep,
                             extra_rhs=h * (self.injection_v @ y_theta),
                             extra_free=inject @ y_theta,
                             active_guess=-modes0, starts=self._starts)
        self._impulse = out.impulse
        self._starts = out.starts
        return out

    def _prepared(self, h: float, theta: float, xhat0: NDArray):
        """(PreparedStep with the constant load, h W injection_v) for this (h, theta, xhat0)."""
        key = self._prep_key
        if (key is not None and key[0] == h and key[1] == theta
                and np.array_equal(key[2], xhat0)):
            return self._prep
        n = self.n
        prep = PreparedStep(self.op, h, theta, xhat0[:n] + self.slip_star, xhat0[n:2 * n],
                            xhat0[2 * n:], self.load)
        self._prep = (prep, h * (prep.W @ self.injection_v))
        self._prep_key = (h, theta, np.array(xhat0, dtype=float))
        self._starts = None
        return self._prep

    def derivative(self, xhat: NDArray, y: NDArray, pressure: NDArray,
                   modes: NDArray | None = None) -> NDArray:
        """Right-hand side of eq. (observer), stuck estimates held (Filippov, exact LCP).

        ``modes`` (n,) holds the friction sign of each estimate (+-1 slipping, 0 stuck:
        held by the LCP); None takes it from sign(xhat3).
        """
        n = self.n
        x1, x2, x3 = xhat[:n], xhat[n:2 * n], xhat[2 * n:]
        e = y - self.output @ x3
        nominal = self.nominal
        force = (-nominal.stiffness @ x2 - nominal.viscosity @ x3 + self.load
                 + self.injection_v @ e)
        acc = held_acceleration(nominal, x1 + self.slip_star, x3, force, pressure, modes)
        return np.concatenate([held_abs(x3, modes), x3 + self.lambda1 * (self.L1 @ e), acc])


def held_acceleration(system: FrictionSystem, slip: NDArray, v: NDArray, force: NDArray,
                      pressure: NDArray | None, modes: NDArray | None = None) -> NDArray:
    """dv/dt = M^{-1}(force - F_r) with the friction of eq. (Fr) (Filippov at v_i = 0).

    Slipping elements get the kinetic friction; elements with v_i = 0 stay stuck when the
    force they need is within the static threshold (box LCP at acceleration level).
    ``modes`` (n,) overrides the stick/slip split and the friction signs (+-1 slipping in
    that direction, 0 stuck) instead of taking them from v.
    """
    kinetic = system.kinetic_friction(slip, pressure)
    minv = system.mass_inverse
    direction = np.sign(v) if modes is None else np.asarray(modes, dtype=float)
    slipping = direction != 0.0
    base = force - np.where(slipping, direction * kinetic, 0.0)
    stuck = ~slipping
    if not stuck.any():
        return minv @ base
    idx = np.flatnonzero(stuck)
    bound = system.slip_threshold(slip, pressure)[idx]
    free_acc = minv @ base
    res = solve_box_lcp(minv[np.ix_(idx, idx)], free_acc[idx], -bound, bound)
    reaction = np.zeros_like(v)
    reaction[idx] = res.lam
    acc = free_acc + minv @ reaction
    acc[idx[res.active == 0]] = 0.0
    return acc


@dataclass(eq=False)
class PassivityController:
    """A paper controller: law (eq. p, pt or pinf) fed by the true state or the observer.

    States z = [xhat (3n) if observer] + [xi (q) unless law == "regulation"]
    + [p (q) if law == "actuated"] + [sel (n) unless law == "regulation"].  ``sel`` is the
    selection of sign(x3) (of the estimate with the observer) the laws use at an element at
    rest: the sign of its last motion, +1 (the loading direction) before it has moved; it
    changes only when the element moves, so that within a step it is fixed by the state at
    the start (eq. pinfnom omits d sign(x3)/dt) and a run can be replayed exactly from the
    saved states.  It is excluded from the error control (``state_scale`` = inf).
    Implements ``sim.closed_loop.ImplicitController``.
    """

    gains: ControlGains
    law: str
    origin: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    observer: HighGainObserver | None = None
    n: int = 0
    nominal: FrictionSystem | None = None
    load: NDArray[np.float64] | None = None
    state_scale: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    initial_estimate: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f"law: expected one of {LAWS}, got {self.law!r}")
        q = self.gains.relation_matrix.shape[1]
        self.q = q
        self._obs = 3 * self.n if self.observer is not None else 0
        self._xi = q if self.law != "regulation" else 0
        self._p = q if self.law == "actuated" else 0
        self._sel = self.n if self.law != "regulation" else 0
        self.n_states = self._obs + self._xi + self._p + self._sel

    # ------------------------------------------------------------- plumbing
    def initial_state(self) -> NDArray[np.float64]:
        """xhat(0) = 0 (shifted; ``initial_estimate`` when given), xi(0) = 0, p(0) = 0
        (Assumption A1 and the paper's run); the sign selection +1 (the loading direction)."""
        z = np.zeros(self.n_states)
        if self.initial_estimate is not None:
            z[:self._obs] = self.initial_estimate
        z[self.n_states - self._sel:] = 1.0
        return z

    def state_spaces(self) -> tuple[tuple[str, int], ...]:
        """The blocks of z in order, each as (index space, size): ``"element"`` (n) for xhat1,
        xhat2, xhat3 and sel, ``"well"`` (q) for xi and p (what ``sim.mirror_loop`` folds and
        expands)."""
        blocks = ([("element", self.n)] * 3 if self._obs else []) + (
            [("well", self.q)] if self._xi else []) + ([("well", self.q)] if self._p else []) + (
            [("element", self.n)] if self._sel else [])
        return tuple(blocks)

    def _split(self, z: NDArray) -> tuple[NDArray | None, NDArray | None, NDArray | None,
                                          NDArray | None]:
        """(xhat, xi, p, sel), None for what the controller does not have."""
        o, x, q = self._obs, self._xi, self._p
        xhat = z[:o] if o else None
        xi = z[o:o + x] if x else None
        p = z[o + x:o + x + q] if q else None
        sel = z[o + x + q:] if self._sel else None
        return xhat, xi, p, sel

    def _shifted(self, slip: NDArray, u: NDArray) -> tuple[NDArray, NDArray]:
        return np.asarray(slip) - self.origin[0], np.asarray(u) - self.origin[1]

    def _command(self, t: float, x1: NDArray, x3: NDArray, xi: NDArray | None,
                 dx3: NDArray, sign3: NDArray, sign_e: NDArray | None = None,
                 abs3: NDArray | None = None) -> NDArray:
        """The law's output: p (regulation, tracking) or p_inf (actuated)."""
        g = self.gains
        if self.law == "regulation":
            return g.regulation(x1, x3, abs3=abs3)
        if self.law == "tracking":
            return g.tracking(t, x1, x3, xi, sign3, sign_e=sign_e)
        return g.pumped(g.well_pressure(t, x1, x3, xi, dx3, sign3, sign_e=sign_e, abs3=abs3))

    # ----------------------------------------------------- switching surfaces
    @property
    def n_surfaces(self) -> int:
        """Number of switching functions (``switching_functions``)."""
        e = self.n if self.law != "regulation" else 0
        return (self.n if self.observer is not None else 0) + e

    def switching_functions(self, t: float, slip: NDArray, u: NDArray, v: NDArray,
                            z: NDArray) -> NDArray[np.float64]:
        """The closed loop's discontinuities inside the controller (``sim.closed_loop``).

        Full state: x3_i - r3 (sign(x3 - r3) of eq. pinfnom, |x3 - r3| of eq. pt), none for
        the regulation law.  With the observer: first xhat3_i (the observer's own friction
        sign(xhat3_i) and the laws' sign/|.| of xhat3), then xhat3_i - r3 (tracking,
        actuated).
        """
        r3, _ = self.gains.r3(t)
        parts = []
        if self.observer is not None:
            x3 = np.asarray(z, dtype=float)[2 * self.n:3 * self.n]
            parts.append(x3)
        else:
            x3 = np.asarray(v, dtype=float)
        if self.law != "regulation":
            parts.append(x3 - r3)
        return np.concatenate(parts) if parts else np.zeros(0)

    def _selections(self, switches: NDArray | None) -> tuple[NDArray | None, NDArray | None]:
        """(held signs of xhat3 or None, held signs of x3 - r3 or None)."""
        if switches is None:
            return None, None
        s = np.asarray(switches, dtype=float)
        o = self.n if self.observer is not None else 0
        return (s[:o] if o else None), (s[o:] if self.law != "regulation" else None)

    def _estimate(self, slip: NDArray, u: NDArray, v: NDArray, xhat: NDArray | None,
                  direction: NDArray | None, s_v: NDArray | None, sel: NDArray | None
                  ) -> tuple[NDArray, NDArray, NDArray, NDArray | None]:
        """(x1, x3, sign(x3), |x3| or None) fed to the law (estimate or true state).

        At rest sign(x3) is the event-driven integrator's Filippov ``direction`` when given,
        else the stored selection ``sel``.
        """
        if xhat is not None:
            n = self.n
            x1, x3 = xhat[:n], xhat[2 * n:]
            if s_v is None:
                return x1, x3, filippov_sign(x3, sel), None
            # a held (sliding) estimate keeps the stuck selection of ``filippov_sign``
            rest = np.ones(n) if sel is None else sel
            return x1, x3, np.where(s_v != 0, s_v, rest), held_abs(x3, s_v)
        x1, _ = self._shifted(slip, u)
        x3 = np.asarray(v, dtype=float)
        return x1, x3, filippov_sign(x3, direction if direction is not None else sel), None

    # ------------------------------------------------------ Controller API
    def pressure(self, t: float, slip: NDArray, u: NDArray, v: NDArray, z: NDArray, *,
                 direction: NDArray | None = None,
                 switches: NDArray | None = None) -> NDArray[np.float64]:
        """The fault pressure p (actuated: the actuator state; else the law).

        ``switches`` holds the signs of ``switching_functions`` (event-driven integrator).
        """
        xhat, xi, p, sel = self._split(np.asarray(z, dtype=float))
        if p is not None:
            return p.copy()
        s_v, s_e = self._selections(switches)
        x1, x3, sign3, abs3 = self._estimate(slip, u, v, xhat, direction, s_v, sel)
        return self._law_pressure(t, x1, x3, xi, sign3, s_e, abs3)

    def _law_pressure(self, t: float, x1: NDArray, x3: NDArray, xi: NDArray | None,
                      sign3: NDArray, s_e: NDArray | None, abs3: NDArray | None) -> NDArray:
        """p of eq. (p) or (pt) from the (estimated) state (no actuator)."""
        return self._command(t, x1, x3, xi, np.zeros_like(x3), sign3, s_e, abs3)

    def state_derivative(self, t: float, slip: NDArray, u: NDArray, v: NDArray, z: NDArray, *,
                         direction: NDArray | None = None,
                         switches: NDArray | None = None) -> NDArray[np.float64]:
        """dz/dt in continuous time (observer with held stuck estimates)."""
        z = np.asarray(z, dtype=float)
        xhat, xi, p, sel = self._split(z)
        v = np.asarray(v, dtype=float)
        s_v, s_e = self._selections(switches)
        x1, x3, sign3, abs3 = self._estimate(slip, u, v, xhat, direction, s_v, sel)
        p_fault = p.copy() if p is not None else self._law_pressure(t, x1, x3, xi, sign3, s_e,
                                                                   abs3)
        parts = []
        if xhat is not None:
            y = self.observer.measurement(t, v)
            dxhat = self.observer.derivative(xhat, y, p_fault, s_v)
            parts.append(dxhat)
            dx3 = dxhat[2 * self.n:]
        elif p is not None:
            _, x2 = self._shifted(slip, u)
            nominal = self.nominal
            force = -nominal.stiffness @ x2 - nominal.viscosity @ v + self.load
            dx3 = held_acceleration(nominal, np.asarray(slip), v, force, p_fault)
        else:
            dx3 = np.zeros_like(v)
        r3, _ = self.gains.r3(t)
        if xi is not None:
            parts.append(self.gains.integral.derivative(r3, x3))
        if p is not None:
            p_inf = self._command(t, x1, x3, xi, dx3, sign3, s_e, abs3)
            parts.append(self.gains.actuator.derivative(p, p_inf))
        if sel is not None:
            parts.append(np.zeros(self.n))
        return np.concatenate(parts) if parts else np.zeros(0)

    def implicit_step(self, t0: float, h: float, theta: float, z0: NDArray,
                      plant0: PlantState, plant1: PlantState, pressure1: NDArray
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint implicit step of observer, integral and actuator with the plant's step.

        The actuated law is applied in its sampled-data form
        (:meth:`ControlGains.sampled_well_pressure`): the held p_inf carries p_bar of eq.
        (ptnom) from its value at the start of the step to its value at the end, so that
        p - p_bar obeys the discrete form of Theorem 3's error dynamics exactly.  As in eq.
        (pinfnom) ("the time derivative of sign(x3) is equal to zero"), sign(x3) is held at
        its end-of-step value at both ends: where it flips, p_bar jumps and p - p_bar with
        it, then decays through the actuator (``docs/paper_notes.md`` #28).  At rest it is
        the stored selection (the sign of the last motion), fixed by z0.
        """
        z0 = np.asarray(z0, dtype=float)
        xhat0, xi0, p0, sel0 = self._split(z0)
        t1 = t0 + h
        n = self.n
        parts = []
        if xhat0 is not None:
            y_theta = self.observer.measurement(t0 + theta * h,
                                                (1.0 - theta) * plant0.v + theta * plant1.v)
            est = self.observer.step(h, theta, xhat0, y_theta, pressure1)
            x1_0, x3_0 = xhat0[:n], xhat0[2 * n:]
            x1 = est.slip - self.observer.slip_star
            x3 = est.v
            x3_theta = est.v_theta
            parts.append(np.concatenate([x1, est.u, x3]))
        else:
            x1_0, _ = self._shifted(plant0.slip, plant0.u)
            x3_0 = plant0.v
            x1, _ = self._shifted(plant1.slip, plant1.u)
            x3 = plant1.v
            x3_theta = (1.0 - theta) * plant0.v + theta * plant1.v
        sign3 = filippov_sign(x3, sel0)
        g = self.gains
        xi1 = None
        if xi0 is not None:
            xi1 = g.integral.step(xi0, g.reference_increment(t0, t1), x3_theta, h)
            parts.append(xi1)
        if p0 is None:
            command = self._command(t1, x1, x3, xi1, np.zeros_like(x3), sign3)
            if sel0 is not None:
                parts.append(sign3)
            return np.concatenate(parts) if parts else np.zeros(0), command
        # sign(x3) held at its end-of-step value: eq. (pinfnom) omits its derivative
        p_bar0 = g.tracking(t0, x1_0, x3_0, xi0, sign3)
        p_bar1 = g.tracking(t1, x1, x3, xi1, sign3)
        p1 = g.actuator.step(p0, g.pumped(g.sampled_command(h, p0, p_bar0, p_bar1, x3)), h)
        parts += [p1, sign3]
        return np.concatenate(parts), p1


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The paper's closed loop of one parameter set, built in one pass (``build_closed_loop``).

    Attributes
    ----------
    plant : the true plant (eq. original), ``FrictionSystem.from_parameters(params)``
    estimate : the nominal model (M0, K0, H0) the observer and the actuated law's dx3/dt use
    controller : the law fed by the true state or the observer's estimate
    actuator : the actuator dynamics of eq. (actdyn) (``controller.gains.actuator``)
    initial_state : (delta*, u*, v* = 0) in original coordinates: x(0) = 0 of Assumption A1
        (``sim.system.shifted_origin``), also the controller's shift
    step_matrices : how the observer's step operator holds W (``STEP_MATRICES``); pass it to
        ``sim.timestepping.integrate`` for the plant's
    step_matrices_reason : why (``sim.mirror_loop.mirrored_closed_loop``'s choice)
    """

    plant: FrictionSystem
    estimate: FrictionSystem
    controller: PassivityController
    actuator: Actuator
    initial_state: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    step_matrices: str = "dense"
    step_matrices_reason: str = "asked for"


def build_closed_loop(params: ParameterSet, law: str = "actuated", *,
                      observer: bool = False,
                      initial_estimate: NDArray[np.float64] | None = None,
                      sensor_noise: Callable[[float], NDArray[np.float64]] | None = None,
                      pressure_scale: float | None = None,
                      step_matrices: str = "dense") -> ClosedLoop:
    """The plant, nominal model, controller and actuator of a parameter set, in one place.

    Parameters
    ----------
    params : ParameterSet
    law : "regulation" (eq. p, Theorem 1), "tracking" (eq. pt, Theorem 2) or "actuated"
        (eqs. pinfnom + pinf with the actuator of eq. actdyn, Theorem 3)
    observer : feed the law with the high-gain observer's estimate (eq. observer) instead of
        the true state
    initial_estimate : xhat(0) (3n,), shifted coordinates (observer only; default 0)
    sensor_noise : ``t -> (m,)`` noise added to the observer's measurement y_m = C_m x3
        (observer only; default none)
    pressure_scale : the scale (Pa) of the fault pressure's error tolerance, ``atol
        ["controller"]`` times it (default max K_ii; the folded loop of ``sim.mirror_loop``
        passes the full loop's, so that both control the same error)
    step_matrices : ``"dense"`` or ``"krylov"`` (``sim.timestepping.step.step_operator``):
        the observer's step matrices as arrays or as products

    Returns
    -------
    ClosedLoop
        Each of plant, nominal model and shifted origin built once from ``params`` and shared
        by everything that needs it.
    """
    if not observer and (initial_estimate is not None or sensor_noise is not None):
        raise ValueError("initial_estimate, sensor_noise: only an observer-fed law has them")
    if initial_estimate is not None and np.shape(initial_estimate) != (3 * params.n,):
        raise ValueError(f"initial_estimate: expected shape ({3 * params.n},), got "
                         f"{np.shape(initial_estimate)}")
    plant = FrictionSystem.from_parameters(params)
    estimate = FrictionSystem.from_parameters(params, nominal=True)
    origin = shifted_origin(params)
    gains = ControlGains.from_parameters(params)
    n, q = params.n, params.q
    k_scale = (float(np.max(np.diag(params.stiffness))) if pressure_scale is None
               else float(pressure_scale))
    scale = ([np.ones(3 * n)] if observer else []) + (
        [np.ones(q)] if law != "regulation" else []) + (
        [np.full(q, k_scale)] if law == "actuated" else []) + (
        [np.full(n, np.inf)] if law != "regulation" else [])
    controller = PassivityController(
        gains=gains, law=law, origin=origin,
        observer=(HighGainObserver(params, estimate, sensor_noise, step_matrices)
                  if observer else None), n=n,
        nominal=estimate, load=np.asarray(params.equilibrium_friction, dtype=float),
        state_scale=np.concatenate(scale) if scale else np.zeros(0),
        initial_estimate=None if initial_estimate is None else np.array(initial_estimate,
                                                                        dtype=float))
    return ClosedLoop(plant=plant, estimate=estimate, controller=controller,
                      actuator=gains.actuator, initial_state=origin, step_matrices=step_matrices)


def passivity_controller(params: ParameterSet, law: str = "actuated", *,
                         observer: bool = False) -> PassivityController:
    """The paper's controller for a parameter set (``build_closed_loop(...).controller``).

    Parameters
    ----------
    params : ParameterSet
    law : "regulation" (eq. p, Theorem 1), "tracking" (eq. pt, Theorem 2) or "actuated"
        (eqs. pinfnom + pinf with the actuator of eq. actdyn, Theorem 3)
    observer : feed the law with the high-gain observer's estimate (eq. observer) instead of
        the true state
    """
    return build_closed_loop(params, law, observer=observer).controller
