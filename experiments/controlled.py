"""Experiment ``controlled`` (Theorem 3 and Section 6): the paper's main result, Figs. x and p.

The true plant (embedded paper fault) starts at the origin of eq. (shift) (Assumption A1,
x(0) = 0).  The controller is ``sim.controllers.passivity_controller(params, "actuated",
observer=True)``: wells commanding p_inf of eqs. (pinfnom) + (pinf), the fault pressure
following the actuator dynamics (actdyn), the integral action (integral), everything fed by
the high-gain observer of the appendix (xhat(0) = 0; epsilon of the parameter set, 1e-4 s in
the embedded default, not the paper's 0.1: docs/paper_notes.md #26) built on the NOMINAL plant
(G0 = 1.1 G, rho0 = 1.1 rho, L_y0 = 1.1 L_y, zeta0 = 0.8 zeta) from the single averaged
slip-rate sensor, and the reference (ref) with d_max = 0.5 m, t_op = 360 days.

Reported, from the trajectory: the tracking of r(t) by the mean slip and the integral error
xi = int C_t (r3 - x3), the observer error x - xhat, p - p_bar (p_bar: eq. (ptnom) at the
estimate), the largest element slip rate and when, the pressures p (fault) and p_inf (wells)
and the smallest effective stress.  p_inf is recovered exactly from consecutive actuator
states: the scheme holds p_inf over a step, p1 = E p0 + (I - E) p_inf with E = expm(-C_h h).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from experiments import analysis, monitors, perturbations, verdicts
from experiments.figures import (
    DAY,
    depth_colorbar,
    depth_colours,
    plot_clipped,
    plot_positive_log,
    plot_series,
    plot_states,
    plot_wells,
    save,
    unconfirmed_note,
)
from experiments.runner import Experiment, ExperimentError, RunContext, integrate
from passivity_cert.model.parameters import ParameterSet

ASEISMIC_RATE = 1e-4
"""Element slip rate (m/s) below which the motion counts as aseismic (issue 5)."""

TRACKING_MODEL_TOL = 0.1
"""Admitted deviation of the mean slip from the loop's predicted lag rho r(t), rho =
lambda_delta / (lambda_delta + lambda_xi) (the ramp error of ``regulation``), over the whole
run, and of the final xi from rho r: relative to rho max r (0.4 mm on the paper's 0.5 m)."""

OBSERVER_SLIP_TOL = 0.01
"""Admitted slip error |x1 - xhat1| of every element over the whole run, relative to the
largest r over the run (d_max for the full run, r(t_end) of a shorter one), on top of
``OBSERVER_SLIP_GAIN`` times the initial error."""

OBSERVER_SLIP_GAIN = 4.0
"""Assumed bound of the slip error's settling on its neutral offset, relative to the initial
slip error: the certificate's decay is for the force and slip-rate errors; slip offsets
balanced by displacement offsets are neutral (``passivity_cert.checks.sliding_observer``), so
the slip error settles on an offset of the size of the start (measured: 2.47 e(0) on the
certified design, docs/experiments.md)."""

OBSERVER_RATE_FLOOR = 0.1
"""Floor of the slip-rate error envelope, relative to the reference's peak rate max r3: the
estimate's slip rate must stay within 10 % of the rate it is to follow (the law's lambda_v
x3 and sign(x3) use it)."""

ENVELOPE_GAIN = 1.0
"""Transient constant c of the envelope c e(0) exp(-alpha t): an assumption, stated in every
verdict (the certificate proves its rate with Lyapunov matrices per sub-interval of the
weakening but returns none, so no condition number is available)."""

NOISE_SIGMAS = 3.0
"""The sensor noise's part of the floors: this many standard deviations, in slip rate, and in
slip over the longest noise period / 2 pi (the slip of a slow noise component)."""

P_TILDE_REL_TOL = 0.05
"""Admitted final |p - p_bar|, relative to max |p| over the run."""


ATOL = {"slip": 1e-4, "displacement": 1e-4, "velocity": 1e-6, "controller": 1e-4}
"""Per-block absolute tolerances (m, m, m/s; controller states: m for the estimate and xi,
``1e-4 max K_ii`` = 1.1e4 Pa for the fault pressure).  The pressure's is what matters: an
element that starts a micro slip at v changes p by about lambda_v v (2e3 Pa at 7e-7 m/s); a
100 Pa tolerance (atol 1e-6) makes the step resolve every micro stick-slip cycle of the deep
elements (h ~ 3e-5 s at day 102, a 360-day run would take hours), 1.1e4 Pa (0.2 % of the
final 5 MPa) steps over them.  Converged: with 1e-5 instead of 1e-4 the mean slip differs by
at most 1e-4 m over the 360 days (docs/experiments.md)."""


def options(quick: bool) -> dict[str, Any]:
    """360 days (quick: the first 2 days, where tracking starts); no perturbation.

    The perturbations (docs/experiments.md, :mod:`experiments.perturbations`):
    ``initial_estimate_error`` (m: max |x1 - xhat1| at t = 0 along the most weakly observed
    unstable sliding mode), ``asymmetry`` (relative antisymmetric heterogeneity of sigma' and
    d_c) with ``asymmetry_seed``, ``sensor_noise`` with ``noise_seed``; ``stop_slip_error``
    (relative to d_max, 0: never) ends the run once an element's slip error passes it.
    ``mirror``: a mirror-symmetric loop (the unperturbed start on a uniform grid, wells in
    pairs, symmetric sensors) runs on one element of each pair (``sim.mirror_loop``: the same
    solution at about 1/4 of the cost per product); false runs every element.
    ``step_matrices``: ``auto`` (dense where they fit in memory, else products), ``dense``
    or ``krylov`` (the step matrices as products, the friction LCP and the Newton of the
    step by Krylov iterations: ``sim.timestepping.products``).
    """
    return {"t_end_days": 2.0 if quick else 360.0, "rtol": 1e-3, "atol": dict(ATOL),
            "h0": 1.0, "h_max_s": 2e4, "method": "timestepping",
            "law": "actuated", "observer": True, "initial_estimate_error": 0.0,
            "asymmetry": 0.0, "asymmetry_seed": 0, "sensor_noise": False, "noise_seed": 0,
            "stop_slip_error": 0.0, "mirror": True, "step_matrices": "auto"}


def run_parameters(params: ParameterSet, opts: dict[str, Any]) -> ParameterSet:
    """The parameter set the run simulates: ``params`` with the option ``asymmetry``.

    Raises
    ------
    ExperimentError
        For an asymmetry outside [0, 1) or a set without mirror geometry.
    """
    try:
        return perturbations.asymmetric_parameters(params, float(opts["asymmetry"]),
                                                   int(opts["asymmetry_seed"]))
    except ValueError as exc:
        raise ExperimentError(f"--set asymmetry: {exc}") from None


def check_parameters(params: ParameterSet, opts: dict[str, Any]) -> None:
    """The option ``asymmetry`` checked against ``params`` before anything is created
    (``perturbations.asymmetry_preconditions``: mirror geometry, a law with d_c).

    Raises
    ------
    ExperimentError
        As :func:`run_parameters` would, later.
    """
    try:
        perturbations.asymmetry_preconditions(params, float(opts["asymmetry"]))
    except ValueError as exc:
        raise ExperimentError(f"--set asymmetry: {exc}") from None


def closed_loop(params: ParameterSet, opts: dict[str, Any], context: RunContext,
                sensors: ParameterSet | None = None):
    """The closed loop of Theorem 3 on ``run_parameters(params, opts)`` with its perturbations.

    ``sensors``: the parameter set whose sensors rank the sliding modes for the initial
    estimate error (default the run's own; :func:`experiments.perturbations.initial_estimate`).
    Returns ``(result, extras)``, extras describing the initial error and the noise.
    """
    from sim.mirror_loop import expand_loop_result, expand_stop, mirrored_closed_loop

    p = run_parameters(params, opts)
    size = float(opts["initial_estimate_error"])
    if not opts["observer"] and (size or opts["sensor_noise"]):
        raise ExperimentError("--set initial_estimate_error, sensor_noise: only with the "
                              "observer (observer=true)")
    extras: dict[str, Any] = {"parameters": p.name}
    error = None
    if size:
        try:
            error = perturbations.initial_estimate(
                p, size, None if sensors is None else run_parameters(sensors, opts))
        except ValueError as exc:
            raise ExperimentError(f"--set {exc}") from None
        extras["initial_estimate"] = {
            "size_m": error.size_m, "mode_growth_rate": error.growth_rate,
            "mode_pbh_measure": error.pbh_measure,
            "mode_antisymmetric_share": error.antisymmetric_share}
    noise = None
    if opts["sensor_noise"]:
        std = perturbations.noise_std(p)
        noise = perturbations.sensor_noise(std, int(opts["noise_seed"]))
        extras["sensor_noise_std"] = std
    stop = None
    if opts["stop_slip_error"] and opts["observer"]:
        stop = monitors.estimate_error_stop(p, float(opts["stop_slip_error"]) * p.d_max)
    loop, reduction = mirrored_closed_loop(
        p, opts["law"], observer=opts["observer"],
        initial_estimate=None if error is None else error.estimate(), sensor_noise=noise,
        mirror=bool(opts["mirror"]) and opts["method"] == "timestepping",
        step_matrices=str(opts["step_matrices"]),
        steps=int(opts["t_end_days"] * DAY / opts["h_max_s"]))
    stop = expand_stop(stop, reduction, loop.controller)
    products = {"step_matrices": "krylov"} if loop.step_matrices == "krylov" else {}
    if products and opts["method"] == "events":
        raise ExperimentError("--set step_matrices: krylov (chosen: "
                              f"{loop.step_matrices_reason}) expects method = timestepping")
    extra = {"stop": stop} if stop is not None else {}
    res = integrate(loop.plant, (0.0, opts["t_end_days"] * DAY), loop.initial_state,
                    controller=loop.controller, method=opts["method"],
                    rtol=opts["rtol"], atol=opts["atol"], h0=opts["h0"],
                    h_max=opts["h_max_s"], **extra, **products,
                    **context.timestepping_options())
    extras["step_matrices"] = {"choice": loop.step_matrices,
                               "reason": loop.step_matrices_reason}
    extras["mirror"] = {"status": "not used"} if reduction is None else reduction.summary()
    return expand_loop_result(res, reduction, loop.controller), extras


def simulate(params: ParameterSet, opts: dict[str, Any], context: RunContext):
    """The closed loop of Theorem 3 with the observer, from x(0) = 0 (:func:`closed_loop`)."""
    res, extras = closed_loop(params, opts, context)
    return {"closed_loop": res}, extras


def controller_series(params: ParameterSet, res, observer: bool = True) -> dict[str, Any]:
    """Split the controller state and rebuild r, p_inf, p_bar at every saved point.

    ``p_inf`` is the well pressure the pumps delivered over the step ending at each point
    (from the actuator state p), ``p_inf_law`` the law's sampled-data command of eq.
    (pinfnom) + (pinf) rebuilt from the estimate: the two agree to rounding unless the pumps
    saturated (``actuation.saturate``).  NaN at the first point and where the step is too
    short for I - expm(-C_h h) to be inverted.
    """
    from sim.closed_loop import Actuator
    from sim.controllers import ControlGains, filippov_sign, reference

    n, q = params.n, params.q
    z = res.controller_state
    o = 3 * n if observer else 0
    xhat = z[:, :o] if observer else None
    xi = z[:, o:o + q]
    p = z[:, o + q:o + 2 * q]
    selection = z[:, o + 2 * q:o + 2 * q + n]
    gains = ControlGains.from_parameters(params)
    ref = np.array([reference(t, params.d_max, params.t_op) for t in res.t])
    actuator = Actuator(params.diffusion)
    p_inf = np.full_like(p, np.nan)
    eye = np.eye(q)
    for k in range(1, res.t.size):
        h = res.t[k] - res.t[k - 1]
        e = actuator.propagator(h) if h > 0 else eye
        # NaN where I - E is singular to rounding (the ~1e-8 s rows of an event-driven segment)
        if np.linalg.cond(eye - e) < 1e8:
            p_inf[k] = np.linalg.solve(eye - e, p[k] - e @ p[k - 1])
    x1, x2, x3 = analysis.shifted_state(params, res.slip, res.displacement, res.velocity)
    if observer:
        xh1, xh2, xh3 = xhat[:, :n], xhat[:, n:2 * n], xhat[:, 2 * n:]
    else:
        xh1, xh2, xh3 = x1, x2, x3
    p_bar = np.array([gains.tracking(t, a, b, c, filippov_sign(b, sel))
                      for t, a, b, c, sel in zip(res.t, xh1, xh3, xi, selection, strict=True)])
    p_inf_law = np.full_like(p, np.nan)
    for k in np.flatnonzero(np.isfinite(p_inf[:, 0])):
        sign3 = filippov_sign(xh3[k], selection[k])     # held at its end value over the step
        p_bar0 = gains.tracking(res.t[k - 1], xh1[k - 1], xh3[k - 1], xi[k - 1], sign3)
        p_inf_law[k] = gains.sampled_command(res.t[k] - res.t[k - 1], p[k - 1], p_bar0,
                                             p_bar[k], xh3[k])
    sigma_eff = params.normal_stress[None, :] - p @ params.relation_matrix.T
    return {"x1": x1, "x2": x2, "x3": x3, "xhat1": xh1, "xhat2": xh2, "xhat3": xh3,
            "xi": xi, "p": p, "p_inf": p_inf, "p_inf_law": p_inf_law, "p_bar": p_bar,
            "r": ref[:, 0],
            "rdot": ref[:, 1], "c_t": gains.integral.output_matrix,
            "sigma_eff_unclamped": sigma_eff}


def summarize(params: ParameterSet, results, extras, opts) -> dict[str, Any]:
    """Tracking, observer error, p - p_bar, aseismic slip, pressures."""
    res = results["closed_loop"]
    params = run_parameters(params, opts)
    s = controller_series(params, res, opts["observer"])
    speed = np.abs(res.velocity)
    k, elem = np.unravel_index(np.argmax(speed), speed.shape)
    mean_slip = np.mean(s["x1"], axis=1)
    slip_error = mean_slip - s["r"]
    r_scale = float(np.max(np.abs(s["r"]))) or params.d_max
    ptilde = s["p"] - s["p_bar"]
    p_scale = float(np.max(np.abs(s["p"]))) or 1.0
    obs = {name: np.abs(s[name] - s["x" + name[-1]]) for name in ("xhat1", "xhat2", "xhat3")}
    sig = s["sigma_eff_unclamped"]
    ks_sig = np.unravel_index(np.argmin(sig), sig.shape)
    split = analysis.mirror_split(params, s["x3"] - s["xhat3"])
    unobservable = None
    if split is not None:
        sym, anti = (np.linalg.norm(part, axis=1) for part in split)
        unobservable = {"antisymmetric_max": float(anti.max()),
                        "antisymmetric_final": float(anti[-1]),
                        "symmetric_max": float(sym.max()), "symmetric_final": float(sym[-1])}
    observer = (observer_verdict(params, res.t, obs, s, opts, extras, r_scale)
                if opts["observer"] else None)
    envelope = observer["slip_rate_envelope"] if observer else None
    peaking = (verdicts.envelope_transient_end(envelope["initial"], envelope["certified_rate"],
                                               envelope["transient_gain"], envelope["floor"])
               if envelope else 0.0)
    diffusion_time = 1.0 / np.min(np.linalg.eigvalsh(0.5 * (params.diffusion
                                                            + params.diffusion.T)))
    return {
        "feedback": feedback_label(opts),
        "mirror": extras.get("mirror", {"status": "not used"}),
        "step_matrices": extras.get("step_matrices", {"choice": "dense"}),
        "t_end_days": float(res.t[-1] / DAY),
        "max_slip_rate_time_days": float(res.t[k] / DAY),
        "max_slip_rate_element": int(elem),
        "final_reference_m": float(s["r"][-1]),
        "final_mean_slip_error_m": float(slip_error[-1]),
        "final_mean_slip_estimate_m": float(np.mean(s["xhat1"][-1])),
        "final_integral_error_m": s["xi"][-1],
        "final_fault_pressure_Pa": s["p"][-1],
        "final_well_pressure_Pa": s["p_inf"][-1],
        "max_fault_pressure_Pa": float(np.max(s["p"])),
        "max_well_pressure_Pa": float(np.nanmax(s["p_inf"])),
        "diffusion_time_days": float(diffusion_time / DAY),
        "min_effective_stress_unclamped_Pa": float(sig[ks_sig]),
        "min_effective_stress_element": int(ks_sig[1]),
        "min_effective_stress_time_days": float(res.t[ks_sig[0]] / DAY),
        "stress_clamped_steps": res.counters.get("stress_clamped"),
        "observer_error_final": {k: float(np.max(v[-1])) for k, v in obs.items()},
        "observer_error_max": {k: float(np.max(v)) for k, v in obs.items()},
        "observer_error_x3_mirror_parts": unobservable,
        "p_minus_p_bar_final_Pa": ptilde[-1],
        "steps": res.counters.get("steps"), "rejected": res.counters.get("rejected"),
        "verdicts": {
            **({"observer_error": observer} if observer else {}),
            "aseismic": verdicts.verdict(
                bool(speed.max() < ASEISMIC_RATE),
                f"every element's slip rate stays below {ASEISMIC_RATE:g} m/s",
                max_slip_rate=float(speed.max()), at_time_days=float(res.t[k] / DAY),
                element=int(elem)),
            "tracking": verdicts.ramp_tracking(
                res.t, mean_slip, s["r"], s["xi"][-1], ramp_ratio(params), TRACKING_MODEL_TOL,
                "the mean slip lags r(t) by the loop's predicted ramp error rho r(t), rho = "
                "lambda_delta / (lambda_delta + lambda_xi), over the whole run, and the final "
                f"integral error xi is rho r (rho w r with per-well references; both within "
                f"{TRACKING_MODEL_TOL:.0%} of rho max r)", well_weights=params.well_weights),
            "pressure_error": _pressure_error(res.t, ptilde, p_scale, s, opts["observer"]),
            **{f"assumption_{name}": v for name, v in monitors.assumption_monitors(
                params, res, s, observer=opts["observer"], peaking_window_s=peaking).items()},
        },
        "highlights": {
            "final mean slip / r [m]": f"{mean_slip[-1]:.4g} / {s['r'][-1]:.4g}",
            "max slip rate [m/s]": f"{speed.max():.3e} at day {res.t[k] / DAY:.2f} "
                                   f"(element {elem})",
            "final p [MPa]": np.array2string(s["p"][-1] / 1e6, precision=3),
            "final p_inf [MPa]": np.array2string(s["p_inf"][-1] / 1e6, precision=3),
        },
    }


def ramp_ratio(params: ParameterSet) -> float:
    """rho = lambda_delta / (lambda_delta + lambda_xi): the predicted lag of the slip behind r,
    relative to r (the ramp error of ``regulation``, docs/experiments.md)."""
    return params.lambda_delta / (params.lambda_delta + params.lambda_xi)


def certified_sliding_rate(params: ParameterSet) -> tuple[float, str]:
    """(alpha, detail): the decay rate ``observer_sliding_hurwitz`` certifies, 0 when it fails
    or certifies no rate (the energy route of large systems)."""
    from passivity_cert.checks.sliding_observer import check_observer_sliding_hurwitz
    from passivity_cert.results import Status

    check = check_observer_sliding_hurwitz(params)
    rate = (float(check.margin.absolute) if check.status is Status.PASS
            and check.margin.units == "1/s" else 0.0)
    return rate, f"observer_sliding_hurwitz {check.status.value}: {check.detail}"


def observer_verdict(params: ParameterSet, t: np.ndarray, obs: dict[str, np.ndarray],
                     s: dict[str, Any], opts: dict[str, Any], extras: dict[str, Any],
                     r_scale: float) -> dict[str, Any]:
    """The observer error over the whole run against what the certificate predicts.

    Slip-rate error (the measured part of the certificate's error state (f, x~3)): every
    element's |x3 - xhat3| within the envelope ``c lambda e(0) exp(-alpha t) + floor`` with
    alpha the rate ``observer_sliding_hurwitz`` certifies (0 when not certified: no decay is
    claimed), e(0) the initial slip error and lambda the growth rate of the mode it lies on
    (its slip-rate scale), c = ``ENVELOPE_GAIN`` (assumed), floor ``OBSERVER_RATE_FLOOR`` max
    r3 plus the noise.  Slip error: within ``OBSERVER_SLIP_GAIN e(0) + OBSERVER_SLIP_TOL max
    r`` plus the noise's slip.
    """
    e1 = np.max(obs["xhat1"], axis=1)
    e3 = np.max(obs["xhat3"], axis=1)
    alpha, cert_detail = certified_sliding_rate(params)
    start = extras.get("initial_estimate") or {}
    growth = float(start.get("mode_growth_rate", 0.0))
    noise = extras.get("sensor_noise_std")
    std = 0.0 if noise is None else float(np.max(noise))
    r3_max = float(np.max(np.abs(s["rdot"]))) or 1.0
    rate_floor = OBSERVER_RATE_FLOOR * r3_max + NOISE_SIGMAS * std
    slip_bound = (OBSERVER_SLIP_GAIN * float(e1[0]) + OBSERVER_SLIP_TOL * r_scale
                  + NOISE_SIGMAS * std * perturbations.NOISE_PERIODS_S[1] / (2 * np.pi))
    rate = verdicts.decay_envelope(
        t, e3, growth * float(e1[0]), alpha, ENVELOPE_GAIN, rate_floor,
        "slip-rate error within c lambda e(0) exp(-alpha t) + floor",
        transient_gain_note="c = 1 assumed: the certificate returns no Lyapunov matrix",
        certificate=cert_detail)
    ks = int(np.argmax(e1))
    ok = rate["verdict"] == "confirmed" and bool(e1[ks] <= slip_bound)
    return verdicts.verdict(
        ok, "the estimate follows the fault over the whole run: every element's slip-rate "
            "error within the certified decay envelope c lambda e(0) exp(-alpha t) + floor "
            f"(c = {ENVELOPE_GAIN:g} assumed, floor {OBSERVER_RATE_FLOOR:.0%} of max r3 + "
            f"noise) and slip error within {OBSERVER_SLIP_GAIN:g} e(0) + "
            f"{OBSERVER_SLIP_TOL:.0%} of max r (+ noise)",
        certified_rate=alpha, initial_slip_error_m=float(e1[0]),
        max_slip_error_m=float(e1[ks]), max_slip_error_day=float(t[ks] / DAY),
        slip_error_bound_m=slip_bound, final_slip_error_m=float(e1[-1]),
        max_slip_rate_error_m_s=float(np.max(e3)), slip_rate_envelope=rate,
        reference_scale_m=r_scale)


def _pressure_error(t: np.ndarray, ptilde: np.ndarray, p_scale: float, s: dict[str, Any],
                    observer: bool) -> dict[str, Any]:
    """Theorem 3's p -> p_bar, with the reason when it fails.

    With the sampled-data feed-forward p - p_bar follows the discrete form of
    dp~/dt = C_h (p~_inf - p~) exactly; what can still move it away is a reversal of sign(x3)
    (eq. pinfnom omits its derivative: docs/paper_notes.md #28).  The detail names the first
    time |p - p_bar| exceeds the tolerance and the first reversal before it, if any.
    """
    tol = P_TILDE_REL_TOL * p_scale
    final = float(np.max(np.abs(ptilde[-1])))
    numbers: dict[str, Any] = {"final_max_abs_Pa": final, "max_abs_p_Pa": p_scale}
    above = np.flatnonzero(np.max(np.abs(ptilde), axis=1) > tol)
    if final > tol and above.size:
        k = int(above[0])
        numbers["first_exceeds_day"] = float(t[k] / DAY)
        rates = s["xhat3"] if observer else s["x3"]
        back = np.flatnonzero(np.any(rates[:k + 1] < 0, axis=1))
        if back.size:
            j = int(back[0])
            who = "an estimate" if observer else "an element"
            numbers["explanation"] = (
                f"{who} ({int(np.flatnonzero(rates[j] < 0)[0])}) reversed at day "
                f"{t[j] / DAY:.6g}: sign(x3) flipped in the law's integral term, so p_bar "
                f"jumped and p follows it only through the actuator (eq. pinfnom omits "
                f"d sign(x3)/dt; docs/paper_notes.md #28)")
        else:
            numbers["explanation"] = "no reversal of sign(x3) before it: unexplained"
    return verdicts.verdict(final <= tol, f"p -> p_bar (Theorem 3): final |p - p_bar| within "
                                          f"{P_TILDE_REL_TOL:.0%} of max |p|", **numbers)


def pressure_figure(params: ParameterSet, res, s: dict[str, Any], out_dir: Path
                    ) -> list[Path]:
    """Fig. p: integral error (left), observation error (middle), p and p_inf (right)."""
    import matplotlib.pyplot as plt

    t = res.t / DAY
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8), constrained_layout=True)
    plot_wells(axes[0], t, s["xi"], unit="m")
    axes[0].set_ylabel(r"integral error $\xi = \int C_t(r_3 - x_3)\,dt$ [m]")
    axes[0].legend(fontsize=8)
    plot_series(axes[1], t, s["x3"] - s["xhat3"], depth_colours(params))
    depth_colorbar(fig, axes[1], params)
    axes[1].set_ylabel(r"observation error $x_3 - \hat{x}_3$ [m/s]")
    note = plot_clipped(axes[2], t, s["p_inf"] / 1e6, np.diff(res.t, prepend=res.t[0]),
                        s["p"] / 1e6, unit="MPa", t_unit=" days", label=r"$p_\infty$ (wells)")
    for j in range(s["p"].shape[1]):
        axes[2].plot(t, s["p"][:, j] / 1e6, color="tab:blue", lw=1.2,
                     label="$p$ (fault)" if j == 0 else None)
    axes[2].set_ylabel("pressure [MPa]")
    if note:
        axes[2].set_title(rf"$p_\infty$: {note}", fontsize=8)
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("t [days]")
        ax.grid(alpha=0.3)
    return save(fig, out_dir, "fig_p")


