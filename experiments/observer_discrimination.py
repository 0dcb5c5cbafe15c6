"""Experiment ``observer_discrimination``: does the certificate predict the run? (issue 21)

The paper's design (``paper_fault.toml``: one averaged slip-rate sensor, epsilon = 1e-4 s,
L1 = 0) is NOT CERTIFIED (``observer_sliding_detectable`` and ``observer_sliding_hurwitz``
fail); the patch-sensor design (``paper_fault_patch_sensors.toml``) certifies, with a decay
rate alpha of the sliding observer error; ``paper_fault_boreholes.toml`` joins when it is embedded.
Each design runs the controlled loop of Theorem 3 (``experiments.controlled``) from the same
perturbed start on the same asymmetric fault: an antisymmetric heterogeneity of sigma' and d_c
(``asymmetry``, seeded) and an initial estimate error along the most weakly observed unstable
sliding mode *of the paper's sensor* (antisymmetric, PBH measure 0.0046 once the asymmetry
breaks the mirror), so that both designs start from the same state.

Prediction, from each design's own certificate on the perturbed parameter set
(``observer_sliding_hurwitz``): a design it does not certify loses the fault -- the run stops
at the estimate-error threshold ``stop_slip_error`` d_max (terminal monitor
``experiments.monitors.estimate_error_stop``) or one of :data:`OBSERVER_CLAIMS` fails; a
certified design ends its run with its slip-rate error inside the envelope of its certified
rate and keeps :data:`OBSERVER_CLAIMS`.  Verdict ``prediction_<design>`` for each; every other
verdict of the controlled loop is reported per design.

The horizon is 30 days (quick: :data:`QUICK_DAYS`): the paper's estimate leaves the fault within
days (0.55 mm of slip error at day 6.3, when the fault itself has slipped 26 um), while the
certified designs' verdicts are decided against tolerances relative to r(t), which needs r to
have grown (:data:`QUICK_DAYS`).  The
start error is 1e-9 m: a larger one makes the paper's estimate hover at the verge of slip
(each of its stick/slip flips makes p_bar jump and the joint plant-controller Newton fail,
docs/experiments.md), the run crawls before its error grows.  The asymmetry is 1 %: at 5 %
``paper_fault_boreholes.toml`` is no longer certified (its sliding error grows at 0.046 1/s at the
onset slip; 0.0057 1/s decay on the symmetric fault), and its 30-day run breaks
``observer_error`` (slip error 5.8e-5 m), so its prediction holds there too (docs/experiments.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from experiments import controlled
from experiments.figures import DAY, save
from experiments.runner import Experiment, RunContext
from passivity_cert.model.parameters import ParameterSet, embedded_sets, load_parameters

UNCERTIFIED = "paper_fault.toml"
"""The design whose sensors rank the sliding modes of the common initial error."""

DESIGNS = (UNCERTIFIED, "paper_fault_patch_sensors.toml", "paper_fault_boreholes.toml")
"""The designs compared (those embedded in this version of the package)."""

OBSERVER_CLAIMS = ("observer_error", "tracking", "aseismic")
"""The verdicts the observer certificate speaks for: the estimate follows the fault, and the
loop fed by it lags r(t) by its predicted ramp error without an earthquake.  The other
verdicts of the controlled loop (the assumption monitors, p -> p_bar) are reported: the
law's one-step well-pressure spikes where sign(xhat3) flips (docs/paper_notes.md #28) are
not the observer's to predict."""


def designs() -> tuple[str, ...]:
    """The embedded designs of :data:`DESIGNS`, in order."""
    embedded = set(embedded_sets())
    return tuple(name for name in DESIGNS if name in embedded)


QUICK_DAYS = 25.0
"""The quick run's horizon.  The certified designs' slip-error tolerance is 1 % of max r and
their slip-rate floor 10 % of max r3, so r must have grown before their verdicts discriminate.
Measured (``--set t_end_days=T``, asymmetry 1 %, e(0) = 1e-9 m), the slip error's margin
(bound / largest error) and the slip-rate error's largest ratio to its envelope:
``paper_fault_boreholes.toml`` 0.51 / 0.14 at 15 days (its prediction NOT confirmed: a slip
error of 4.6e-6 m at day 14.8 against 2.4e-6 m), 1.19 / 0.15 at 20, 2.27 / 0.07 at 25, 3.84 /
0.05 at 30; ``paper_fault_patch_sensors.toml`` 1.83 / 0.25, 3.86 / 0.93, 7.36 / 0.21, 10.8 /
0.23 (the borehole design's error peaks at day 15 and does not grow after it; at 15 days
it was 1.4e-7 m before that design's d_max = 0.35 m with per-well references, 651e71f).
The paper's design stops at day 6.3 at every horizon.  At 25 days with ``asymmetry_seed`` 1,
2, 3 every prediction is confirmed too (slip margins 2.84, 4.66, 4.49 and 7.22, 7.28, 7.51).
The three runs take about 10 s."""


def options(quick: bool) -> dict[str, Any]:
    """The controlled loop's options with the common perturbation and a 30-day horizon."""
    opts = controlled.options(quick)
    opts.update({"t_end_days": QUICK_DAYS if quick else 30.0, "initial_estimate_error": 1e-9,
                 "asymmetry": 0.01, "asymmetry_seed": 0, "stop_slip_error": 1e-3,
                 "designs": list(designs())})
    return opts


def _key(name: str) -> str:
    return name.removesuffix(".toml")


def simulate(params: ParameterSet, opts: dict[str, Any], context: RunContext):
    """Each design from the same perturbed start (no checkpoints: minutes per design)."""
    paper = load_parameters(UNCERTIFIED)
    results, extras = {}, {}
    for name in opts["designs"]:
        res, extra = controlled.closed_loop(load_parameters(name), opts,
                                            RunContext(context.progress, None), sensors=paper)
        results[_key(name)] = res
        extras[_key(name)] = extra
    return results, extras


