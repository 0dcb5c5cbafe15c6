"""How far per-well references r_i(t) = w_i r(t) carry the quasi-static path (issue 21, item 3).

The law of Theorem 3 follows one reference for every well, C_t x = r 1_q (eqs. Ct, ref);
``passivity-cert design --reference`` measures how far that path is proved for the generated
well layouts (docs/certificates.md, "The paper's target").  This study asks whether weights
per well (one per depth row of wells, element mean of C_p w equal to 1, so that r stays the
fault's mean slip) reach the paper's 0.5 m.

Prediction (floating point): the equilibrium of ``passivity_cert.checks.feasibility`` with
C_t x = w r, followed from x = 0, p = 0 by natural continuation in r (Newton from the previous
root), stopped where an element's effective stress sigma' - C_p p falls below
``actuation.effective_stress_margin``, a well pressure p_inf = p + C_h^-1 (dp/dr) r3 leaves the
pumps' bounds, or Newton fails.  Natural continuation can step across a fold onto another
branch; the proof cannot.

Proof: ``pressure_feasibility`` of the set with ``reference.well_weights`` w, which proves the
per-well path through the change of variables C_p' = C_p diag(w), p' = p / w
(:mod:`passivity_cert.checks.per_well_reference`); the largest proved d_max is found by
bisection below the predicted reach.

    python benchmarks/per_well_references.py [--params FILE] [--d-max M] [--steps N]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from passivity_cert.checks.feasibility import check_pressure_feasibility
from passivity_cert.design.well_weights import (
    best_row_weights,
    depth_rows,
    predicted_reach,
    unit_mean,
)
from passivity_cert.model.parameters import ParameterSet, load_parameters
from passivity_cert.results import Status


def weighted(params: ParameterSet, w: np.ndarray, d_max: float) -> ParameterSet:
    """``params`` with per-well references w and reference.d_max = d_max."""
    return dataclasses.replace(params, well_weights=np.asarray(w, dtype=float), d_max=d_max)


def proved_reach(params: ParameterSet, w: np.ndarray, predicted: float, steps: int = 6
                 ) -> str:
    """The largest d_max <= predicted for which pressure_feasibility proves the per-well path
    (bisection), or the smallest one tried that failed when every trial fails."""
    lo, hi = 0.0, predicted
    if check_pressure_feasibility(weighted(params, w, hi)).status is Status.PASS:
        return f"{hi:.4f}"
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok = check_pressure_feasibility(weighted(params, w, mid)).status is Status.PASS
        lo, hi = (mid, hi) if ok else (lo, mid)
    return f"{lo:.4f}" if lo > 0.0 else f"none (< {hi:.4g} fails)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default="paper_fault_boreholes.toml")
    ap.add_argument("--d-max", type=float, default=0.6, help="largest mean slip tried (m)")
    ap.add_argument("--steps", type=int, default=240, help="continuation steps up to --d-max")
    ap.add_argument("--evaluations", type=int, default=60, help="Nelder-Mead evaluations")
    args = ap.parse_args(argv)
    params = dataclasses.replace(load_parameters(args.params), well_weights=None)
    rows = depth_rows(params)
    depth = (rows - rows.mean()) / max(np.ptp(rows), 1)
    t0 = time.process_time()

    def profile(w: np.ndarray) -> str:
        return " ".join(f"{w[rows == j][0]:.3f}" for j in range(rows.max() + 1))

    print(f"{params.name}: {params.q} wells in {rows.max() + 1} depth rows; floating-point "
          f"continuation to {args.d_max} m in {args.steps} steps (not a proof)")
    print("| weights per depth row (shallow first) | predicted reach (m) | what stops it | "
          "proved d_max (m) |")
    print("|---|---|---|---|")
    for a in (0.0, 0.5, 1.0, 1.5):
        w = unit_mean(params, 1.0 + a * depth)
        got, why = predicted_reach(params, w, args.d_max, args.steps)
        print(f"| {profile(w)} (linear, a = {a}) | {got:.4f} | {why} | "
              f"{proved_reach(params, w, got)} |", flush=True)
    found = best_row_weights(params, args.d_max, args.steps, args.evaluations)
    print(f"| {profile(found.weights)} (Nelder-Mead, {found.evaluations} evaluations) | "
          f"{found.predicted:.4f} | {found.why} | "
          f"{proved_reach(params, found.weights, found.predicted)} |")
    print(f"CPU {time.process_time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
