"""Cost against the fault size per stage and K_s operator: N x N grids up to 100 x 100.

    python benchmarks/bench_scaling.py [--sizes 10,20,50,100] [--operators dense,fft,hmatrix]
        [--stages kernel,model,certify,quake,loop] [--days 360] [--feedback observer|full]
        [--timeout S] [--cap S] [--lock FILE] [--json FILE] [--markdown FILE]
        [--figure FILE.png]
    python benchmarks/bench_scaling.py --from-json FILE [--markdown FILE] [--figure FILE.png]

Every (size, stage, operator) runs in its own process, one at a time
(``benchmarks/fault_cases.py`` with ``--operator``), on the paper's fault generated on an
N x N grid with the cutde kernel (3 x 3 km, four wells, L1 = 0, L2 = 1):

- ``kernel``: K_s alone as the operator (``operators.fault_kernel_operator``, cold cache);
- ``model``: the parameter set (``fault_cases.py kernel``: the generator, K_s built by the
  operator, M, K, H dense);
- ``certify``: ``passivity_cert.certify.certify``;
- ``quake``: the 60 s uncontrolled earthquake (event-driven, rtol 1e-6);
- ``loop``: the actuated closed loop of the ``controlled`` experiment for ``--days`` days.

A stage runs only where it can (:func:`availability`): the parameter generator's n limit
(``fault.MAX_ELEMENTS``, dense n x n matrices) for every stage but ``kernel``, and the memory
guard ``operators.require_memory`` of the operator; otherwise its row says why ("not
available: ...").  A stage over ``--timeout`` (wall seconds) is a ``timeout`` row and the
larger sizes of that stage and operator are ``skipped`` rows.  ``--cap S``: a loop stage
stops itself after S wall seconds of integration and its row reports how far it got (day,
steps, CPU s; status "stopped", never a pass); a loop stage appends its progress about every
minute to ``FILE.progress`` beside the ``--json`` FILE, and a loop stopped by ``--timeout``
or a failure keeps the last progress line in its record.  ``--lock FILE``: every stage from
``--lock-n`` elements on (default 2500) runs holding an exclusive ``flock`` on FILE (the
machine's big-memory lock), taken and released per stage.  Sizes run smallest first, all
stages and operators of a size before the next size.

``--json FILE`` saves every record as it finishes (a stopped run keeps what it measured); an
existing FILE's records are kept unless re-measured (same stage, size, operator), so several
runs can fill one file.  ``--from-json FILE`` redraws the tables and figure from saved
measurements without running anything.  The tables, fits, targets and figure:
``benchmarks/scaling_report.py``.
"""

from __future__ import annotations

import argparse
import datetime
import fcntl
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import scaling_report as report
from fault_cases import run_case

from passivity_cert.model import fault, operators
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operator_base import require_memory_bytes

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


@dataclass(frozen=True)
class Plan:
    """One (stage, grid side, operator) and why it cannot run (None: it can)."""

    stage: str
    size: int
    operator: str
    unavailable: str | None


def availability(stage: str, size: int, operator: str,
                 available: int | None = None) -> str | None:
    """Why ``stage`` cannot run on a ``size`` x ``size`` grid with ``operator`` (None: it can).

    Every stage but ``kernel`` needs the parameter set, which the generator builds densely
    up to ``fault.MAX_ELEMENTS`` elements, except the quake with ``fft`` (on an even grid
    ``fault_cases`` runs the mirror-folded plant built from the operator's blocks) and the
    model, certificate and loop with ``fft`` on an even grid (the mirror build of the
    parameter set, ``passivity_cert.model.mirror``, within ``fault.mirror_memory_estimate``;
    the loop's own step operators come on top of it); every
    stage needs the operator's memory
    (``operators.require_memory``; ``available`` bytes, None: ``/proc/meminfo``).
    """
    n = size * size
    folded = stage == "quake" and operator == "fft" and size % 2 == 0   # no n x n
    mirrored = stage in ("model", "certify", "loop") and operator == "fft" and size % 2 == 0
    if stage != "kernel" and n > fault.MAX_ELEMENTS and not (folded or mirrored):
        return ("not available: the parameter generator stores dense n x n matrices "
                f"(n <= {fault.MAX_ELEMENTS})")
    try:
        operators.require_memory(operator, size, size, available=available)
        if mirrored and n > fault.MAX_ELEMENTS:
            require_memory_bytes(fault.mirror_memory_estimate(size, size),
                                 "the mirror build of the parameter set", "fault.nx",
                                 available=available)
    except ParameterError as exc:
        return f"not available: {exc}"
    return None