def summarize(params: ParameterSet, results, extras, opts) -> dict[str, Any]:
    """Each design's controlled verdicts and whether its certificate predicted them."""
    per_design, verdicts = {}, {}
    for name in opts["designs"]:
        key = _key(name)
        res = results[key]
        summary = controlled.summarize(load_parameters(name), {"closed_loop": res},
                                       extras[key], opts)
        certified_rate = summary["verdicts"]["observer_error"]["certified_rate"]
        broken = sorted(k for k, v in summary["verdicts"].items()
                        if v["verdict"] != "confirmed")
        lost = sorted(set(broken) & set(OBSERVER_CLAIMS))
        if certified_rate > 0:
            ok = res.status == "success" and not lost
            claim = (f"{key}: observer certified (sliding decay rate {certified_rate:.3g} 1/s): "
                     f"the run ends, the estimate follows the fault inside its envelope and the "
                     f"loop keeps {', '.join(OBSERVER_CLAIMS)}")
        else:
            ok = res.status == "stopped" or bool(lost)
            claim = (f"{key}: observer not certified (observer_sliding_hurwitz fails): the "
                     f"estimate loses the fault (stop threshold) or the loop breaks one of "
                     f"{', '.join(OBSERVER_CLAIMS)}")
        observer = summary["verdicts"]["observer_error"]
        verdicts[f"prediction_{key}"] = {
            "verdict": "confirmed" if ok else "not confirmed", "claim": claim,
            "status": res.status, "message": res.message,
            "t_end_days": float(res.t[-1] / DAY), "broken_claims": lost,
            "other_broken_verdicts": sorted(set(broken) - set(OBSERVER_CLAIMS)),
            "max_slip_error_m": observer["max_slip_error_m"],
            "max_slip_rate_error_m_s": observer["max_slip_rate_error_m_s"],
            "certified_rate": certified_rate}
        per_design[key] = {k: summary[k] for k in (
            "t_end_days", "observer_error_max", "observer_error_x3_mirror_parts",
            "final_mean_slip_error_m", "max_slip_rate_time_days", "steps", "rejected")}
        per_design[key]["verdicts"] = summary["verdicts"]
        per_design[key]["initial_estimate"] = extras[key].get("initial_estimate")
    return {"designs": per_design, "verdicts": verdicts, "highlights": {
        key: f"{v['status']} at day {v['t_end_days']:.3g}, max slip error "
             f"{v['max_slip_error_m']:.3g} m, max slip-rate error "
             f"{v['max_slip_rate_error_m_s']:.3g} m/s, broken: "
             f"{', '.join(v['broken_claims']) or 'none'}; other verdicts broken: "
             f"{', '.join(v['other_broken_verdicts']) or 'none'}"
        for key, v in ((k.removeprefix("prediction_"), v) for k, v in verdicts.items())}}


def figures(params: ParameterSet, results, summary, out_dir: Path) -> list[Path]:
    """Fig. discrimination: slip and slip-rate error against time, every design, with the
    certified envelopes and the stop threshold."""
    import matplotlib.pyplot as plt

    opts = summary["options"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
    for name, colour in zip(opts["designs"], ("tab:red", "tab:blue", "tab:green"),
                            strict=False):
        key = _key(name)
        res = results[key]
        p = controlled.run_parameters(load_parameters(name), opts)
        s = controlled.controller_series(p, res)
        t = res.t / DAY
        e1 = np.max(np.abs(s["x1"] - s["xhat1"]), axis=1)
        e3 = np.max(np.abs(s["x3"] - s["xhat3"]), axis=1)
        verdict = summary["verdicts"][f"prediction_{key}"]
        status = "certified" if verdict["certified_rate"] > 0 else "not certified"
        label = f"{key} (observer {status})"
        axes[0].semilogy(t, np.maximum(e1, 1e-16), color=colour, label=label)
        axes[1].semilogy(t, np.maximum(e3, 1e-15), color=colour, label=label)
        envelope = summary["designs"][key]["verdicts"]["observer_error"]["slip_rate_envelope"]
        if verdict["certified_rate"] > 0:
            bound = (envelope["transient_gain"] * envelope["initial"]
                     * np.exp(-envelope["certified_rate"] * res.t) + envelope["floor"])
            axes[1].semilogy(t, bound, color=colour, ls="--", lw=1,
                             label=rf"envelope $c\lambda e(0)e^{{-\alpha t}}$ + floor, "
                                   rf"$\alpha$ = {envelope['certified_rate']:.3g} 1/s")
    axes[0].axhline(opts["stop_slip_error"] * load_parameters(UNCERTIFIED).d_max, color="k",
                    ls=":", lw=1, label="stop threshold")
    axes[0].set_ylabel(r"slip error $\max_i |x_1 - \hat x_1|$ [m]")
    axes[1].set_ylabel(r"slip-rate error $\max_i |x_3 - \hat x_3|$ [m/s]")
    for ax in axes:
        ax.set_xlabel("t [days]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"Same perturbed start (e(0) = {opts['initial_estimate_error']:g} m on the "
                 f"paper sensor's weakest mode), asymmetry {opts['asymmetry']:g}", fontsize=10)
    return save(fig, out_dir, "fig_discrimination")


EXPERIMENT = Experiment(
    name="observer_discrimination",
    description="paper's vs certified observer from the same perturbed start: does the "
                "certificate predict the run?",
    options=options, simulate=simulate, summarize=summarize, figures=figures,
    main_result=_key(UNCERTIFIED), finished=("success", "stopped"), operators=("dense",),
)
