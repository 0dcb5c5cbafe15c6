"""Monitors of the assumptions a certificate relies on, evaluated on a controlled trajectory.

Each monitor is a verdict (``experiments.verdicts.verdict``): ``confirmed`` when the
assumption holds at every saved point, else ``not confirmed`` with the first violation (time,
element or well, value).  They check on the simulated run what ``passivity-cert check``
assumed or predicted before it:

* ``effective_stress``: sigma' - C_p p >= ``actuation.effective_stress_margin`` on every
  element (the fault stays closed; the prediction of ``pressure_feasibility``);
* ``friction_positive``: the friction mu(delta) A (sigma' - C_p p) of every element stays
  positive (eq. Coulomb with a closed fault; A4 is stated for it);
* ``well_pressure_bounds``: the well pressures p_inf the law commands stay within
  ``actuation.well_pressure_min`` / ``max`` (when given); with saturating pumps
  (``actuation.saturate``) the law's command may exceed them only during the high-gain
  observer's peaking transient (the time its certified error envelope is above its floor);
* ``forward_motion``: no element (and, with the observer, no estimate) slides backward: the
  sign(x3) of eqs. (pt), (pinfnom) stays constant, the domain where Theorems 2-3 and the
  derivation of eq. (pinfnom) hold;
* ``friction_bound_A4``: mu(delta) A >= mu_min on the trajectory (assumption A4);
* ``sliding_observer_frozen`` (observer-fed runs): the observer error linearised at the
  trajectory's own weakening, ``W = diag(mu'(delta) A (sigma' - C_p p))`` element by element
  (``passivity_cert.checks.sliding_observer``), is Hurwitz at every sampled point: the
  certificate covers proportional weakening W = s W0 of a uniform slip, the run has its own
  slips and pressures.  Up to ``FROZEN_EIGENVALUE_LIMIT`` error states by the numerical
  eigenvalues of the 2n x 2n matrix B(W) at ``FROZEN_SAMPLES`` points; above it, with L1 = 0,
  by the equivalent energy criterion of ``observer_sliding_hurwitz``'s large-system route
  (:func:`_frozen_by_energy`: B(W) is Hurwitz exactly when the n x n stiffness K0^or + W is
  positive definite), proved for every saved point at once by Rump's test on the smallest W
  of the run, and sample by sample only when that fails.

:func:`estimate_error_stop` is a terminal monitor (``sim.timestepping.integrate``'s ``stop``):
it ends a run once the estimate's slip error passes a threshold, so that a run whose observer
has lost the fault ends with that verdict instead of crawling on.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiments.verdicts import verdict
from passivity_cert.model.parameters import ParameterSet

__all__ = ["assumption_monitors", "estimate_error_stop"]

DAY = 86400.0
BACKWARD_FRACTION = 1e-6
"""A slip rate below -BACKWARD_FRACTION x max r3 counts as backward motion."""
FROZEN_SAMPLES = 60
"""Saved points (evenly spread) at which the frozen sliding observer error is checked."""
FROZEN_EIGENVALUE_LIMIT = 400
"""Error states (2n) up to which ``sliding_observer_frozen`` takes the numerical eigenvalues of
B(W) at the samples (the paper's 10 x 10 fault); above, the energy route when it applies
(:func:`_frozen_by_energy`: a Cholesky of n x n instead of an eigenvalue problem of 2n x 2n
per sample, and one test for the whole run when it passes)."""


def _frozen_sliding_error(params: ParameterSet, t: NDArray[np.float64],
                          slip: NDArray[np.float64], stress: NDArray[np.float64]
                          ) -> dict[str, Any]:
    """Spectral abscissa of the sliding observer error at the run's own weakening (or, above
    ``FROZEN_EIGENVALUE_LIMIT`` error states, :func:`_frozen_by_energy`)."""
    from passivity_cert.checks.sliding_observer import sliding_error_enclosure

    picks = np.unique(np.linspace(0, t.size - 1, min(FROZEN_SAMPLES, t.size)).astype(int))
    if 2 * params.n > FROZEN_EIGENVALUE_LIMIT:
        energy = _frozen_by_energy(params, t, slip, stress, picks)
        if energy is not None:
            return energy
    abscissa = np.empty(picks.size)
    for j, k in enumerate(picks):
        B = sliding_error_enclosure(params, 0.0, weakening=_weakening(params, slip[k],
                                                                      stress[k])).value
        abscissa[j] = float(np.max(np.linalg.eigvals(B).real))
    bad = np.flatnonzero(abscissa >= 0)
    first = ({"first_violation_day": float(t[picks[bad[0]]] / DAY),
              "first_violation_abscissa": float(abscissa[bad[0]])} if bad.size else {})
    return verdict(not bad.size,
                   "the observer error linearised at the run's own slips and pressures (both "
                   "sliding) is Hurwitz at every sampled point",
                   max_abscissa=float(np.max(abscissa)), samples=int(picks.size),
                   unstable_samples=int(bad.size), **first)


def _weakening(params: ParameterSet, slip: NDArray[np.float64], stress: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """The diagonal of W = mu'(delta) A (sigma' - C_p p)^+ at saved points (rows)."""
    return params.friction.slope(slip) * params.area * np.maximum(stress, 0.0)


def _frozen_by_energy(params: ParameterSet, t: NDArray[np.float64], slip: NDArray[np.float64],
                      stress: NDArray[np.float64], picks: NDArray[np.int64]
                      ) -> dict[str, Any] | None:
    """``sliding_observer_frozen`` by the error energy, in n x n matrices (L1 = 0).

    With L1 = 0 the sliding error is ``f' = S x~3``, ``M0 x~3' = -f - D x~3`` with ``S = K0^or +
    W`` symmetric and ``D = H0^or + M0 G2 C_m``.  Once ``sym(D) > 0`` (proved once, Rump's test),
    B(W) is Hurwitz exactly when ``S > 0``: if S > 0, ``V = f^T S^-1 f / 2 + x~3^T M0 x~3 / 2``
    decays by ``-x~3^T D x~3`` (LaSalle); if S is singular, so is B; if S has a negative
    direction, V < 0 is reached and never left, so the error cannot decay.  ``S(W)`` grows with
    W in the Loewner order, so Rump's test on S at the elementwise smallest W over ALL saved
    points proves every one of them; when that fails, each of the sampled points is tested
    (a floating-point Cholesky failure counts as unstable, a success must pass Rump's test).
    None when the structure is absent (L1 != 0, K0^or not exactly symmetric, sym(D) not
    proved): the eigenvalue route then decides.
    """
    from passivity_cert.checks.observer import estimate_mechanics
    from passivity_cert.verify.rigorous import (
        UNIT_ROUNDOFF,
        inflate,
        lambda_min_estimate,
        verify_positive_definite,
    )

    K = np.asarray(params.nominal_stiffness, dtype=float)
    if np.any(np.asarray(params.L1) != 0) or not np.array_equal(K, K.T):
        return None
    _, damping = estimate_mechanics(params)
    if not verify_positive_definite(damping.value, radius=damping.radius,
                                    symmetrize=True, refine=False).passed:
        return None
    weakening = _weakening(params, slip, stress)
    u = UNIT_ROUNDOFF / (1 - UNIT_ROUNDOFF)

    def stiffness(w: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        S = K + np.diag(w)       # only the diagonal sums are rounded
        return S, np.diag(inflate(u * np.abs(np.diag(S))))

    def proved(w: NDArray[np.float64], refine: bool) -> Any:
        """Rump's test on S(w), None at once when a floating-point Cholesky fails."""
        S, radius = stiffness(w)
        try:
            np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return None
        test = verify_positive_definite(S, radius=radius, refine=refine)
        return test if test.passed else None

    claim = ("the observer error linearised at the run's own slips and pressures (both "
             "sliding) is Hurwitz at every {} (L1 = 0: exactly when the error's stiffness "
             "K0^or + W is positive definite, sym(D) > 0 proved)")
    route = "error energy (n x n stiffness K0^or + W, Rump's test)"
    whole = proved(np.min(weakening, axis=0), refine=True)
    if whole is not None:
        return verdict(True, claim.format("saved point"), route=route, samples=int(t.size),
                       unstable_samples=0,
                       min_stiffness_lower_bound_Pa_m=float(whole.lower_bound))
    bad = [int(k) for k in picks if proved(weakening[k], refine=False) is None]
    first = {}
    if bad:
        first = {"first_violation_day": float(t[bad[0]] / DAY),
                 "first_violation_stiffness_Pa_m": float(lambda_min_estimate(
                     stiffness(weakening[bad[0]])[0]))}
    return verdict(not bad, claim.format("sampled point"), route=route,
                   samples=int(picks.size), unstable_samples=len(bad), **first)


def estimate_error_stop(params: ParameterSet, threshold_m: float
                        ) -> Callable[[float, NDArray, NDArray, NDArray, NDArray], str | None]:
    """Terminal monitor: stop once some element's slip error |x1 - xhat1| exceeds the threshold.

    Parameters
    ----------
    params : ParameterSet
        The run's parameter set (``initial_slip`` shifts the plant's slip to x1).
    threshold_m : float
        The slip error (m) past which the estimate has lost the fault.

    Returns
    -------
    callable
        ``stop(t, slip, u, v, z) -> reason or None`` (z: the controller state, xhat first).
    """
    n = params.n
    delta0 = np.asarray(params.initial_slip, dtype=float)

    def stop(t: float, slip: NDArray, u: NDArray, v: NDArray, z: NDArray) -> str | None:
        error = np.abs(slip - delta0 - z[:n])
        i = int(np.argmax(error))
        if error[i] > threshold_m:
            return (f"estimate slip error {error[i]:.3g} m at element {i} (day {t / DAY:.4g}) "
                    f"passed the stop threshold {threshold_m:.3g} m: the observer lost the "
                    f"fault")
        return None

    return stop


def _first_violation(t: NDArray[np.float64], bad: NDArray[np.bool_],
                     values: NDArray[np.float64], where: str) -> dict[str, Any]:
    """Time (days), index and value of the first violation in a (points, items) mask."""
    rows = np.flatnonzero(bad.any(axis=1))
    if not rows.size:
        return {"violations": 0}
    k = int(rows[0])
    i = int(np.flatnonzero(bad[k])[0])
    return {"violations": int(bad.sum()), "first_violation_day": float(t[k] / DAY),
            f"first_violation_{where}": i, "first_violation_value": float(values[k, i])}


def _outside_bounds(params: ParameterSet, p_inf: NDArray[np.float64]) -> NDArray[np.bool_] | None:
    """(points, wells) mask of well pressures beyond ``well_pressure_min`` / ``max`` (None
    without bounds; NaN rows are inside)."""
    masks = [sign * (p_inf - key[None, :]) > 0
             for key, sign in ((params.well_pressure_min, -1.0), (params.well_pressure_max, 1.0))
             if key is not None]
    return np.logical_or.reduce(masks) if masks else None


def _well_pressure_bounds(params: ParameterSet, t: NDArray[np.float64],
                          series: dict[str, Any], peaking_window_s: float
                          ) -> dict[str, Any] | None:
    """The ``well_pressure_bounds`` monitor on the steps ending at ``t`` (module docstring).

    Unsaturated pumps: the delivered p_inf (the law's) within the bounds at every step.
    Saturating pumps (``actuation.saturate``): the law's own command within them after the
    peaking window (the delivered p_inf is clipped to them by construction; rebuilt from the
    actuator state it carries the rounding of (I - E)^-1): saturation is admitted
    only while the observer's certified error envelope is above its floor, the condition under
    which it protects the loop from the high-gain observer's peaking (Khalil, Nonlinear
    Systems, Sec. 14.5); later it would change the law the certificate is about.
    """
    if params.well_pressure_min is None and params.well_pressure_max is None:
        return None
    p_inf = series["p_inf"][1:]
    numbers = {"min_Pa": float(np.nanmin(p_inf)), "max_Pa": float(np.nanmax(p_inf))}
    if not params.saturate:
        delivered = _outside_bounds(params, p_inf)
        return verdict(not bool(delivered.any()),
                       "the well pressures p_inf the law commands stay within the pumps' bounds",
                       **numbers, **_first_violation(t, delivered, p_inf, "well"))
    law = series["p_inf_law"][1:]
    saturated = _outside_bounds(params, law)
    late = saturated & (t > peaking_window_s)[:, None]
    rows = np.flatnonzero(saturated.any(axis=1))
    return verdict(
        not bool(late.any()),
        "the pumps saturate at their bounds: the law's command p_inf stays within them after "
        f"the observer's peaking transient (t > {peaking_window_s:.3g} s, while the certified "
        "error envelope is above its floor)",
        **numbers, peaking_window_s=peaking_window_s, saturated_steps=int(rows.size),
        last_saturated_s=float(t[rows[-1]]) if rows.size else None,
        law_min_Pa=float(np.nanmin(law)), law_max_Pa=float(np.nanmax(law)),
        **_first_violation(t, late, law, "well"))


def assumption_monitors(params: ParameterSet, res: Any, series: dict[str, Any], *,
                        observer: bool, peaking_window_s: float = 0.0
                        ) -> dict[str, dict[str, Any]]:
    """The monitor verdicts of one controlled run (module docstring).

    Parameters
    ----------
    params : ParameterSet
    res : sim.result.SimulationResult
        The closed-loop run.
    series : dict
        ``experiments.controlled.controller_series`` of the run.
    observer : bool
        Whether the law was fed by the observer (adds the estimate to ``forward_motion`` and
        the ``sliding_observer_domain`` monitor).
    peaking_window_s : float
        With saturating pumps, the time (s) during which the law's command may exceed the
        bounds: the certified observer error envelope's transient
        (``experiments.verdicts.envelope_transient_end``).
    """
    t = res.t
    stress = series["sigma_eff_unclamped"]
    margin = params.effective_stress_margin
    slip = params.initial_slip[None, :] + series["x1"]
    mu_a = params.friction.mu(slip) * params.area[None, :]
    out = {
        "effective_stress": verdict(
            bool(np.all(stress >= margin)),
            f"every element keeps an effective normal stress sigma' - C_p p >= {margin:g} Pa "
            "(the fault stays closed)",
            min_Pa=float(np.min(stress)), margin_Pa=margin,
            **_first_violation(t, stress < margin, stress, "element")),
        "friction_positive": verdict(
            bool(np.all(stress > 0)),
            "every element's friction mu A (sigma' - C_p p) stays positive",
            **_first_violation(t, stress <= 0, mu_a * stress, "element")),
    }
    well = _well_pressure_bounds(params, t[1:], series, peaking_window_s)
    if well is not None:
        out["well_pressure_bounds"] = well
    r3_max = float(np.max(np.abs(series["rdot"]))) or 1.0
    tol = BACKWARD_FRACTION * r3_max
    rates = [("element", series["x3"])]
    if observer:
        rates.append(("estimate", series["xhat3"]))
    backward = {name: x3 < -tol for name, x3 in rates}
    details: dict[str, Any] = {"tolerance_m_s": tol}
    for name, x3 in rates:
        details.update({f"{name}_{key}": value for key, value in
                        _first_violation(t, backward[name], x3, "index").items()})
    out["forward_motion"] = verdict(
        not any(b.any() for b in backward.values()),
        "no element" + (" or estimate" if observer else "") + " slides backward (sign(x3) of "
        "eqs. pt, pinfnom constant: the domain of Theorems 2-3)", **details)
    mu_min = params.mu_min if params.mu_min is not None else float(
        np.min(params.friction.mu_lower_bound() * params.area))
    out["friction_bound_A4"] = verdict(
        bool(np.all(mu_a >= mu_min)),
        f"mu(delta) A >= mu_min = {mu_min:g} on the trajectory (assumption A4)",
        min_mu_area=float(np.min(mu_a)),
        **_first_violation(t, mu_a < mu_min, mu_a, "element"))
    if observer:
        out["sliding_observer_frozen"] = _frozen_sliding_error(params, t, slip, stress)
    return out
