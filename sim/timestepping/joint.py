"""The joint implicit step of plant and controller, and the integrator's state between steps.

As the friction coefficients and thresholds of the plant's step (``sim.timestepping.step``),
the pressure is taken at the END of the step: with a controller the step is a joint implicit
step in which the fault pressure p1 at the end of the step solves p1 = Phi(p1), Phi = (plant
step with p1) -> (controller step, ``sim.closed_loop.controller_step``) -> commanded pressure,
by Newton's method on the q-dimensional residual R(p) = Phi(p) - p. R is piecewise smooth (the
stick/slip sets change with p) and very stiff (the controller's stiffness, ~1e10..1e12 Pa/m,
dwarfs K): the Jacobian is kept per step size and Broyden-updated along the Newton steps, and
recomputed by one-sided finite differences (an element of the generalized Jacobian of the
piece the iterate lies on) when a step with it does not contract the residual by
``_CONTRACTION``; a step with a fresh Jacobian is damped by halving until the max-norm of R
decreases (``_LINE_SEARCH``). Freezing the controller at the start of a step is unstable.

Energy terms (per step, exact for theta = 1/2, first-order otherwise):
friction work -P . v_theta, viscous h v_theta^T H v_theta, external h f_theta . v_theta,
pressure work h sum_i mu_i A_i (C_p p1)_i |v_theta,i|.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.closed_loop import Controller, ControllerStepFailure, PlantState, implicit_stepper
from sim.modes import has_switching_surfaces
from sim.system import FrictionSystem
from sim.timestepping.step import (
    LCPStarts,
    MechanicalStep,
    PreparedStep,
    StepFailure,
    max_abs,
    step_operator,
    theta_step,
)

__all__ = ["IntegratorState", "JointStepper", "StepIncrement"]


_LINE_SEARCH = 8
"""Halvings of the Newton step on the pressure before the step is rejected (a direction that
does not reduce the residual at 1/256 of its length crosses a jump of R: the sign of an
estimate's velocity held at the end of the step flips between pieces, and a shorter step h
is the way out)."""


_CONTRACTION = 0.25
"""A Newton step with a kept (not freshly computed) Jacobian is taken when it reduces the
max-norm of the pressure residual at least by this factor; otherwise the Jacobian is
recomputed at the current iterate."""


@dataclass
class IntegratorState:
    """The integrator's state at the end of an accepted step (what a checkpoint saves).

    Plant state, modes, Filippov direction, the discrete acceleration, controller states z,
    pressure and the last friction impulse; ``h_last`` the step that ended here and
    ``h_next`` the one the error control asked for next.
    """

    t: float
    slip: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    modes: NDArray[np.int8]
    direction: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    z: NDArray[np.float64]
    pressure: NDArray[np.float64] | None
    impulse: NDArray[np.float64]
    h_last: float
    h_next: float = 0.0
    off_ladder: int = 0
    """Accepted steps still to be taken off the step ladder (``OFF_LADDER_STEPS``)."""
    pressure_rate: NDArray[np.float64] | None = None
    rate: NDArray[np.float64] | None = None
    """(vector at t - vector at t - h_last) / h_last of the accepted step that ended here."""
    switching: NDArray[np.float64] | None = None
    """sign(g) of the controller's switching functions at t (``JointStepper.switching_signs``;
    None without them)."""

    def plant(self) -> PlantState:
        """The plant part (``sim.closed_loop.PlantState``) for the controller's step."""
        return PlantState(self.t, self.slip, self.u, self.v, self.direction, self.acceleration)

    def vector(self) -> NDArray[np.float64]:
        """(slip, u, v, z) concatenated: the vector the error control measures."""
        return np.concatenate([self.slip, self.u, self.v, self.z])


@dataclass
class StepIncrement:
    """Energy increments and events of an accepted (sub)step."""

    friction: float
    viscous: float
    external: float
    pressure: float
    static: NDArray[np.float64]
    impulse: NDArray[np.float64]
    h: float
    clamped: bool


