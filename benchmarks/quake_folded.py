"""The 60 s uncontrolled earthquake on a large uniform fault, mirror folded (issue #23 item 2).

    python benchmarks/quake_folded.py NX NZ [--t-end 60] [--rtol 1e-6] [--markdown FILE]

One process, one BLAS thread; each stage timed in CPU seconds (wall beside it) with the peak
resident memory after it:

1. ``plant``: ``passivity_cert.model.folded.folded_fault`` on the paper's 3 x 3 km fault
   (``paper_fault.toml``'s ``[fault]`` with ``kernel = "cutde"`` on NX x NZ): the cutde strike
   rows (nz n pair evaluations), the folded K_s,R ((n/2)^2, from the 2 nx - 1 blocks), the
   stress-drop solve and the eigh of n/2 for H_R;
2. ``start``: ``sim.mirror.folded_plant``: the folded FrictionSystem and u*_R (a solve of n/2);
3. ``compile``: ``sim.lcp.warm_up`` (the numba kernels loaded from numba's cache or compiled;
   no integration at full size);
4. ``quake``: ``sim.events.integrate`` on the folded system for T s at RTOL, atol 1e-3 RTOL
   (the ``bench_scaling`` quake stage uses 1e-6, the ``uncontrolled`` experiment 1e-8), with
   the chattering limit raised to the folded element count: the arrest front sticks every
   element once, up to a few hundred of them within one chattering window (0.06 s) at
   100 x 100, which the default limit of 200 transitions per window stopped as
   "chattering".

The mean slip is that of the n elements (the folded state is mirror symmetric: its mean over
R); the events are counted on the full fault (twice the folded run's).  Nothing n x n is ever
formed.  The research group publishes 238-239 mm at 100 x 100 (issue #23).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import resource
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _timed(stages: dict[str, Any], name: str, run: Any) -> Any:
    wall, cpu = time.perf_counter(), time.process_time()
    out = run()
    stages[name] = {"cpu_s": round(time.process_time() - cpu, 2),
                    "wall_s": round(time.perf_counter() - wall, 2),
                    "peak_rss_mb": round(_rss_mb(), 1)}
    return out


def run(nx: int, nz: int, t_end: float, rtol: float) -> dict[str, Any]:
    """The four stages on an NX x NZ grid; a JSON-able dict."""
    from passivity_cert.model.folded import folded_fault
    from passivity_cert.model.parameters import _friction_law
    from sim.events import CHATTER_LIMIT, integrate
    from sim.lcp import warm_up
    from sim.mirror import folded_plant

    raw = tomllib.loads(resources.files("passivity_cert.data").joinpath(
        "paper_fault.toml").read_text())
    section = dict(raw["fault"], nx=nx, nz=nz, kernel="cutde")
    del section["kernel_scale"]
    stages: dict[str, Any] = {}
    fault = _timed(stages, "plant", lambda: folded_fault(section))
    law = _friction_law(raw["friction"], fault.n)
    reduction = _timed(stages, "start", lambda: folded_plant(fault, law))
    system, x0 = reduction.system, reduction.x0
    _timed(stages, "compile", warm_up)
    limit = max(CHATTER_LIMIT, system.n)
    res = _timed(stages, "quake", lambda: integrate(system, (0.0, t_end), x0, rtol=rtol,
                                                   atol=1e-3 * rtol, chatter_limit=limit))
    peak = res.peak_slip_rate
    return {"nx": nx, "nz": nz, "n": fault.n, "folded_n": system.n, "t_end": t_end,
            "rtol": rtol, "stages": stages,
            "total_cpu_s": round(sum(s["cpu_s"] for s in stages.values()), 1),
            "memory_estimate_mb": round(fault.memory_bytes / 2**20),
            "rescale_factor": fault.rescale_factor, "status": res.status,
            "events": 2 * len(res.events), "steps": res.counters["steps"],
            "rhs_evals": res.counters["rhs_evals"], "chatter_limit": limit,
            "message": res.message,
            "final_mean_slip_m": float(np.mean(res.slip[-1] - res.slip[0])),
            "peak_rate_m_s": peak.value, "peak_time_s": peak.time}


def markdown_row(out: dict[str, Any]) -> str:
    """One table row: grid, the stages' CPU (wall) seconds and memory, the results."""
    cells = [f"{out['nx']} x {out['nz']} (n = {out['n']}, folded {out['folded_n']})"]
    for name in ("plant", "start", "compile", "quake"):
        s = out["stages"][name]
        cells.append(f"{s['cpu_s']:g} s ({s['wall_s']:g} s wall)")
    peak = max(s["peak_rss_mb"] for s in out["stages"].values())
    cells += [f"{out['total_cpu_s']:g} s",
              f"{peak:.0f} MB (estimate {out['memory_estimate_mb']} MB)",
              f"{out['events']} events, {out['steps']} steps, {out['status']}",
              f"{1e3 * out['final_mean_slip_m']:.2f} mm", f"{out['peak_rate_m_s']:.6f} m/s"]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("nx", type=int)
    ap.add_argument("nz", type=int)
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--markdown", type=Path, help="append the table row to this file")
    args = ap.parse_args(argv)
    out = run(args.nx, args.nz, args.t_end, args.rtol)
    print(json.dumps(out))
    if args.markdown:
        with args.markdown.open("a") as fh:
            fh.write(markdown_row(out) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
