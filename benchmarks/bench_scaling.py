"""Cost against the fault size: kernel, certificate, earthquake and 360-day loop up to 50 x 50.

    python benchmarks/bench_scaling.py [--sizes 10,20,30,50] [--stages kernel,certify,quake,loop]
                                       [--days 360] [--feedback observer|full] [--timeout S]
                                       [--markdown FILE]

Every (size, stage) runs in its own process (``benchmarks/fault_cases.py``) on the paper's
fault generated on an N x N grid with the cutde kernel (3 x 3 km, four wells, L1 = 0,
L2 = 1): ``kernel`` builds the parameter set from a cold kernel cache, ``certify`` runs
``passivity_cert.certify.certify``, ``quake`` the 60 s uncontrolled earthquake
(event-driven, rtol 1e-6), ``loop`` the actuated closed loop of the ``controlled``
experiment for ``--days`` days.  Printed per stage: CPU and wall seconds of the stage (the
kernel build excluded from the other stages) and the peak resident memory
(``resource.getrusage``, the whole process) for each n = N^2, and the exponent b of a
least-squares fit cpu ~ n^b over the sizes that finished (CPU seconds: on the shared
machine the wall time moves with the other jobs).  A stage over ``--timeout`` is reported as
such (and left out of the fit).  ``--markdown FILE`` also writes the table as Markdown
(``benchmarks/scaling.md`` is the one quoted in the docs).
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


def exponent(ns: list[int], seconds: list[float]) -> float | None:
    """b of the least-squares fit seconds ~ n^b (None below two sizes)."""
    if len(ns) < 2:
        return None
    return float(np.polyfit(np.log(ns), np.log(seconds), 1)[0])


def detail(stage: str, row: dict) -> str:
    """What the stage did (events, steps, verdict), or its error."""
    if stage == "quake" and "events" in row:
        return f"{row['events']} events, {row['steps']} steps, {row['status']}"
    if stage == "loop" and "steps" in row:
        return (f"{row['t_end_days']:.0f} days, {row['steps']} steps, "
                f"{row['evaluations']} joint-step evaluations, {row['status']}")
    if stage == "certify" and "certified" in row:
        return ("certified" if row["certified"] else
                "not certified: " + ", ".join(row["failed"]))
    return row.get("error", "")


def _cell(row: dict, key: str, fmt: str) -> str:
    return format(row[key], fmt) if key in row else "-"


def markdown(sizes: list[int], stages: list[str], rows: dict[tuple[str, int], dict]) -> str:
    """The table of CPU s (wall s), peak MB per stage and n, with the fitted CPU exponents."""
    ns = [size * size for size in sizes]
    lines = ["| stage | " + " | ".join(f"n = {n}" for n in ns) + " | fit (CPU) |",
             "|---" * (len(ns) + 2) + "|"]
    for stage in stages:
        cells, done_n, done_cpu = [], [], []
        for size, n in zip(sizes, ns, strict=True):
            row = rows[stage, size]
            if "cpu_s" in row:
                done_n.append(n)
                done_cpu.append(row["cpu_s"])
                text = detail(stage, row)
                cells.append(f"{row['cpu_s']:.3g} s ({row['wall_s']:.3g} s wall), "
                             f"{row['peak_rss_mb']:.0f} MB" + (f"; {text}" if text else ""))
            else:
                cells.append(detail(stage, row) or "-")
        b = exponent(done_n, done_cpu)
        lines.append(f"| {stage} | " + " | ".join(cells)
                     + f" | {'-' if b is None else f'n^{b:.2f}'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,20,30,50", help="grid sides N (n = N^2)")
    ap.add_argument("--stages", default="kernel,certify,quake,loop")
    ap.add_argument("--days", type=float, default=360.0)
    ap.add_argument("--feedback", default="observer", choices=("observer", "full"))
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per stage")
    ap.add_argument("--markdown", type=Path, default=None,
                    help="also write the table as Markdown to this file")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    stages = args.stages.split(",")
    rows: dict[tuple[str, int], dict] = {}
    print(f"{'stage':<8} {'n':>5} {'cpu s':>9} {'wall s':>9} {'peak MB':>8}  detail",
          flush=True)
    for stage in stages:
        done_n, done_cpu = [], []
        for size in sizes:
            row = rows[stage, size] = run_case(stage_args(stage, size, args.days,
                                                          args.feedback), ROOT, args.timeout)
            n = size * size
            if "cpu_s" in row:
                done_n.append(n)
                done_cpu.append(row["cpu_s"])
            print(f"{stage:<8} {n:>5} {_cell(row, 'cpu_s', '9.2f'):>9} "
                  f"{_cell(row, 'wall_s', '9.2f'):>9} {_cell(row, 'peak_rss_mb', '8.0f'):>8}  "
                  f"{detail(stage, row)}", flush=True)
        b = exponent(done_n, done_cpu)
        print(f"{stage:<8} {'fit':>5} cpu ~ n^{b:.2f}" if b is not None else
              f"{stage:<8} {'fit':>5} (fewer than two sizes)", flush=True)
    if args.markdown is not None:
        args.markdown.write_text(markdown(sizes, stages, rows))
        print(f"table written to {args.markdown}")


if __name__ == "__main__":
    main()
