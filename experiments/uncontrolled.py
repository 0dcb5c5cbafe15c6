"""Experiment ``uncontrolled``: the earthquake of Fig. x_no.

The paper fault (embedded default parameter set) is released from the verge of slip, u(0) =
(1 + 1e-5) u* (exactly at u* nothing moves), with no control, and integrated for 60 s (30 s in
the quick variant) by the event-driven simulator, on one element of each along-strike mirror
pair when the fault and the start are mirror symmetric (``sim.mirror``: the same earthquake at
1/4 of the cost per product; ``--set mirror=false`` runs every element).  The summary reports
whether it was folded, the event's window, duration, mean and per-element slip, peak slip
rates, released elastic energy, seismic moment and magnitude, and the nucleation growth rate
against the linearised prediction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from experiments import analysis
from experiments.figures import plot_states, save
from experiments.runner import Experiment, RunContext, integrate
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.report import format_number
from sim.mirror import mirror_partner, simulate_mirrored
from sim.system import FrictionSystem

PERTURBATION = 1e-5
"""Relative displacement perturbation away from the verge of slip: u(0) = (1 + 1e-5) u*."""

GROWTH_WINDOW = (1e-5, 1e-2)
"""Mean slip rates (m/s) between which the nucleation's exponential growth is fitted."""


def options(quick: bool) -> dict[str, Any]:
    """Time span, tolerances and integrator; the quick variant is shorter and looser."""
    if quick:
        return {"t_end": 30.0, "rtol": 1e-6, "atol": 1e-9, "method": "events",
                "perturbation": PERTURBATION, "mirror": True}
    return {"t_end": 60.0, "rtol": 1e-8, "atol": 1e-11, "method": "events",
            "perturbation": PERTURBATION, "mirror": True}


def simulate(params: ParameterSet, opts: dict[str, Any], context: RunContext):
    """Integrate the uncontrolled fault from the perturbed verge of slip (mirror folded when
    ``opts["mirror"]`` and the fault and start are mirror symmetric, event-driven only)."""
    system = FrictionSystem.from_parameters(params)
    x0 = analysis.released_state(params, opts["perturbation"])
    t_span = (0.0, opts["t_end"])
    partner = mirror_partner(params.element_x, params.element_z)
    if not (opts.get("mirror", True) and opts["method"] == "events" and partner is not None):
        res = integrate(system, t_span, x0, method=opts["method"], rtol=opts["rtol"],
                        atol=opts["atol"])
        return {"earthquake": res}, {"mirror": {"status": "not used"}}
    res, reduction = simulate_mirrored(system, t_span, x0, partner, rtol=opts["rtol"],
                                       atol=opts["atol"])
    return {"earthquake": res}, {"mirror": {
        "status": reduction.status, "reason": reduction.reason,
        "pairs": int(reduction.representatives.size), "asymmetry": reduction.asymmetry,
        "tolerance": reduction.tolerance, "method": reduction.method}}


def growth_rate(t: np.ndarray, velocity: np.ndarray,
                window: tuple[float, float] = GROWTH_WINDOW) -> float | None:
    """Least-squares slope of log(mean slip rate) where it lies inside ``window`` (1/s).

    Only the nucleation phase is used: the saved points before the mean rate first leaves the
    window from above.
    """
    rate = np.mean(np.abs(velocity), axis=1)
    above = np.flatnonzero(rate >= window[1])
    stop = above[0] if above.size else rate.size
    keep = np.flatnonzero((rate[:stop] > window[0]) & (rate[:stop] < window[1]))
    if keep.size < 3:
        return None
    return float(np.polyfit(t[keep], np.log(rate[keep]), 1)[0])


