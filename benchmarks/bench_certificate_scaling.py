"""Per-check cost of one ``certify(p)`` call against the fault size, side by side with a baseline.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_certificate_scaling.py \
        [--sizes 10,20,30,50] [--baseline /path/to/other/checkout]

The paper's fault on an N x N grid as a user writes it (``paper_fault.toml`` with ``[fault]
nx = nz = N``, ``kernel = "cutde"`` and ``l_delta`` omitted, so the tightest bound is used:
``fault_cases.fault_parameters``), loaded once per size and tree (not timed: fault generation
is the model stage of ``bench_scaling.py``).  Each size runs in a fresh interpreter per tree,
the trees alternating, so that a baseline checkout (``git worktree add /tmp/base <commit>``) and
this one share the machine's load; on a shared machine compare the ratios, and the CPU
seconds (``time.process_time`` per check: one BLAS thread, so waiting for a core is not
counted) rather than the wall time.  Prints one markdown table per size: CPU seconds per
check, status and margin (10 significant digits) of each tree, the ratio, and both totals
(CPU and wall).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

_CHILD = r"""
import json, sys, time, types, importlib
sys.path.insert(0, sys.argv[2])
from fault_cases import fault_parameters
certify_module = importlib.import_module("passivity_cert.certify")
certify_module.time = types.SimpleNamespace(perf_counter=time.process_time)
nx = int(sys.argv[1])
p = fault_parameters(nx, nx)
wall = time.perf_counter()
cert = certify_module.certify(p)
wall = time.perf_counter() - wall
print(json.dumps({"wall": wall, "cpu": cert.timing_s["total"],
                  "checks": [[c.id, cert.timing_s[c.id], c.status.value, c.margin.absolute]
                             for c in cert.checks]}))
"""


def run(tree: Path, nx: int) -> dict:
    """One certify(p) at nx x nx in a fresh interpreter importing ``tree``'s passivity_cert."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    here = str(Path(__file__).resolve().parent)
    out = subprocess.run([sys.executable, "-c", _CHILD, str(nx), here], env=env, cwd=tree,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(nx: int, new: dict, base: dict | None) -> str:
    head = f"n = {nx * nx}: CPU s per check"
    rows = [f"| {head} | this tree | status, margin |"
            + (" baseline | status, margin | ratio |" if base else ""),
            "|---|---:|---|" + ("---:|---|---:|" if base else "")]
    old = {c[0]: c for c in base["checks"]} if base else {}
    for cid, t, status, margin in new["checks"]:
        row = f"| {cid} | {t:.2f} | {status} {margin:.10g} |"
        if base:
            _, tb, sb, mb = old[cid]
            row += f" {tb:.2f} | {sb} {mb:.10g} | {tb / t if t > 0 else float('nan'):.1f} |"
        rows.append(row)
    total = f"| **total CPU (wall)** | {new['cpu']:.1f} ({new['wall']:.1f}) | |"
    if base:
        total += (f" {base['cpu']:.1f} ({base['wall']:.1f}) | | "
                  f"{base['cpu'] / new['cpu']:.1f} |")
    return "\n".join([*rows, total])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,20,30,50", help="grid sizes N (n = N^2)")
    ap.add_argument("--baseline", type=Path, default=None, help="another checkout to compare")
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    for nx in (int(s) for s in args.sizes.split(",")):
        base = run(args.baseline.resolve(), nx) if args.baseline else None
        new = run(here, nx)
        print(table(nx, new, base), "\n", flush=True)


if __name__ == "__main__":
    main()
