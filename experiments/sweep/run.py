"""Parameter studies on Dask: ``python -m experiments sweep SPEC.toml --out DIR``.

Every point of the SPEC (``experiments.sweep.spec``, ``docs/sweeps.md``) is one Dask task
(:func:`experiments.sweep.point.evaluate`) submitted to a ``LocalCluster`` of single-threaded
workers on this machine, or to the cluster whose scheduler address is given; Dask schedules,
retries (``run.retries``, for a worker lost under a task) and returns the rows, consumed with
``as_completed``.  Each row is stored the moment it arrives (``experiments.sweep.store``), so a
sweep killed at any moment and started again with the same SPEC and DIR computes only the
points without a row, and those whose row says ``failed`` or ``timeout`` (not with
``--no-retry``).  At the end the rows are consolidated into ``DIR/results.parquet``, one
figure per pair of axes is drawn (``DIR/figures``), and the summary lists the certified but
seismic points (counterexamples) first.  Exit status: 1 when there is a counterexample, else 3
when some point failed or timed out, 2 for an invalid SPEC or option (before any point runs),
else 0 (``invalid`` points, combinations the parameter loader refuses, are results).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import pandas as pd

from experiments.sweep.figures import pair_figures
from experiments.sweep.point import evaluate
from experiments.sweep.spec import CONTROLLED, Point, SweepSpec, SweepSpecError, load_spec
from experiments.sweep.store import RowStore
from passivity_cert.cli import add_version_option
from passivity_cert.outpaths import OutputPathError, nonempty_path, output_directory

__all__ = ["SweepOutcome", "main", "run_sweep", "scheduler_address"]

EXIT_OK, EXIT_COUNTEREXAMPLE, EXIT_INPUT, EXIT_FAILED = 0, 1, 2, 3
RETRIED = frozenset({"failed", "timeout"})
"""Row statuses computed again when a sweep is resumed (unless ``--no-retry``)."""
_SINGLE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_NETWORK_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
"""Dask's comm protocols with a host:port address (``inproc://`` is in-process only)."""