def plan(sizes: list[int], stages: list[str], kinds: list[str],
         available: int | None = None) -> list[Plan]:
    """Every (size, stage, operator), smallest size first, with its availability."""
    return [Plan(stage, size, kind, availability(stage, size, kind, available))
            for size in sorted(sizes) for stage in stages for kind in kinds]


def stage_args(stage: str, size: int, operator: str, days: float, feedback: str,
               cap: float | None = None, progress: Path | None = None) -> list[str]:
    """The ``fault_cases.py`` arguments of one stage (``cap``, ``progress``: the loop's)."""
    grid = [str(size), str(size)]
    case = {"kernel": ["operator", *grid], "model": ["kernel", *grid],
            "certify": ["certify", *grid], "quake": ["quake", *grid, "60", "1e-6"],
            "loop": ["loop", *grid, str(days), feedback]}[stage]
    loop = [] if stage != "loop" else (
        ([] if cap is None else ["--cap", f"{cap:g}"])
        + ([] if progress is None else ["--progress", str(progress)]))
    return [*case, "--operator", operator, *loop]


def last_progress(path: Path | None) -> dict[str, Any] | None:
    """The last progress line a loop stage appended to ``path`` (None: none)."""
    if path is None or not path.exists():
        return None
    lines = path.read_text().strip().splitlines()
    return json.loads(lines[-1]) if lines else None


def big_memory_lock(path: Path | None, n: int, from_n: int) -> Any:
    """An open file holding an exclusive ``flock`` on ``path`` when ``n >= from_n`` (closing
    it releases the lock), else None."""
    if path is None or n < from_n:
        return None
    handle = open(path, "a")     # held for the stage, closed by the caller
    fcntl.flock(handle, fcntl.LOCK_EX)
    return handle


