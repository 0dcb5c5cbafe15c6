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
  (``passivity_cert.checks.sliding_observer``), is Hurwitz at every sampled point (numerical
  eigenvalues, at most ``FROZEN_SAMPLES`` points): the certificate covers proportional
  weakening W = s W0 of a uniform slip, the run has its own slips and pressures.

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


def _frozen_sliding_error(params: ParameterSet, t: NDArray[np.float64],
                          slip: NDArray[np.float64], stress: NDArray[np.float64]
                          ) -> dict[str, Any]:
    """Spectral abscissa of the sliding observer error at the run's own weakening."""
    from passivity_cert.checks.sliding_observer import sliding_error_enclosure

    picks = np.unique(np.linspace(0, t.size - 1, min(FROZEN_SAMPLES, t.size)).astype(int))
    abscissa = np.empty(picks.size)
    for j, k in enumerate(picks):
        w = params.friction.slope(slip[k]) * params.area * np.maximum(stress[k], 0.0)
        B = sliding_error_enclosure(params, 0.0, weakening=w).value
        abscissa[j] = float(np.max(np.linalg.eigvals(B).real))
    bad = np.flatnonzero(abscissa >= 0)
    first = ({"first_violation_day": float(t[picks[bad[0]]] / DAY),
              "first_violation_abscissa": float(abscissa[bad[0]])} if bad.size else {})
    return verdict(not bad.size,
                   "the observer error linearised at the run's own slips and pressures (both "
                   "sliding) is Hurwitz at every sampled point",
                   max_abscissa=float(np.max(abscissa)), samples=int(picks.size),
                   unstable_samples=int(bad.size), **first)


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
    p_inf = series["p_inf"][1:]
    delivered = _outside_bounds(params, p_inf)
    if delivered is None:
        return None
    numbers = {"min_Pa": float(np.nanmin(p_inf)), "max_Pa": float(np.nanmax(p_inf))}
    if not params.saturate:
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