def scheduler_address(value: str) -> str:
    """``value`` if it is a Dask scheduler address, ``[PROTOCOL://]HOST:PORT`` (PROTOCOL one of
    tcp, tls, ws, wss, ucx; tcp when omitted; an IPv6 host in brackets), or ``inproc://...``.

    Raises
    ------
    ValueError
        Saying what was expected (before any connection is tried).
    """
    expected = (f"expected a Dask scheduler address PROTOCOL://HOST:PORT such as "
                f"tcp://scheduler:8786 (PROTOCOL one of {', '.join(_NETWORK_SCHEMES)}; "
                f"tcp when omitted), got {value!r}")
    scheme, sep, location = value.partition("://")
    if not sep:
        scheme, location = "tcp", value
    if scheme == "inproc" and location:
        return value
    if scheme not in _NETWORK_SCHEMES:
        raise ValueError(expected)
    host, colon, port = location.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not colon or not host or any(c in host for c in "/[] ") or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise ValueError(expected)
    return value


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep produced: the table, the files, how many points this run computed."""

    table: pd.DataFrame
    table_path: Path
    figures: tuple[Path, ...]
    computed: int
    resumed: int
    wall_s: float
    summary: dict[str, Any]

    @property
    def unfinished(self) -> pd.DataFrame:
        """Points that failed or timed out."""
        if self.table.empty:
            return self.table
        return self.table[self.table["status"].isin(RETRIED)]

    @property
    def exit_status(self) -> int:
        """1 with a counterexample, else 3 when a point failed or timed out, else 0."""
        if len(self.counterexamples):
            return EXIT_COUNTEREXAMPLE
        return EXIT_FAILED if len(self.unfinished) else EXIT_OK

    @property
    def counterexamples(self) -> pd.DataFrame:
        """Certified points where a controlled experiment was seismic."""
        if "counterexample" not in self.table:
            return self.table.iloc[0:0]
        return self.table[self.table["counterexample"].fillna(False).astype(bool)]


def _task(spec: SweepSpec, point: Point, out: Path, run_id: str) -> dict[str, Any]:
    return {"hash": point.hash, "index": point.index, "values": dict(point.values),
            "base": spec.base, "fixed": dict(spec.fixed), "run": spec.run_section(),
            "controlled": sorted(CONTROLLED),
            "point_dir": str((out / "points" / point.hash).resolve()), "run_id": run_id,
            "timeout_s": spec.timeout_s}


def _error_row(task: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    """A point whose task raised through Dask (after its retries): a failed row."""
    return {"point": task["hash"], "index": task["index"], "status": "failed",
            "message": f"the task failed on the cluster: {type(exc).__name__}: {exc}",
            "run_id": task["run_id"],
            **{f"param.{k}": v for k, v in task["values"].items()}}


@contextmanager
def _client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client: on the given scheduler, else a LocalCluster of single-threaded workers
    (one per core by default)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    for name in _SINGLE_THREAD:                    # inherited by the worker processes
        os.environ.setdefault(name, "1")
    os.environ.setdefault("MPLBACKEND", "Agg")
    n = workers or len(os.sched_getaffinity(0))
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


class _Progress:
    """One stderr line per finished point: done (of them failed, timed out, invalid), running,
    queued, time left."""

    NOT_OK = (("failed", "failed"), ("timeout", "timed out"), ("invalid", "invalid"))

    def __init__(self, stream: TextIO, total: int, resumed: int, slots: int) -> None:
        self.stream, self.total, self.done, self.slots = stream, total, resumed, slots
        self.counts = {status: 0 for status, _ in self.NOT_OK}
        self.computed, self.started = 0, time.perf_counter()

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.computed += 1
        if row.get("status") in self.counts:
            self.counts[row["status"]] += 1
        elapsed = time.perf_counter() - self.started
        remaining = self.total - self.done
        left = elapsed / self.computed * remaining
        running = min(self.slots, remaining)
        counts = ", ".join(f"{self.counts[s]} {word}" for s, word in self.NOT_OK)
        self.stream.write(f"sweep: {self.done}/{self.total} done ({counts}), "
                          f"{running} running, {remaining - running} queued; elapsed "
                          f"{_duration(elapsed)}, ~{_duration(left)} left\n")
        self.stream.flush()


def run_sweep(spec: SweepSpec, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, stream: TextIO | None = None,
              retry: bool = True) -> SweepOutcome:
    """Run (or resume) a sweep and write its table, figures and summary into ``out``.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`experiments.sweep.spec.load_spec`.
    out : path
        The sweep's directory (created); rows already in ``out/rows`` are not recomputed,
        except failed and timed-out ones when ``retry``.
    scheduler : str or None
        Address of a running Dask scheduler; None starts a LocalCluster.
    workers : int or None
        Workers of the LocalCluster (default: one per core); ignored with ``scheduler``.
    stream : text stream or None
        Where progress goes (default stderr).
    retry : bool
        Compute again the points whose stored row failed or timed out.

    Returns
    -------
    SweepOutcome
    """
    stream = sys.stderr if stream is None else stream
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = RowStore(out / "rows")
    points = spec.points()
    stored = store.statuses()
    again = {h for h, status in stored.items() if status in RETRIED} if retry else set()
    pending = [p for p in points if p.hash not in stored or p.hash in again]
    retried = sum(p.hash in again for p in points)
    resumed = len(points) - len(pending)
    started = time.perf_counter()
    run_id = uuid.uuid4().hex[:12]
    if pending:
        with _client(scheduler, workers) as client:
            slots = sum(client.nthreads().values()) or 1
            processes = len(client.nthreads())
            retrying = (f" ({retried} of them failed or timed out before: retried)"
                        if retried else "")
            stream.write(f"sweep {spec.name}: {len(points)} points, {resumed} already done"
                         f"{' (resumed)' if resumed else ''}, {len(pending)} to compute"
                         f"{retrying} on {processes} worker process(es) with {slots} "
                         f"thread(s) in all ({scheduler or 'LocalCluster'})\n")
            progress = _Progress(stream, len(points), resumed, slots)
            _compute(client, spec, pending, out, run_id, store, progress)
    else:
        kept = sum(stored.get(p.hash) in RETRIED for p in points)
        stream.write(f"sweep {spec.name}: all {len(points)} points already done"
                     + (f" ({kept} failed or timed out, kept: --no-retry)" if kept else "")
                     + "\n")
    table = store.consolidate([p.hash for p in points], out / "results.parquet")
    figures = tuple(pair_figures(table, spec, out / "figures"))
    wall = time.perf_counter() - started
    summary = _summary(spec, table, out, figures, len(pending), resumed, wall)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return SweepOutcome(table, out / "results.parquet", figures, len(pending), resumed, wall,
                        summary)


def _compute(client: Any, spec: SweepSpec, pending: list[Point], out: Path, run_id: str,
             store: RowStore, progress: _Progress) -> None:
    """Submit the pending points and store each row as it arrives."""
    from dask.distributed import as_completed

    tasks, futures = {}, []
    for point in pending:
        task = _task(spec, point, out, run_id)
        future = client.submit(evaluate, task, key=f"sweep-point-{point.hash}",
                               retries=spec.retries, pure=False)
        tasks[future.key] = task
        futures.append(future)
    for future, result in as_completed(futures, with_results=True, raise_errors=False):
        task = tasks[future.key]
        row = _error_row(task, future.exception()) if future.status == "error" else result
        store.write(row)
        progress.update(row)


def _describe(row: pd.Series, spec: SweepSpec) -> str:
    values = ", ".join(f"{a.key} = {row[f'param.{a.key}']}" for a in spec.axes)
    return f"#{int(row['index'])} ({values})"


def _summary(spec: SweepSpec, table: pd.DataFrame, out: Path, figures: Sequence[Path],
             computed: int, resumed: int, wall: float) -> dict[str, Any]:
    """Counts, counterexamples first, failures, files."""
    status = table["status"].value_counts().to_dict() if not table.empty else {}
    counter = table[table["counterexample"].fillna(False).astype(bool)] \
        if "counterexample" in table else table.iloc[0:0]
    failed = table[table["status"] != "ok"] if not table.empty else table
    runs = {}
    for e in spec.experiments:
        column = f"{e.label}.seismic"
        if column in table:
            seismic = table[column].dropna().astype(bool)
            runs[e.label] = {"seismic": int(seismic.sum()), "with_result": int(seismic.size),
                             "controlled": e.controlled}
    return {
        "name": spec.name, "spec": spec.source, "points": len(table),
        "counterexamples": [{"index": int(r["index"]), "point": r["point"],
                             "description": _describe(r, spec)} for _, r in counter.iterrows()],
        "status": {str(k): int(v) for k, v in status.items()},
        "certified": int(table["certified"].fillna(False).astype(bool).sum())
        if "certified" in table else 0,
        "experiments": runs,
        "failed": [{"index": int(r["index"]), "status": r["status"], "message": r["message"],
                    "description": _describe(r, spec)} for _, r in failed.iterrows()],
        "computed_this_run": computed, "resumed": resumed, "wall_s": wall,
        "table": str(out / "results.parquet"), "figures": [str(f) for f in figures],
    }


def render_summary(summary: dict[str, Any]) -> str:
    """The readable summary: counterexamples first, then the counts and the failures."""
    lines = [f"sweep {summary['name']}: {summary['points']} points ({summary['spec']})"]
    counter = summary["counterexamples"]
    lines.append(f"  certified but seismic (counterexamples): {len(counter)}")
    lines += [f"    {c['description']}" for c in counter]
    lines.append("  status: " + ", ".join(f"{v} {k}" for k, v in summary["status"].items()))
    unfinished = sum(summary["status"].get(s, 0) for s in sorted(RETRIED))
    if unfinished:
        lines.append(f"  {unfinished} point(s) failed or timed out: rerun with the same SPEC "
                     f"and --out to compute them again")
    lines.append(f"  certified: {summary['certified']} of {summary['points']}")
    for label, r in summary["experiments"].items():
        kind = "control law" if r["controlled"] else "no control"
        lines.append(f"  {label} ({kind}): {r['seismic']} seismic of {r['with_result']} with "
                     f"a result")
    for f in summary["failed"][:10]:
        lines.append(f"  {f['status']}: {f['description']}: {f['message']}")
    if len(summary["failed"]) > 10:
        lines.append(f"  ... and {len(summary['failed']) - 10} more (see the table)")
    lines.append(f"  this run: {summary['computed_this_run']} computed, {summary['resumed']} "
                 f"resumed, {_duration(summary['wall_s'])} wall")
    lines.append(f"  table: {summary['table']}")
    lines += [f"  figure: {f}" for f in summary["figures"]]
    return "\n".join(lines) + "\n"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m experiments sweep",
        description="Certify and simulate every point of a parameter sweep on Dask.")
    add_version_option(ap)
    ap.add_argument("spec", help="the SPEC (TOML, docs/sweeps.md), or the name of an embedded "
                                 "one (e.g. dc_gradient_sweep.toml)")
    ap.add_argument("--out", required=True, metavar="DIR",
                    help="the sweep's directory (rows, table, figures; its parent must "
                         "exist); rerun with the same SPEC and DIR to resume")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="address of a running Dask scheduler (default: a LocalCluster here)")
    ap.add_argument("--workers", type=int, default=None, metavar="N",
                    help="LocalCluster worker processes, one thread each (default: one per "
                         "core)")
    ap.add_argument("--no-retry", action="store_true",
                    help="on a rerun, keep the rows of points that failed or timed out "
                         "instead of computing them again")
    ap.epilog = ("exit status: 0 done; 1 a point is certified but seismic (a counterexample); "
                 "2 invalid SPEC or option; 3 some point failed or timed out (no "
                 "counterexample)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments sweep ...``; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print("error: --workers: expected a positive integer", file=sys.stderr)
        return EXIT_INPUT
    try:
        nonempty_path(args.out)
    except OutputPathError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    if args.scheduler is not None:
        try:
            scheduler_address(args.scheduler)
        except ValueError as exc:
            print(f"error: --scheduler: {exc}", file=sys.stderr)
            return EXIT_INPUT
    try:
        spec = load_spec(args.spec)
    except SweepSpecError as exc:
        print(f"error: invalid sweep SPEC {args.spec}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    try:
        outcome = run_sweep(spec, output_directory(args.out), scheduler=args.scheduler,
                            workers=args.workers, retry=not args.no_retry)
    except (OSError, OutputPathError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    sys.stdout.write(render_summary(outcome.summary))
    return outcome.exit_status
