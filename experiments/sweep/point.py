"""One point of a sweep: its parameter set, certificate and experiments, as one table row.

:func:`evaluate` is the Dask task.  It never raises for a failure of the point itself: bad input
for that combination (``invalid``), an exception in the certificate or a simulation, or a
simulation that did not succeed (``failed``), a time-out (``timeout``) are rows with their
status and message.  With a per-point time-out the point runs in a child process
(``python -m experiments.sweep.point TASK.json ROW.json PARENT_PID``) that is killed at the
limit (its row keeps the certificate's columns, written by the child before the experiments
start); without, in the worker itself.  The child dies with the worker that started it, however
that one ends (a SIGKILL of the sweep, which takes its workers with it, an OOM kill): on Linux
through ``prctl(PR_SET_PDEATHSIG, SIGKILL)``, elsewhere by watching its parent's pid.  Each
point writes its experiment outputs and their result cache under its own directory
(``DIR/points/<hash>/``), created here.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

__all__ = ["compute_row", "die_with_parent", "evaluate", "main"]


def _base_row(task: dict[str, Any]) -> dict[str, Any]:
    return {"point": task["hash"], "index": task["index"], "status": "ok", "message": "",
            "run_id": task["run_id"], "worker": f"{socket.gethostname()}:{os.getpid()}",
            **{f"param.{k}": v for k, v in task["values"].items()}}


def _where(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return ""
    frame = frames[-1]
    return f" (at {Path(frame.filename).name}:{frame.lineno})"


def _experiment_columns(label: str, summary: dict[str, Any], controlled: bool,
                        seismic_rate: float) -> dict[str, Any]:
    verdicts = summary.get("verdicts", {})
    rate = summary.get("max_slip_rate")
    tracking = verdicts.get("tracking", {}).get("max_mean_slip_error_m")
    out = {f"{label}.status": summary.get("status"),
           f"{label}.confirmed": bool(summary.get("all_confirmed")),
           f"{label}.final_mean_slip": summary.get("final_mean_slip"),
           f"{label}.max_slip_rate": rate,
           f"{label}.tracking_error": tracking,
           f"{label}.wall_s": summary.get("wall_s"),
           f"{label}.seismic": None if rate is None else bool(rate >= seismic_rate),
           f"{label}.controlled": controlled}
    for name, verdict in verdicts.items():
        out[f"{label}.verdict.{name}"] = verdict.get("verdict")
    return out


def _write_json(data: dict[str, Any], path: Path) -> None:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)


def compute_row(task: dict[str, Any], partial: Path | None = None) -> dict[str, Any]:
    """The row of one point, computed in this process (``task``: see :func:`evaluate`).

    ``partial``: where to write the row as it stands once the certificate is done (the part
    a time-out keeps).
    """
    from experiments.registry import get
    from experiments.runner import ExperimentError, run
    from passivity_cert.certify import certify
    from passivity_cert.model.errors import ParameterError
    from passivity_cert.model.parameters import load_parameters

    started = time.perf_counter()
    row = _base_row(task)
    spec = task["run"]
    point_dir = Path(task["point_dir"])
    point_dir.mkdir(parents=True, exist_ok=True)     # the experiments' --out needs its parent
    try:
        params = load_parameters(task["base"], {**task["fixed"], **task["values"]})
        cert = certify(params, checks=spec["checks"])
        row["operator"] = params.operator_choice.statement
        row["certified"] = cert.certified
        row["checks_failed"] = ",".join(c.id for c in cert.failed)
        row["certify_s"] = cert.timing_s.get("total")
        for check in cert.checks:
            row[f"check.{check.id}.status"] = check.status.value
            row[f"check.{check.id}.margin"] = float(check.margin.absolute)
        if partial is not None:
            _write_json(row, partial)
        seismic: list[bool] = []
        for exp in spec["experiments"]:
            out = run(get(exp["name"]), params, out=point_dir / exp["label"],
                      quick=exp["quick"], cache_root=point_dir / "cache",
                      write_figures=False, overrides=exp["set"])
            cols = _experiment_columns(exp["label"], out.summary,
                                       exp["name"] in task["controlled"], spec["seismic_rate"])
            row.update(cols)
            if exp["name"] in task["controlled"] and cols[f"{exp['label']}.seismic"] is not None:
                seismic.append(cols[f"{exp['label']}.seismic"])
            if out.summary.get("status") != "success" and row["status"] == "ok":
                row["status"] = "failed"
                row["message"] = (f"{exp['label']}: the simulation ended with status "
                                  f"{out.summary.get('status')!r}: {out.summary.get('message')}")
        row["seismic"] = any(seismic) if seismic else None
        row["counterexample"] = bool(cert.certified and any(seismic))
    except (ParameterError, ExperimentError) as exc:
        row.update(status="invalid", message=str(exc))
    except Exception as exc:
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}{_where(exc)}")
    row["wall_s"] = time.perf_counter() - started
    return row


def evaluate(task: dict[str, Any]) -> dict[str, Any]:
    """The Dask task of one point: its row, never an exception for the point's own failure.

    Parameters
    ----------
    task : dict
        ``hash``, ``index``, ``values`` (key -> value), ``base`` (path or embedded name),
        ``fixed`` (overrides), ``run`` (``checks``, ``experiments``, ``seismic_rate``),
        ``controlled`` (experiment names that run a control law), ``point_dir``, ``run_id``,
        ``timeout_s`` (None: in this process).
    """
    if task["timeout_s"] is None:
        return compute_row(task)
    point_dir = Path(task["point_dir"])
    point_dir.mkdir(parents=True, exist_ok=True)
    task_file, row_file = point_dir / "task.json", point_dir / "row.json"
    certificate_file = point_dir / "certificate.json"
    task_file.write_text(json.dumps(task))
    row_file.unlink(missing_ok=True)
    certificate_file.unlink(missing_ok=True)
    started = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "experiments.sweep.point", str(task_file),
                               str(row_file), str(os.getpid())], capture_output=True,
                              text=True, timeout=task["timeout_s"], check=False)
    except subprocess.TimeoutExpired:
        done = (json.loads(certificate_file.read_text()) if certificate_file.exists()
                else _base_row(task))
        return {**done, "status": "timeout",
                "message": f"the point took more than {task['timeout_s']:g} s (run.timeout_s)",
                "wall_s": time.perf_counter() - started}
    if proc.returncode == 0 and row_file.exists():
        return json.loads(row_file.read_text())
    tail = (proc.stderr or "").strip().splitlines()[-1:] or ["no output"]
    return {**_base_row(task), "status": "failed",
            "message": f"the point's process exited with code {proc.returncode}: {tail[0]}",
            "wall_s": time.perf_counter() - started}


_PR_SET_PDEATHSIG = 1
"""``prctl`` option: the signal this process gets when the thread that forked it ends."""
_PARENT_POLL_S = 0.5
"""How often a child without ``prctl`` (not Linux) checks that its parent is alive (s)."""


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(_PARENT_POLL_S)
    os._exit(1)


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid``, the process that started it, ends.

    On Linux the kernel sends SIGKILL when the parent's forking thread exits
    (``prctl(PR_SET_PDEATHSIG)``; the worker's thread waits in ``subprocess.run`` for as long
    as the child runs); elsewhere a daemon thread polls the parent pid.  A parent that died
    before this call (the child is then re-parented) ends the process at once.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    else:
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    if os.getppid() != parent_pid:
        os._exit(1)


def main(argv: list[str] | None = None) -> int:
    """Child-process entry: compute the row of ``TASK.json`` and write it to ``ROW.json``
    (``certificate.json`` beside it once the certificate is done); ``PARENT_PID`` is the
    worker that started it, with which it dies."""
    task_file, row_file, parent_pid = (argv if argv is not None else sys.argv[1:])[:3]
    die_with_parent(int(parent_pid))
    row_path = Path(row_file)
    row = compute_row(json.loads(Path(task_file).read_text()),
                      partial=row_path.with_name("certificate.json"))
    _write_json(row, row_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
