"""Cost against the fault size: kernel, certificate, earthquake and 360-day loop up to 50 x 50.

    python benchmarks/bench_scaling.py [--sizes 10,20,30,50] [--stages kernel,certify,quake,loop]
                                       [--days 360] [--feedback observer|full] [--timeout S]

Every (size, stage) runs in its own process (``benchmarks/fault_cases.py``) on the paper's
fault generated on an N x N grid with the cutde kernel (3 x 3 km, four wells, L1 = 0,
L2 = 1): ``kernel`` builds the parameter set from a cold kernel cache, ``certify`` runs
``passivity_cert.certify.certify``, ``quake`` the 60 s uncontrolled earthquake
(event-driven, rtol 1e-6), ``loop`` the actuated closed loop of the ``controlled``
experiment for ``--days`` days.  Printed per stage: wall seconds and peak resident memory
(``resource.getrusage``, the whole process) for each n = N^2, and the exponent b of a
least-squares fit wall ~ n^b over the sizes that finished.  A stage over ``--timeout`` is
reported as such (and left out of the fit).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from fault_cases import run_case

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def stage_args(stage: str, size: int, days: float, feedback: str) -> list[str]:
    grid = [str(size), str(size)]
    return {"kernel": ["kernel", *grid], "certify": ["certify", *grid],
            "quake": ["quake", *grid, "60", "1e-6"],
            "loop": ["loop", *grid, str(days), feedback]}[stage]


def exponent(ns: list[int], walls: list[float]) -> float | None:
    if len(ns) < 2:
        return None
    return float(np.polyfit(np.log(ns), np.log(walls), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,20,30,50", help="grid sides N (n = N^2)")
    ap.add_argument("--stages", default="kernel,certify,quake,loop")
    ap.add_argument("--days", type=float, default=360.0)
    ap.add_argument("--feedback", default="observer", choices=("observer", "full"))
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per stage")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"{'stage':<8} {'n':>5} {'wall s':>9} {'peak MB':>8}  detail", flush=True)
    for stage in args.stages.split(","):
        done_n, done_wall = [], []
        for size in sizes:
            row = run_case(stage_args(stage, size, args.days, args.feedback), ROOT,
                           args.timeout)
            n = size * size
            if "wall_s" in row:
                done_n.append(n)
                done_wall.append(row["wall_s"])
            detail = row.get("error", "")
            if stage == "quake" and "events" in row:
                detail = f"{row['events']} events, {row['steps']} steps, {row['status']}"
            if stage == "loop" and "steps" in row:
                detail = (f"{row['t_end_days']:.0f} days, {row['steps']} steps, "
                          f"{row['evaluations']} joint-step evaluations, {row['status']}")
            if stage == "certify" and "certified" in row:
                detail = f"certified {row['certified']} {row['failed'] or ''}"
            wall = f"{row['wall_s']:9.2f}" if "wall_s" in row else f"{'-':>9}"
            peak = f"{row['peak_rss_mb']:8.0f}" if "peak_rss_mb" in row else f"{'-':>8}"
            print(f"{stage:<8} {n:>5} {wall} {peak}  {detail}", flush=True)
        b = exponent(done_n, done_wall)
        print(f"{stage:<8} {'fit':>5} wall ~ n^{b:.2f}" if b is not None else
              f"{stage:<8} {'fit':>5} (fewer than two sizes)", flush=True)


if __name__ == "__main__":
    main()
