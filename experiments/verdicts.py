"""Verdicts of the theorems, decided on saved trajectory points, each with its numbers.

A verdict is a plain dict (it goes to summary.json): ``verdict`` is ``"confirmed"`` or
``"not confirmed"``, ``claim`` says what was tested, the other keys are the numbers behind it
(worst value, where and when it occurred, the tolerance used).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["decay_envelope", "domain_reached", "envelope_transient_end", "non_increasing",
           "nonnegative", "ramp_tracking", "tracking", "verdict"]


def verdict(ok: bool, claim: str, **numbers: Any) -> dict[str, Any]:
    """A verdict dict: ``confirmed`` iff ``ok``."""
    return {"verdict": "confirmed" if ok else "not confirmed", "claim": claim, **numbers}


def non_increasing(t: NDArray[np.float64], values: NDArray[np.float64], rel_tol: float,
                   claim: str) -> dict[str, Any]:
    """``values`` never rises between saved points by more than ``rel_tol`` x its maximum.

    The tolerance absorbs the integrator's local error; the largest rise and when it
    happened are reported either way.
    """
    rises = np.diff(values)
    k = int(np.argmax(rises)) if rises.size else 0
    worst = float(rises[k]) if rises.size else 0.0
    scale = float(np.max(np.abs(values))) if values.size else 0.0
    return verdict(worst <= rel_tol * scale, claim,
                   max_rise=worst, max_rise_relative=worst / scale if scale else 0.0,
                   max_rise_time_s=float(t[k + 1]) if rises.size else None,
                   initial=float(values[0]), final=float(values[-1]), tolerance=rel_tol)


def nonnegative(t: NDArray[np.float64], values: NDArray[np.float64],
                scale: NDArray[np.float64], rel_tol: float, claim: str) -> dict[str, Any]:
    """``values >= -rel_tol * scale`` at every saved point (``scale`` >= 0 per point)."""
    ratio = np.where(scale > 0, values / np.where(scale > 0, scale, 1.0), np.inf)
    k = int(np.argmin(ratio))
    if not np.isfinite(ratio[k]):
        ratio[k] = 0.0
    return verdict(bool(np.all(values >= -rel_tol * scale)), claim,
                   min_value=float(np.min(values)), min_relative=float(ratio[k]),
                   min_relative_time_s=float(t[k]), points=int(values.size),
                   points_negative=int(np.sum(values < -rel_tol * scale)), tolerance=rel_tol)


def domain_reached(t: NDArray[np.float64], velocity: NDArray[np.float64],
                   modes: NDArray[np.int8], rate_tol: float, claim: str) -> dict[str, Any]:
    """The trajectory ends in E = {x3 = 0}: max |x3| <= ``rate_tol`` at the last saved point.

    E is approached asymptotically (Theorem 1), so a few elements may still creep below the
    tolerance; how many are not yet stuck is reported.
    """
    speed = np.max(np.abs(velocity), axis=1)
    moving = np.flatnonzero(speed > rate_tol)
    settled = float(t[moving[-1] + 1]) if moving.size and moving[-1] + 1 < t.size else (
        float(t[0]) if not moving.size else None)
    stuck = bool(np.all(modes[-1] == 0))
    return verdict(bool(speed[-1] <= rate_tol), claim,
                   final_max_slip_rate=float(speed[-1]), all_stuck_at_end=stuck,
                   elements_not_stuck_at_end=int(np.sum(modes[-1] != 0)),
                   settled_time_s=settled, rate_tolerance=rate_tol)


def tracking(t: NDArray[np.float64], displacement: NDArray[np.float64],
             c_t: NDArray[np.float64], r3: NDArray[np.float64] | float, tail: float,
             rel_tol: float, claim: str) -> dict[str, Any]:
    """C_t (r3 - x3) -> 0, measured over the last ``tail`` fraction of the run.

    Stick-slip makes the instantaneous x3 jump, so the error is taken on the average slip rate
    over the tail window, (u(t_end) - u(t_a)) / (t_end - t_a), which is exact for any saved
    sampling.  Confirmed when every component is below ``rel_tol`` x |C_t r3|.
    """
    r3 = np.broadcast_to(np.asarray(r3, dtype=float), displacement.shape[1:])
    a = int(np.searchsorted(t, t[-1] - tail * (t[-1] - t[0])))
    a = min(a, t.size - 2)
    rate = (displacement[-1] - displacement[a]) / (t[-1] - t[a])
    err = c_t @ (r3 - rate)
    target = np.abs(c_t @ r3)
    ref = float(np.max(target)) if np.max(target) > 0 else 1.0
    worst = float(np.max(np.abs(err)))
    return verdict(worst <= rel_tol * ref, claim,
                   tail_window_s=[float(t[a]), float(t[-1])], tracking_error=err,
                   tracking_error_max=worst, tracking_error_relative=worst / ref,
                   reference_rate=c_t @ r3, tolerance=rel_tol)


def decay_envelope(t: NDArray[np.float64], error: NDArray[np.float64], initial: float,
                   rate: float, gain: float, floor: float, claim: str, **numbers: Any
                   ) -> dict[str, Any]:
    """``error(t) <= gain initial exp(-rate (t - t0)) + floor`` at every saved point.

    The envelope of a certified decay rate (``rate`` > 0; 0: no decay is claimed, the
    envelope stays at ``gain initial + floor``), with ``gain`` the transient constant (the
    condition number of a Lyapunov matrix, or an assumption the caller states) and ``floor``
    what the error cannot go below (noise, model mismatch).  Reported: the worst ratio
    error / envelope and when, the first time the envelope is exceeded, and the decay rate
    fitted to the error above the floor (least squares on log error; None when fewer than
    two points are above it).
    """
    t = np.asarray(t, dtype=float)
    error = np.asarray(error, dtype=float)
    bound = gain * initial * np.exp(-rate * (t - t[0])) + floor
    ratio = np.where(bound > 0, error / np.where(bound > 0, bound, 1.0),
                     np.where(error > 0, np.inf, 0.0))
    k = int(np.argmax(ratio))
    above = np.flatnonzero(ratio > 1.0)
    useful = np.flatnonzero(error > 2.0 * floor)
    fitted = None
    if useful.size >= 2 and np.ptp(t[useful]) > 0:
        fitted = float(-np.polyfit(t[useful], np.log(error[useful]), 1)[0])
    return verdict(not above.size, claim, initial=initial, certified_rate=rate,
                   transient_gain=gain, floor=floor, max_error=float(np.max(error)),
                   max_error_time_s=float(t[int(np.argmax(error))]),
                   worst_ratio_to_envelope=float(ratio[k]), worst_ratio_time_s=float(t[k]),
                   first_exceeds_time_s=float(t[above[0]]) if above.size else None,
                   fitted_decay_rate=fitted, final_error=float(error[-1]), **numbers)


def envelope_transient_end(initial: float, rate: float, gain: float, floor: float) -> float:
    """The time (s from the start) at which ``gain initial exp(-rate t)`` falls to ``floor``.

    The end of the transient of :func:`decay_envelope`'s envelope: ``ln(gain initial /
    floor) / rate``; 0 when the transient starts at or below the floor or no decay is
    certified (``rate`` <= 0: no end is claimed).
    """
    if rate <= 0 or floor <= 0 or gain * initial <= floor:
        return 0.0
    return float(np.log(gain * initial / floor) / rate)


def ramp_tracking(t: NDArray[np.float64], mean_slip: NDArray[np.float64],
                  r: NDArray[np.float64], xi_final: NDArray[np.float64], ramp_ratio: float,
                  rel_tol: float, claim: str,
                  well_weights: NDArray[np.float64] | None = None) -> dict[str, Any]:
    """The mean slip lags r(t) by the loop's predicted ramp error ``ramp_ratio r(t)``.

    With every element sliding forward the integral action balances the ramp
    -lambda_delta C_p^T x1 only with a constant rate error, lambda_xi e = lambda_delta
    (r3 - e) (docs/experiments.md, ``regulation``): the slip lags by ``rho r(t)``, rho =
    lambda_delta / (lambda_delta + lambda_xi), and xi = int C_t (r3 - x3) ends at rho r
    (rho w r with per-well references ``well_weights`` w: each well lags its own w_i r).
    Confirmed when ``|mean slip - r + rho r|`` over the whole run and ``|xi - rho w r|`` at
    the end stay within ``rel_tol`` x rho max r.
    """
    r = np.asarray(r, dtype=float)
    predicted = ramp_ratio * r
    deviation = (np.asarray(mean_slip) - r) + predicted
    k = int(np.argmax(np.abs(deviation)))
    scale = ramp_ratio * float(np.max(np.abs(r)))
    tol = rel_tol * scale
    weights = 1.0 if well_weights is None else np.asarray(well_weights, dtype=float)
    xi_dev = float(np.max(np.abs(np.asarray(xi_final) - predicted[-1] * weights)))
    return verdict(bool(np.abs(deviation[k]) <= tol and xi_dev <= tol), claim,
                   ramp_ratio=ramp_ratio, predicted_final_lag_m=float(predicted[-1]),
                   final_lag_m=float(r[-1] - mean_slip[-1]),
                   max_deviation_m=float(abs(deviation[k])), at_time_days=float(t[k] / 86400.0),
                   max_deviation_relative=float(abs(deviation[k]) / scale) if scale else 0.0,
                   final_integral_error_deviation_m=xi_dev, tolerance_m=tol)