def theorem3_figure(params: ParameterSet, res, s: dict[str, Any], summary, out_dir: Path
                    ) -> list[Path]:
    """Fig. theorem3: V_p = 1/2 p~^T C_h^-1 p~, |p - p_bar| and the tracking error per well."""
    import matplotlib.pyplot as plt

    t = res.t / DAY
    ptilde = s["p"] - s["p_bar"]
    v_p = 0.5 * np.einsum("ti,ij,tj->t", ptilde, np.linalg.inv(params.diffusion), ptilde)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6), constrained_layout=True)
    note = plot_positive_log(axes[0], t, v_p, name="V_p")     # V_p(0) = 0 is left out
    axes[0].set_title(note, fontsize=7)
    axes[0].set_ylabel(r"$V_p = \frac{1}{2}\tilde p^T C_h^{-1} \tilde p$ [Pa$^2$ s]")
    plot_wells(axes[1], t, ptilde / 1e6, unit="MPa")
    axes[1].set_ylabel(r"$p - \bar p$ per well [MPa]")
    err = (s["rdot"][:, None] - np.gradient(s["x2"], res.t, axis=0)) @ s["c_t"].T
    plot_wells(axes[2], t, err, unit="m/s")
    axes[2].set_ylabel(r"$C_t(r_3 - x_3)$ per well [m/s]")
    for ax in axes[1:]:
        ax.legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("t [days]")
        ax.grid(alpha=0.3)
    v = summary["verdicts"]
    fig.suptitle(f"Theorem 3 ({feedback_label(summary['options'])}): p -> p_bar "
                 f"{v['pressure_error']['verdict']}, tracking {v['tracking']['verdict']}, "
                 f"aseismic {v['aseismic']['verdict']}", fontsize=10)
    return save(fig, out_dir, "fig_theorem3")


def feedback_label(opts: dict[str, Any]) -> str:
    """"high-gain observer" or "full state (no observer)"."""
    return "high-gain observer" if opts["observer"] else "full state (no observer)"


def figures(params: ParameterSet, results, summary, out_dir: Path) -> list[Path]:
    """Figs. x (days, with r(t)), p and theorem3."""
    res = results["closed_loop"]
    params = run_parameters(params, summary["options"])
    s = controller_series(params, res, summary["options"]["observer"])
    paths = plot_states(params, res, out_dir, "fig_x", unit="days",
                        reference=(res.t, s["r"], s["rdot"]),
                        title=f"Controlled ({feedback_label(summary['options'])}, actuator, "
                              f"integral action): max slip rate "
                              f"{summary['max_slip_rate']:.2e} m/s\n"
                              + unconfirmed_note(summary))
    paths += pressure_figure(params, res, s, out_dir)
    paths += theorem3_figure(params, res, s, summary, out_dir)
    return paths


EXPERIMENT = Experiment(
    name="controlled",
    description="Theorem 3 / Section 6: observer, actuator, integral action, 360 days",
    options=options, simulate=simulate, summarize=summarize, figures=figures,
    main_result="closed_loop", check_parameters=check_parameters,
)
