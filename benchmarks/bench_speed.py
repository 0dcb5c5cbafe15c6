"""Before/after speed of the simulator on the paper's fault, measured side by side in one run.

    python benchmarks/bench_speed.py [--baseline DIR] [--cases quake,quake_default,fs,obs,...]
                                     [--timeout S] [--repeat R]

``--baseline DIR`` is another checkout of this repository (e.g. ``git worktree add
/tmp/baseline <commit>``); every case then runs twice, each in its own process, one importing
``sim`` from this checkout and one from DIR, alternately, so both see the same machine load.
Cases (``benchmarks/fault_cases.py``):

* ``quake``: the 60 s uncontrolled earthquake, event-driven, at the experiment's tolerances
  (rtol 1e-8); ``quake_default``: the same at the default rtol 1e-6;
* ``fs``: the 360-day actuated loop of ``python -m experiments controlled --set
  observer=false`` (full state); ``obs``: the same with the high-gain observer (the paper's
  loop); ``quake400``, ``obs400``: the earthquake (rtol 1e-6) and the observer loop on the
  paper's fault generated on a 20 x 20 grid (n = 400, ``benchmarks/fault_cases.py``);
  ``quake2500``: the earthquake on the 50 x 50 grid (n = 2500; each process builds the
  kernel first, ~100 s, not counted).

Printed: wall and CPU time of the integration (compilation excluded, and reported apart: a
first tiny run loads the kernels), the ratios baseline / new (the CPU ratio moves less with
the load of other jobs), and the results that must agree (final mean slip, worst |mean
slip - r(t)|, peak slip rate, the earthquake's event count).  A case that exceeds
``--timeout`` is reported as such.  ``--repeat R`` runs R alternating pairs per case and adds
a row of the median seconds (one pair's ratio can be off by 30 % on a shared machine).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from fault_cases import run_case

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

CASES = {
    "quake": ["quake", "paper", "60", "1e-8"],
    "quake_default": ["quake", "paper", "60", "1e-6"],
    "fs": ["loop", "paper", "360", "full"],
    "obs": ["loop", "paper", "360", "observer"],
    "quake400": ["quake", "20", "20", "60", "1e-6"],
    "obs400": ["loop", "20", "20", "360", "observer"],
    "quake2500": ["quake", "50", "50", "60", "1e-6"],
}


def _cell(row: dict, key: str, fmt: str) -> str:
    return "-" if key not in row else format(row[key], fmt)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, default=None, help="checkout to compare with")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per case")
    ap.add_argument("--repeat", type=int, default=1,
                    help="alternating pairs per case (then also a row of medians)")
    args = ap.parse_args()
    trees = [("new", ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline
                               else [])
    print(f"{'case':<14} {'tree':<9} {'wall s':>8} {'cpu s':>8} {'compile s':>9} {'ratio':>6} "
          f"{'cpu ratio':>9} "
          f"{'steps':>6} {'events':>6} {'final mean slip m':>18} {'worst track m':>14} "
          f"{'peak m/s':>12}  status")
    for name in args.cases.split(","):
        runs: dict[str, list[dict]] = {label: [] for label, _ in trees}
        for _ in range(args.repeat):
            rows = {label: run_case(CASES[name], tree, args.timeout) for label, tree in trees}
            for label, row in rows.items():
                runs[label].append(row)
            _print_pair(name, rows)
        if args.repeat > 1:
            _print_pair(f"{name}:median", {label: _median(rows) for label, rows in runs.items()})


def _median(rows: list[dict]) -> dict:
    """The first row with the wall and CPU seconds replaced by the medians of all rows."""
    done = [row for row in rows if "wall_s" in row]
    if not done:
        return rows[0]
    out = dict(done[0])
    for key in ("wall_s", "cpu_s", "compile_s"):
        values = [row[key] for row in done if key in row]
        if values:
            out[key] = float(np.median(values))
    return out


def _print_pair(name: str, rows: dict[str, dict]) -> None:
    base = rows.get("baseline", {})
    for label, row in rows.items():
        ratio = cpu_ratio = ""
        if label == "new" and "wall_s" in base and "wall_s" in row:
            ratio = f"{base['wall_s'] / row['wall_s']:.1f}x"
        if label == "new" and "cpu_s" in base and "cpu_s" in row:
            cpu_ratio = f"{base['cpu_s'] / row['cpu_s']:.1f}x"
        print(f"{name:<14} {label:<9} {_cell(row, 'wall_s', '8.2f'):>8} "
              f"{_cell(row, 'cpu_s', '8.2f'):>8} "
              f"{_cell(row, 'compile_s', '9.2f'):>9} {ratio:>6} {cpu_ratio:>9} "
              f"{_cell(row, 'steps', '6d'):>6} {_cell(row, 'events', '6d'):>6} "
              f"{_cell(row, 'final_mean_slip', '18.10f'):>18} "
              f"{_cell(row, 'worst_tracking', '14.6e'):>14} "
              f"{_cell(row, 'peak_rate', '12.8e'):>12}  "
              f"{row.get('status', row.get('error', ''))}", flush=True)


if __name__ == "__main__":
    main()