class JointStepper:
    """The plant and the controller of one run stepped jointly over h (``joint_step``).

    The plant's theta step (``theta_step`` with the cached ``StepOperator``) under a trial
    end-of-step pressure, the controller's implicit step, and Newton's method on the
    pressure residual (module docstring); counts the work in ``counters``.
    """

    def __init__(self, system: FrictionSystem, controller: Controller | None, theta: float,
                 newton_tol: float, max_newton: int, counters: dict[str, int],
                 exact_slip: bool, step_matrices: str = "dense") -> None:
        self.system = system
        self.exact_slip = exact_slip
        self.controller = controller
        self.theta = theta
        self.op = step_operator(system.mass, system.stiffness, system.viscosity,
                                step_matrices=step_matrices)
        self.counters = counters
        self.newton_tol = newton_tol
        self.max_newton = max_newton
        sigma = float(np.max(system.normal_stress, initial=1.0))
        self.p_scale = max(sigma, 1e-300)
        self._jacobians: dict[tuple[float, float], NDArray] = {}
        self._controller_step = None if controller is None else implicit_stepper(controller)
        self._surfaces = has_switching_surfaces(controller)

    def switching_signs(self, st: IntegratorState) -> NDArray[np.float64] | None:
        """sign(g) of the controller's switching functions g (``sim.closed_loop``) at ``st``.

        The step resolves the law's sign terms within the step (no event), so a change of
        sign(g_j) between the two ends of an accepted step is a switch of the law the step
        went through (``counters["controller_switches"]``, the auto policy's rate).  None for
        a controller without switching functions.
        """
        if not self._surfaces:
            return None
        g = self.controller.switching_functions(st.t, st.slip, st.u, st.v, st.z)
        return np.sign(np.asarray(g, dtype=float))

    # ----------------------------------------------------------------- one plant step
    def prepare(self, st: IntegratorState, h: float) -> tuple[PreparedStep, NDArray | None]:
        """The plant's ``PreparedStep`` from ``st`` over h, and its LCP warm start."""
        sys_, theta = self.system, self.theta
        force = None
        if sys_.external_force is not None:
            force = (1.0 - theta) * sys_.external(st.t) + theta * sys_.external(st.t + h)
        prep = PreparedStep(self.op, h, theta, st.slip, st.u, st.v, force)
        guess = st.impulse * (h / st.h_last) if st.h_last > 0 else None
        return prep, guess

    def plant_step(self, st: IntegratorState, h: float, pressure: NDArray | None,
                   prepared: tuple[PreparedStep, NDArray | None] | None = None,
                   starts: LCPStarts | None = None) -> MechanicalStep:
        """The plant's theta step under ``pressure`` (``prepared`` from ``prepare``; the LCPs
        warm-started from ``starts``, an earlier evaluation's, else from the step's start)."""
        sys_ = self.system
        prep, guess = prepared if prepared is not None else self.prepare(st, h)
        strength = sys_.area * sys_.effective_stress(pressure)
        out = theta_step(self.op, h, self.theta, st.slip, st.u, st.v, st.modes, None,
                         sys_.friction, strength, impulse_guess=guess,
                         exact_slip=self.exact_slip, prepared=prep,
                         active_guess=-st.modes, starts=starts)
        self.counters["rhs_evals"] += 1
        self.counters["lcp_solves"] += out.lcp_solves
        self.counters["frozen_thresholds"] += int(not out.exact)
        return out

    def _state_from(self, st: IntegratorState, h: float, mech: MechanicalStep, z1: NDArray,
                    p1: NDArray | None) -> IntegratorState:
        rate = None if p1 is None else (p1 - st.pressure) / h
        return IntegratorState(t=st.t + h, slip=mech.slip, u=mech.u, v=mech.v,
                               modes=mech.modes, direction=mech.direction,
                               acceleration=(mech.v - st.v) / h, z=z1, pressure=p1,
                               impulse=mech.impulse, h_last=h, pressure_rate=rate)

    # ------------------------------------------------------------ one joint step
    def joint_step(self, st: IntegratorState, h: float) -> tuple[IntegratorState, StepIncrement]:
        """The plant and controller stepped jointly over h (Newton on the end pressure)."""
        ctrl = self.controller
        prepared = self.prepare(st, h)
        if ctrl is None:
            mech = self.plant_step(st, h, None, prepared)
            new = self._state_from(st, h, mech, st.z, None)
            return new, self._increment(st, new, mech, h, None)
        plant0 = st.plant()
        last: list[LCPStarts | None] = [None]

        def evaluate(p: NDArray) -> tuple[NDArray, MechanicalStep, NDArray]:
            mech = self.plant_step(st, h, p, prepared, last[0])
            last[0] = mech.starts
            plant1 = PlantState(st.t + h, mech.slip, mech.u, mech.v, mech.direction,
                                (mech.v - st.v) / h)
            try:
                z1, p_cmd = self._controller_step(st.t, h, self.theta, st.z, plant0, plant1, p)
            except ControllerStepFailure as exc:
                raise StepFailure(str(exc)) from None
            return np.asarray(p_cmd, dtype=float) - p, mech, np.asarray(z1, dtype=float)

        p = np.array(st.pressure, dtype=float)
        if st.pressure_rate is not None:
            # predictor: the pressure continues at the rate of the previous step
            p += h * st.pressure_rate
        R, mech, z1 = evaluate(p)
        tol = self.newton_tol * self.p_scale
        key = (float(h), self.theta)
        jac = self._jacobians.get(key)
        fresh = retried = False
        for _ in range(self.max_newton):
            size = max_abs(R)
            if size <= tol + 1e-14 * max_abs(p):
                break
            if jac is None:
                jac, fresh = self._fd_jacobian(evaluate, p, R, key), True
            try:
                dp = -np.linalg.solve(jac, R)
            except np.linalg.LinAlgError:
                if not fresh:
                    jac = None
                    continue
                raise StepFailure("joint plant-controller step: singular pressure Jacobian"
                                  ) from None
            self.counters["newton_iterations"] += 1
            if not fresh:
                # a Jacobian kept from an earlier iterate or step (same h): take its step
                # only if it contracts the residual, else recompute it here
                try:
                    R_new, mech_new, z_new = evaluate(p + dp)
                except StepFailure:
                    R_new = None
                if R_new is not None:
                    # Broyden's rank-one secant update keeps the kept Jacobian on this piece
                    updated = jac + np.outer(R_new - R - jac @ dp, dp) / float(dp @ dp)
                    if max_abs(R_new) <= _CONTRACTION * size:
                        jac = self._jacobians[key] = updated
                        p, R, mech, z1 = p + dp, R_new, mech_new, z_new
                        retried = False
                        continue
                    if not retried:
                        # one more try with the secant information of the failed step (the
                        # piece changed along dp) before a finite-difference Jacobian
                        jac, retried = updated, True
                        continue
                jac = None
                continue
            step = 1.0
            for _ in range(_LINE_SEARCH):
                R_new, mech_new, z_new = evaluate(p + step * dp)
                if max_abs(R_new) < (1.0 - 1e-4 * step) * size:
                    break
                step *= 0.5
            else:
                raise StepFailure(f"joint plant-controller step: no decrease of the pressure "
                                  f"residual along the Newton direction ({size:.3e} Pa)")
            p, R, mech, z1 = p + step * dp, R_new, mech_new, z_new
            fresh = False
        else:
            raise StepFailure(f"joint plant-controller step: Newton on the pressure did not "
                              f"converge (residual {max_abs(R):.3e} Pa)")
        new = self._state_from(st, h, mech, z1, p)
        return new, self._increment(st, new, mech, h, p)

    def _fd_jacobian(self, evaluate: Callable, p: NDArray, R: NDArray,
                     key: tuple[float, float]) -> NDArray:
        """One-sided finite-difference Jacobian of the residual at p, kept for this h."""
        q = p.size
        jac = np.empty((q, q))
        for j in range(q):
            dp = 1e-7 * (abs(p[j]) + 1e-3 * self.p_scale)
            pj = p.copy()
            pj[j] += dp
            jac[:, j] = (evaluate(pj)[0] - R) / dp
        self.counters["jac_evals"] += 1
        if len(self._jacobians) >= 8:
            self._jacobians.pop(next(iter(self._jacobians)))
        self._jacobians[key] = jac
        return jac

    def _increment(self, st: IntegratorState, new: IntegratorState, mech: MechanicalStep, h: float,
                   p: NDArray | None) -> StepIncrement:
        sys_ = self.system
        vt = mech.v_theta
        if sys_.external_force is None:
            external = 0.0
        else:
            f = (1.0 - self.theta) * sys_.external(st.t) + self.theta * sys_.external(new.t)
            external = float(h * f @ vt)
        pressure_work = 0.0
        clamped = False
        if p is not None:
            cp_p = sys_.element_pressure(p)
            clamped = bool(np.any(sys_.normal_stress - cp_p < 0.0))
            pressure_work = float(h * np.sum(sys_.friction.mu(mech.slip) * sys_.area
                                             * np.minimum(cp_p, sys_.normal_stress)
                                             * np.abs(vt)))
        return StepIncrement(friction=float(-mech.impulse @ vt),
                             viscous=float(h * vt @ (sys_.viscosity @ vt)),
                             external=external, pressure=pressure_work, static=mech.static,
                             impulse=mech.impulse, h=h, clamped=clamped)