def summarize(params: ParameterSet, results, extras, opts) -> dict[str, Any]:
    """Event window, slips, rates, energy, moment magnitude and the nucleation rate."""
    res = results["earthquake"]
    slip = res.slip[-1] - res.slip[0]
    window = analysis.event_window(res.t, res.velocity)
    mean_rate = np.mean(np.abs(res.velocity), axis=1)
    peak = res.peak        # the exact maximum of the dense output (event-driven runs)
    area = analysis.element_area(params)
    shear = analysis.shear_modulus(params)
    m0, mw = (analysis.moment_magnitude(slip, area, shear) if area and shear
              else (None, None))
    elastic = res.energy.get("elastic")
    released = float(elastic[0] - elastic[-1]) if elastic is not None else None
    predicted = analysis.linear_growth_rate(params)
    measured = growth_rate(res.t, res.velocity)
    stuck_at_end = bool(np.all(res.modes[-1] == 0))
    seismic = window.onset_s is not None
    return {
        "mirror": extras.get("mirror", {"status": "not used"}),
        "event": {
            "onset_s": window.onset_s, "end_s": window.end_s, "duration_s": window.duration_s,
            "seismic_rate_threshold": window.rate,
            "last_transition_s": float(res.events[-1].time) if res.events else None,
        },
        "mean_slip": float(np.mean(slip)),
        "element_slip": slip,
        "element_slip_min": float(slip.min()), "element_slip_max": float(slip.max()),
        "peak_mean_slip_rate": float(mean_rate.max()),
        "peak_mean_slip_rate_time_s": float(res.t[int(np.argmax(mean_rate))]),
        "peak_element_slip_rate": peak.value,
        "peak_element": peak.element, "peak_element_time_s": peak.time,
        "released_elastic_energy_per_area": released,
        "released_elastic_energy_J": released * area if released is not None and area else None,
        "element_area_m2": area, "shear_modulus_Pa": shear,
        "seismic_moment_Nm": m0, "moment_magnitude": mw,
        "verdicts": {
            "earthquake": {
                "verdict": "confirmed" if seismic and stuck_at_end else "not confirmed",
                "claim": "without control the fault slips seismically (some element above "
                         f"{window.rate:g} m/s) and arrests",
                "peak_element_slip_rate": peak.value,
                "all_stuck_at_end": stuck_at_end,
            },
            "nucleation_rate": {
                "verdict": ("confirmed" if measured is not None
                            and abs(measured - predicted) <= 0.1 * abs(predicted)
                            else "not confirmed"),
                "claim": "the slip rate grows at the rate of the linearised slipping dynamics "
                         "(within 10 %)",
                "measured_per_s": measured, "predicted_per_s": predicted,
            },
        },
        "highlights": {
            "mean slip [m]": format_number(float(np.mean(slip))),
            "event window [s]": (f"{format_number(window.onset_s)} .. "
                                 f"{format_number(window.end_s)}" if seismic else "none"),
            "Mw": f"{mw:.2f}" if mw is not None else "n/a",
        },
    }


def slip_map(params: ParameterSet, slip: np.ndarray, out_dir: Path, stem: str,
             title: str) -> list[Path]:
    """Final slip per element on the fault plane (x along strike, z down dip)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 4.0), constrained_layout=True)
    if params.element_x is not None and params.element_z is not None:
        sc = ax.scatter(params.element_x / 1e3, params.element_z / 1e3, c=slip, s=120,
                        marker="s", cmap="viridis")
        ax.invert_yaxis()
        ax.set_xlabel("x [km]")
        ax.set_ylabel("depth z [km]")
        ax.set_aspect("equal")
    else:
        sc = ax.scatter(np.arange(params.n), slip, c=slip, cmap="viridis")
        ax.set_xlabel("element")
    fig.colorbar(sc, ax=ax, label="slip [m]")
    ax.set_title(title, fontsize=10)
    return save(fig, out_dir, stem)


def figures(params: ParameterSet, results, summary, out_dir: Path) -> list[Path]:
    """Fig. x_no (slip, displacement, slip rate per element, in s) and the final slip map."""
    res = results["earthquake"]
    paths = plot_states(params, res, out_dir, "fig_x_no", unit="s",
                        title=f"Uncontrolled: mean slip {summary['mean_slip']:.3f} m, "
                              f"Mw {summary['moment_magnitude'] or float('nan'):.2f}")
    paths += slip_map(params, res.slip[-1] - res.slip[0], out_dir, "fig_x_no_slip_map",
                      "Uncontrolled earthquake: final slip")
    return paths


EXPERIMENT = Experiment(
    name="uncontrolled",
    description="earthquake released from the verge of slip without control (Fig. x_no)",
    options=options, simulate=simulate, summarize=summarize, figures=figures,
    main_result="earthquake",
)