def commit() -> str:
    """The short commit of the measured tree, ``+dirty`` with uncommitted tracked changes."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True,
                              text=True).stdout.strip()
    return git("rev-parse", "--short", "HEAD") + (
        "+dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M:%S")


def measure(item: Plan, args: argparse.Namespace, meta: dict[str, str],
            skip: str | None) -> dict[str, Any]:
    """Run (or explain) one plan item; its record."""
    record: dict[str, Any] = {"stage": item.stage, "size": item.size, "n": item.size ** 2,
                              "operator": item.operator, **meta, "started_utc": _now()}
    if item.unavailable is not None or skip is not None:
        status = report.NOT_AVAILABLE if item.unavailable else report.SKIPPED
        return {**record, "status": status, "reason": item.unavailable or skip}
    progress = None if args.json is None or item.stage != "loop" else \
        args.json.with_name(args.json.name + ".progress")
    if progress is not None:
        progress.unlink(missing_ok=True)
    lock = big_memory_lock(args.lock, item.size ** 2, args.lock_n)
    try:
        record["started_utc"] = _now()
        record["load_start"] = os.getloadavg()[0]
        result = run_case(stage_args(item.stage, item.size, item.operator, args.days,
                                     args.feedback, args.cap, progress), ROOT, args.timeout)
        record["load_end"] = os.getloadavg()[0]
    finally:
        if lock is not None:
            lock.close()
    if "error" not in result:
        return {**record, "status": report.DONE, "reason": "", "result": result}
    status = report.TIMEOUT if "timeout_s" in result else report.FAILED
    reason = (f"stopped after {args.timeout:g} s wall (--timeout)" if status == report.TIMEOUT
              else f"failed: {result['error']}")
    last = last_progress(progress)
    return {**record, "status": status, "reason": reason, "result": {},
            **({} if last is None else {"progress": last})}


def run(items: list[Plan], args: argparse.Namespace, kept: list[dict[str, Any]]
        ) -> list[dict[str, Any]]:
    """Measure ``items`` one process at a time, saving after each; all records."""
    meta = {"command": "python benchmarks/bench_scaling.py " + " ".join(sys.argv[1:]),
            "commit": commit()}
    records = {report.key(r): r for r in kept}
    stopped: dict[tuple[str, str], str] = {}
    print(f"{'stage':<8} {'operator':<8} {'n':>6} {'cpu s':>9} {'wall s':>9} "
          f"{'peak MB':>8}  detail", flush=True)
    for item in items:
        rec = measure(item, args, meta, stopped.get((item.stage, item.operator)))
        if rec["status"] == report.TIMEOUT:
            stopped[item.stage, item.operator] = (f"skipped: n = {rec['n']} stopped after "
                                                  f"{args.timeout:g} s")
        records[report.key(rec)] = rec
        res = rec.get("result", {})
        cells = [report.number(res, name, fmt) for name, fmt in
                 (("cpu_s", "9.2f"), ("wall_s", "9.2f"), ("peak_rss_mb", "8.0f"))]
        print(f"{item.stage:<8} {item.operator:<8} {rec['n']:>6} {cells[0]:>9} {cells[1]:>9} "
              f"{cells[2]:>8}  {report.detail(rec)}", flush=True)
        if args.json is not None:
            report.save(args.json, list(records.values()))
    return list(records.values())


def _list(choices: tuple[str, ...]) -> Any:
    def parse(value: str) -> list[str]:
        items = value.split(",")
        bad = [v for v in items if v not in choices]
        if bad:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list of "
                                             f"{', '.join(choices)}, got {bad[0]!r}")
        return items
    return parse


def _sizes(value: str) -> list[int]:
    try:
        sizes = [int(s) for s in value.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated grid sides N >= 1, got "
                                         f"{value!r}")
    return sizes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=_sizes, default=[10, 20, 50, 100],
                    help="grid sides N (n = N^2)")
    ap.add_argument("--operators", type=_list(report.OPERATORS), default=["dense", "fft"])
    ap.add_argument("--stages", type=_list(report.STAGES), default=list(report.STAGES))
    ap.add_argument("--days", type=float, default=360.0)
    ap.add_argument("--feedback", default="observer", choices=("observer", "full"))
    ap.add_argument("--timeout", type=float, default=3600.0, help="wall seconds per stage")
    ap.add_argument("--cap", type=float, default=None,
                    help="loop stages stop themselves after this many wall seconds of "
                         "integration and report how far they got")
    ap.add_argument("--lock", type=Path, default=None,
                    help="hold an exclusive flock on this file during big stages")
    ap.add_argument("--lock-n", type=int, default=2500,
                    help="the element count from which --lock applies")
    ap.add_argument("--json", type=Path, default=None,
                    help="save the measurements here as they finish (kept if it exists)")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="draw the tables and figure from this file; run nothing")
    ap.add_argument("--markdown", type=Path, default=None, help="write the document here")
    ap.add_argument("--figure", type=report.figure_path, default=None,
                    help="write the figure here (.png or .pdf; both are written)")
    args = ap.parse_args(argv)
    if args.from_json is not None and args.json is not None:
        ap.error("--from-json draws saved measurements; --json is for a run")
    try:
        if args.from_json is not None:
            records = report.load(args.from_json)
        else:
            kept = report.load(args.json) if args.json is not None and args.json.exists() \
                else []
            records = run(plan(args.sizes, args.stages, args.operators), args, kept)
        print(report.render(records, args.markdown, args.figure), end="")
    except report.ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
