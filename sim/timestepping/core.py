"""The time-stepping integrator: ``integrate``, the driver of one run.

Moreau-Jean theta time-stepping of eq. (original) with the set-valued friction of eq. (Fr)
solved exactly at each step (``sim.timestepping.step``), the controller stepped jointly with
the plant (``sim.timestepping.joint``), adaptive or fixed steps (``sim.timestepping.control``),
the accepted steps recorded (``sim.timestepping.recorder``) and checkpointed
(``sim.timestepping.checkpoint``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim._threads import single_threaded
from sim.closed_loop import Controller
from sim.lcp import warm_up
from sim.mode_set import consistent_modes
from sim.result import SimulationResult, empty_counters
from sim.system import FrictionSystem
from sim.timestepping.checkpoint import CheckpointWriter, load_checkpoint
from sim.timestepping.control import (
    OFF_LADDER_STEPS,
    default_atol,
    doubling_step,
    embedded_step,
    error_weights,
    step_size,
)
from sim.timestepping.joint import IntegratorState, JointStepper
from sim.timestepping.recorder import (
    Recorder,
    SwitchingWindow,
    build_result,
    log_events,
    progress_bar,
    record,
)
from sim.timestepping.step import MODAL_MIN_N, StepFailure

__all__ = ["integrate"]


def integrate(system: FrictionSystem, t_span: tuple[float, float],
              x0: Sequence[ArrayLike], controller: Controller | None = None, *,
              rtol: float = 1e-3, atol: float | Mapping[str, float] | None = None,
              h0: float | None = None, h_min: float = 1e-9, h_max: float | None = None,
              theta: float = 1.0, fixed_step: float | None = None,
              t_eval: ArrayLike | None = None, max_slip_step: float | None = None,
              max_steps: int = 10_000_000, newton_tol: float = 1e-7, max_newton: int = 25,
              exact_slip: bool | None = None, progress: bool = False,
              checkpoint: object | None = None, resume: str | Path | None = None,
              stop: Callable[[float, NDArray, NDArray, NDArray, NDArray], str | None]
              | None = None,
              hand_back: tuple[float, float] | None = None,
              step_matrices: str = "dense") -> SimulationResult:
    """Integrate eq. (original) with exact set-valued friction by Moreau-Jean theta time-stepping.

    Parameters
    ----------
    system : FrictionSystem
    t_span : (t0, t1)
    x0 : (slip, displacement, velocity), each (n,) (original coordinates)
    controller : Controller or None
        Its states are stepped jointly and implicitly with the plant (``controller_step``).
    rtol, atol : error tolerances of the step control; ``atol`` a float or a mapping with keys slip,
        displacement, velocity, controller (the last multiplied by ``controller.state_scale``
        when the controller has one; keys left out take the displacement value, or the
        default); None (default): ``default_atol`` = 1e-9 rtol times the problem's length and
        velocity scales, which resolves nucleation from rest
    h0, h_min, h_max : initial, smallest and largest step (h_max default (t1 - t0) / 10); from
        ``MODAL_MIN_N`` elements on, the adaptive steps after h0 lie on the ladder
        h_max 2^(-k/2) (``step_size``: the step operator of each step size is built once),
        except for ``OFF_LADDER_STEPS`` accepted steps after a failed joint step
    theta : 1 = implicit Euler (L-stable, default), 1/2 = Siconos's choice (energy-exact)
    fixed_step : h for fixed steps (no error control), the Siconos setting
    t_eval : times to save (linear interpolation between accepted steps, modes of the step
        ending at or after each time); None saves every accepted step
    max_slip_step : optional limit on the slip of any element in one step (m)
    max_steps : safety limit on accepted steps (status "failed" beyond it)
    newton_tol, max_newton : joint-step Newton tolerance (relative to max sigma') and budget.
        The applied pressure is resolved to ``newton_tol * max sigma'`` (7.5 Pa on the paper
        fault at the default): pressure effects below that, e.g. of elements creeping at
        1e-10 m/s under eq. (p), are not resolved (docs/simulator.md, cross-check (b)).
    exact_slip : slip-dependent thresholds solved exactly at the end of each step (active-set
        Newton, ``theta_step``) or taken at the slip of a predictor LCP pass.  None (default):
        exact without a controller, predictor with one: inside the joint step the plant step
        must be a continuous function of the pressure, and with strong weakening at large h
        the exact step at fixed pressure is not unique (the controller makes the joint step
        well posed, not the plant alone), so switching between its solutions broke the Newton
        on the pressure.  The step's error estimate controls the lag.
    progress : show a tqdm progress bar on stderr
    checkpoint : ``sim.timestepping.checkpoint.CheckpointPolicy`` (write periodic
        checkpoints) or None
    resume : a checkpoint file to continue from (the other arguments must match the run)
    stop : terminal monitor ``stop(t, slip, u, v, z) -> reason or None``, called after every
        accepted step (original coordinates, z the controller state); a reason ends the run
        there with status ``"stopped"`` and the reason as message (e.g. an estimate error past
        a threshold, where continuing would only crawl)
    hand_back : (interval, rate) or None: end the run early, status "success", at the first
        accepted step at least ``interval`` s after t0 whose last ``interval`` s held no
        switch of the controller's switching functions and fewer than ``rate x interval``
        plant transitions (``sim.timestepping.recorder.SwitchingWindow``; the auto policy's
        hand-back test); the message gives the rates
    step_matrices : ``"dense"`` (W and the LCP's block inverses as arrays per step size) or
        ``"krylov"`` (W as products through the modal basis, the LCP and the slip-dependent
        Newton by Krylov iterations: ``sim.timestepping.products``), for systems whose dense
        step matrices do not fit in memory

    Returns
    -------
    SimulationResult
        ``method = "timestepping"``; counters include steps, rejected, rhs_evals (plant steps),
        jac_evals, lcp_solves, events, newton_iterations, forced_steps (accepted at h_min above
        tolerance), stress_clamped (accepted steps with a clamped effective stress),
        frozen_thresholds (plant steps that used the LCP with thresholds frozen at the
        predicted slip: asked for by ``exact_slip``, or the exact set iteration cycled),
        controller_switches (sign changes of the controller's switching functions between
        the two ends of the accepted steps, ``JointStepper.switching_signs``; the law's sign
        terms are resolved within the step and are not events here).
    """
    compile_s = warm_up()
    t_start, t_end = (float(t_span[0]), float(t_span[1]))
    if not t_end > t_start:
        raise ValueError(f"t_span: expected t0 < t1, got {t_span}")
    if not 0.5 <= theta <= 1.0:
        raise ValueError(f"theta: expected a value in [0.5, 1], got {theta}")
    n = system.n
    try:
        slip0, u0, v0 = (np.array(np.broadcast_to(np.asarray(x, dtype=float), (n,)))
                         for x in x0)
    except ValueError:
        raise ValueError(f"x0: expected (slip, displacement, velocity), each of length {n}"
                         ) from None
    if controller is not None and system.q == 0:
        raise ValueError("controller: the system has no relation_matrix, so a pressure cannot "
                         "act on it")
    if fixed_step is not None and not fixed_step > 0:
        raise ValueError(f"fixed_step: expected a positive step, got {fixed_step}")
    h_max = (t_end - t_start) / 10.0 if h_max is None else float(h_max)
    ladder = n >= MODAL_MIN_N
    counters = empty_counters()
    counters.update(newton_iterations=0, forced_steps=0, stress_clamped=0, frozen_thresholds=0,
                    controller_switches=0)
    if exact_slip is None:
        exact_slip = controller is None
    integ = JointStepper(system, controller, theta, newton_tol, max_newton, counters,
                         bool(exact_slip), step_matrices)
    defaults = default_atol(system, slip0, rtol)
    weights = error_weights(n, controller, defaults if atol is None else atol, defaults)

    z0, p0 = np.zeros(0), None
    direction0 = np.where(v0 != 0, np.sign(v0), 1.0)
    if controller is not None:
        z0 = np.asarray(controller.initial_state(), dtype=float)
        p0 = _initial_pressure(controller, t_start, slip0, u0, v0, z0, direction0)
    # the initial mode set is the consistent one (box LCP), as in the event-driven path, not an
    # event: an overloaded element at rest starts slipping at t0
    decision = consistent_modes(system, t_start, slip0, u0, v0, p0, np.sign(v0).astype(np.int8))
    counters["lcp_solves"] += decision.lcp_solves
    modes0 = decision.modes
    direction0 = np.where(modes0 != 0, modes0, np.where(decision.friction < 0, -1.0, 1.0))
    if controller is not None:
        p0 = _initial_pressure(controller, t_start, slip0, u0, v0, z0, direction0)
    st = IntegratorState(t=t_start, slip=slip0, u=u0, v=v0, modes=modes0,
                         direction=direction0, acceleration=np.zeros(n), z=z0, pressure=p0,
                         impulse=np.zeros(n), h_last=0.0)
    rec = Recorder()
    energy_names = ("elastic", "kinetic", "friction_dissipated", "viscous_dissipated",
                    "pressure_work", "external_work")
    rec.energy = {k: [] for k in energy_names}
    cumulative = dict.fromkeys(energy_names[2:], 0.0)
    wall_before = 0.0
    if resume is not None:
        ck = load_checkpoint(resume)
        st = IntegratorState(**ck["state"])
        rec = ck["recorder"]
        cumulative = ck["cumulative"]
        counters.update(ck["counters"])
        wall_before = ck["wall_s"]
        t_start = rec.t[0]
    else:
        record(rec, st, system, cumulative, weights.size)
    if st.switching is None:
        st.switching = integ.switching_signs(st)

    h = float(fixed_step if fixed_step is not None else
              (h0 if h0 is not None else min(h_max, 1e-3 * (t_end - t_start))))
    if resume is not None and fixed_step is None and st.h_next > 0:
        h = st.h_next
    off_ladder = int(st.off_ladder)     # accepted steps off the ladder after a failed step
    if fixed_step is not None:
        n_fixed = round((t_end - t_start) / fixed_step)
        k_fixed = round((st.t - t_start) / fixed_step)
    # local error of order p + 1 (p = 2 for the trapezoidal theta = 1/2, else 1)
    expo = 1.0 / 3.0 if theta == 0.5 else 0.5
    writer = CheckpointWriter(checkpoint) if checkpoint is not None else None
    bar = progress_bar(progress, t_start, t_end, st.t)
    status, message = "success", ""
    window = None if hand_back is None else SwitchingWindow(*hand_back, st.t)
    wall0 = time.perf_counter()
    try:
        with single_threaded():
            while st.t < t_end and status == "success":
                if counters["steps"] >= max_steps:
                    status, message = "failed", f"max_steps = {max_steps} reached at t = {st.t:g}"
                    break
                if fixed_step is not None:
                    if k_fixed >= n_fixed:
                        break
                    t_next = t_start + (k_fixed + 1) * fixed_step
                    new, inc = integ.joint_step(st, t_next - st.t)
                    new.t = t_next
                    k_fixed += 1
                    accepted = [(new, inc)]
                else:
                    h = min(h, h_max, t_end - st.t)
                    t_target = st.t + h
                    if t_end - t_target < 1e-12 * max(abs(t_end), 1.0):
                        h, t_target = t_end - st.t, t_end
                    try:
                        attempt = (embedded_step if theta == 1.0 and st.rate is not None
                                   else doubling_step)
                        accepted, err, slip_ok = attempt(integ, st, h, weights, rtol,
                                                         max_slip_step)
                    except StepFailure as exc:
                        counters["rejected"] += 1
                        if h <= h_min:
                            status, message = "failed", f"t = {st.t:g}: {exc} at h = h_min"
                            break
                        off_ladder = OFF_LADDER_STEPS
                        h = step_size(0.25 * h, h_max, h_min, False)
                        continue
                    if (err > 1.0 or not slip_ok) and h > h_min:
                        counters["rejected"] += 1
                        factor = 0.9 * err ** -expo if err > 1.0 else 0.5
                        h = step_size(h * min(0.5, max(0.1, factor)), h_max, h_min,
                                      ladder and not off_ladder)
                        continue
                    if err > 1.0:
                        counters["forced_steps"] += 1
                    # two half steps need not add up to h in floating point: land on the
                    # target exactly (else the last step before t_end can stall at a t that
                    # h = t_end - t no longer moves)
                    accepted[-1][0].t = t_target
                    factor = 4.0 if err == 0.0 else min(4.0, max(0.2, 0.9 * err ** -expo))
                    off_ladder = max(off_ladder - 1, 0)
                    h_next = step_size(h * factor, h_max, h_min, ladder and not off_ladder)
                for new, inc in accepted:
                    transitions = counters["events"]
                    log_events(rec, st, new, inc, counters)
                    for key, value in (("friction_dissipated", inc.friction),
                                       ("viscous_dissipated", inc.viscous),
                                       ("pressure_work", inc.pressure),
                                       ("external_work", inc.external)):
                        cumulative[key] += value
                    counters["stress_clamped"] += int(inc.clamped)
                    new.switching = integ.switching_signs(new)
                    switched = (0 if new.switching is None
                                else int(np.count_nonzero(new.switching != st.switching)))
                    counters["controller_switches"] += switched
                    if window is not None:
                        window.add(new.t, counters["events"] - transitions, switched)
                    st = new
                    record(rec, st, system, cumulative, weights.size)
                counters["steps"] += 1
                if fixed_step is None:
                    h = st.h_next = h_next
                    st.off_ladder = off_ladder
                reason = None if stop is None else stop(st.t, st.slip, st.u, st.v, st.z)
                if reason:
                    status, message = "stopped", f"t = {st.t:g}: {reason}"
                if bar is not None:
                    bar.update(st.t - t_start - bar.n)
                if writer is not None:
                    writer.maybe_write(st, rec, cumulative, counters,
                                       wall_before + time.perf_counter() - wall0)
                if (window is not None and status == "success" and st.t < t_end
                        and window.quiet(st.t)):
                    message = window.describe(st.t)
                    break
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted at t = {st.t:g}"
    finally:
        if bar is not None:
            bar.close()
    wall = wall_before + time.perf_counter() - wall0
    if rec.t[-1] != st.t:
        record(rec, st, system, cumulative, weights.size)
    if writer is not None and status != "success":
        writer.write(st, rec, cumulative, counters, wall)
    return build_result(rec, system, controller, counters, wall, status, message, t_eval,
                         compile_s)


def _initial_pressure(controller: Controller, t: float, slip: NDArray, u: NDArray, v: NDArray,
                      z: NDArray, direction: NDArray) -> NDArray:
    """The controller's pressure at the start (with the Filippov direction when it takes it)."""
    if _accepts_direction(controller):
        return np.asarray(controller.pressure(t, slip, u, v, z, direction=direction),
                          dtype=float)
    return np.asarray(controller.pressure(t, slip, u, v, z), dtype=float)


def _accepts_direction(controller: Controller) -> bool:
    import inspect

    try:
        return "direction" in inspect.signature(controller.pressure).parameters
    except (TypeError, ValueError):
        return False
