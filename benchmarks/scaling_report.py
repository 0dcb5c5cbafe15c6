"""Tables, fitted exponents, target verdicts and the log-log figure of ``bench_scaling`` runs.

    python benchmarks/scaling_report.py FILE [--markdown OUT.md] [--figure OUT.png]

reads the measurements ``benchmarks/bench_scaling.py --json FILE`` saved (the same as
``bench_scaling.py --from-json FILE``) and prints or writes, from them only:

- one row per (stage, n, operator): CPU s and wall s of the stage, the peak resident memory
  of its process, what it did, or why it did not run (timeout, failure, not available);
- the exponent b of the least-squares fit cpu ~ a n^b (log cpu against log n) per stage and
  operator over the sizes that finished (two at least);
- issue #23's targets (:data:`TARGETS`, CPU seconds and peak memory) with met / not met /
  not finished / not run, per row beside the row of their n and per target over all
  operators; a stage that stopped before its end (a loop stopped by ``--cap``, a quake or
  loop whose status is not "success") is "not finished", never a pass, and is left out of
  the fits;
- the structured and dense runs side by side at the sizes where both finished
  (:data:`COMPARED`: mean slip, peak slip rate, steps, CPU s);
- ``--figure``: CPU s against n on log-log axes, a panel per stage, a marker per operator
  (open: stopped before its end, the CPU s so far), the fitted power laws as lines (solid
  over the fitted sizes, dotted beyond them up to the targets' n) and the targets as stars;
  written as png and pdf.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "bench_scaling/1"
DONE, TIMEOUT, FAILED, NOT_AVAILABLE, SKIPPED = (
    "done", "timeout", "failed", "not available", "skipped")
MET, NOT_MET, NOT_FINISHED, NOT_RUN = "met", "not met", "not finished", "not run"
COMPARED = (900, 2500)
"""The sizes of issue #23's comparison of the structured and dense runs."""
STAGES = ("kernel", "model", "certify", "quake", "loop")
OPERATORS = ("dense", "fft", "hmatrix")
MARKERS = {"dense": "o", "fft": "s", "hmatrix": "^"}
COLOURS = {"dense": "tab:blue", "fft": "tab:orange", "hmatrix": "tab:green"}
GB = 1e9
MB = 2.0**20
"""``peak_rss_mb`` is ``ru_maxrss`` / 1024 (MiB); the targets are in decimal GB."""


@dataclass(frozen=True)
class Target:
    """One of issue #23's targets: a stage at ``n`` elements within CPU seconds and memory.

    ``cpu_s`` / ``memory_gb`` None: no bound on that resource (the kernel target is that the
    operator builds at all).
    """

    stage: str
    n: int
    cpu_s: float | None
    memory_gb: float | None
    text: str


TARGETS = (
    Target("kernel", 10_000, None, None, "builds"),
    Target("certify", 10_000, 900.0, 12.0, "<= 15 min CPU, <= 12 GB"),
    Target("quake", 10_000, 600.0, 8.0, "<= 600 CPU s, <= 8 GB"),
    Target("loop", 10_000, 3600.0, 12.0, "<= 1 h CPU, <= 12 GB"),
    Target("certify", 2500, 60.0, None, "<= 60 CPU s"),
    Target("quake", 2500, 15.0, None, "<= 15 CPU s"),
    Target("loop", 2500, 300.0, None, "<= 5 min CPU"),
)


@dataclass(frozen=True)
class Fit:
    """cpu ~ prefactor n^exponent, least squares on (log n, log cpu) over ``ns``."""

    stage: str
    operator: str
    exponent: float
    prefactor: float
    ns: tuple[int, ...]
    method: str = "least squares, log cpu against log n"

    def cpu(self, n: Any) -> Any:
        """The fitted CPU seconds at ``n``."""
        return self.prefactor * np.asarray(n, dtype=float) ** self.exponent


@dataclass(frozen=True)
class Verdict:
    """A target against the measurements.

    ``margin``: the least of (bound - measured) / bound over the target's bounds (negative:
    over a bound; 0 for a target with no bound that was met; None when not run).  ``witness``:
    the numbers compared, or why nothing was measured.
    """

    target: Target
    status: str
    margin: float | None
    witness: str
    operator: str | None


def key(record: dict[str, Any]) -> tuple[str, int, str]:
    """(stage, grid side, operator): the identity of a measurement."""
    return record["stage"], int(record["size"]), record["operator"]


def power_law(ns: Sequence[float], cpu: Sequence[float]) -> tuple[float, float] | None:
    """(b, a) of the least-squares fit log cpu = log a + b log n; None below two sizes."""
    if len(set(ns)) < 2:
        return None
    b, log_a = np.polyfit(np.log(np.asarray(ns, float)), np.log(np.asarray(cpu, float)), 1)
    return float(b), float(np.exp(log_a))


def finished(record: dict[str, Any]) -> bool:
    """Whether the stage ran to its end: done, and a quake or loop with status "success"."""
    return record["status"] == DONE and record["result"].get("status", "success") == "success"


def fits(records: Iterable[dict[str, Any]]) -> list[Fit]:
    """The power-law fit of every (stage, operator) with two or more finished sizes."""
    done: dict[tuple[str, str], dict[int, float]] = {}
    for rec in records:
        if finished(rec):
            done.setdefault((rec["stage"], rec["operator"]), {})[rec["n"]] = \
                rec["result"]["cpu_s"]
    out = []
    for (stage, operator), points in sorted(done.items(), key=_order):
        ns = sorted(points)
        law = power_law(ns, [points[n] for n in ns])
        if law is not None:
            out.append(Fit(stage, operator, law[0], law[1], tuple(ns)))
    return out


def _order(item: tuple[tuple[str, str], Any]) -> tuple[int, int]:
    stage, operator = item[0]
    return _index(STAGES, stage), _index(OPERATORS, operator)


def _index(names: Sequence[str], name: str) -> int:
    return names.index(name) if name in names else len(names)


def judge(target: Target, record: dict[str, Any] | None) -> Verdict:
    """The target against one measurement of its stage and n (None: none)."""
    if record is None:
        return Verdict(target, NOT_RUN, None, "no measurement", None)
    operator = record["operator"]
    if record["status"] != DONE:
        return Verdict(target, NOT_RUN, None, f"{operator}: {detail(record)}", operator)
    if not finished(record):
        return Verdict(target, NOT_FINISHED, None, f"{operator}: {detail(record)}", operator)
    result = record["result"]
    margins, words = [], []
    if target.cpu_s is not None:
        margins.append((target.cpu_s - result["cpu_s"]) / target.cpu_s)
        words.append(f"{result['cpu_s']:.3g} CPU s vs {target.cpu_s:g} s")
    if target.memory_gb is not None:
        peak = result["peak_rss_mb"] * MB / GB
        margins.append((target.memory_gb - peak) / target.memory_gb)
        words.append(f"{peak:.3g} GB vs {target.memory_gb:g} GB")
    margin = min(margins, default=0.0)
    witness = f"{operator}: " + (", ".join(words) if words else "built")
    return Verdict(target, MET if margin >= 0.0 else NOT_MET, margin, witness, operator)


def judge_all(target: Target, records: Iterable[dict[str, Any]]) -> Verdict:
    """The target over every operator's measurement: met if one meets it, not met if some
    finished and none meets it, not finished if some stopped before their end and none
    finished, else not run (the reasons joined)."""
    verdicts = [judge(target, rec) for rec in records
                if rec["stage"] == target.stage and rec["n"] == target.n]
    ended = [v for v in verdicts if v.status in (MET, NOT_MET)]
    if ended:
        return max(ended, key=lambda v: v.margin)
    if not verdicts:
        return judge(target, None)
    status = NOT_FINISHED if any(v.status == NOT_FINISHED for v in verdicts) else NOT_RUN
    return Verdict(target, status, None, "; ".join(v.witness for v in verdicts), None)


def detail(record: dict[str, Any]) -> str:
    """What the stage did (operator built, events, steps, verdict), or why it did not run
    (with the last progress line of a loop that was stopped)."""
    if record["status"] != DONE:
        last = record.get("progress")
        return record["reason"] + ("" if last is None else (
            f"; last progress: day {last['day']:.1f} after {last['cpu_s']:.0f} CPU s, "
            f"{last['steps']} steps, {last['peak_rss_mb']:.0f} MB"))
    res, stage, words = record["result"], record["stage"], []
    if stage == "kernel":
        words.append(f"operator {res['memory_mb']:.3g} MB, {res['accuracy']}")
    elif res.get("operator", "dense") != "dense":
        words.append(f"K_s by {res['operator']}, matrices {res['matrices']}")
    if stage == "quake":
        words.append(f"{res['events']} events, {res['steps']} steps, {res['status']}"
                     + (f", mirror {res['mirror']}" if "mirror" in res else ""))
    if stage == "loop" and res["status"] == "stopped":
        words.append(f"STOPPED at day {res['t_end_days']:.1f} of {res['days']:g} after "
                     f"{res['cpu_s']:.0f} CPU s, {res['steps']} steps, {res['evaluations']} "
                     f"joint-step evaluations ({res['message']})")
    elif stage == "loop":
        words.append(f"{res['t_end_days']:.0f} days, {res['steps']} steps, "
                     f"{res['evaluations']} joint-step evaluations, {res['status']}")
    if stage == "loop" and "mirror" in res:
        words.append(f"mirror {res['mirror']}"
                     + (f" (parameter set {res['model_cpu_s']:.3g} CPU s before it, the model "
                        f"row)" if "model_cpu_s" in res else ""))
    if stage == "certify":
        words.append("certified" if res["certified"] else
                     "not certified: " + ", ".join(res["failed"]))
    if "compile_s" in res:
        words.append(f"first run {res['compile_s']:.3g} s wall (not counted)")
    return "; ".join(words)


def sorted_records(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Stage, operator, n order."""
    return sorted(records, key=lambda r: (_index(STAGES, r["stage"]),
                                          _index(OPERATORS, r["operator"]), r["n"]))


def number(res: dict[str, Any], name: str, fmt: str) -> str:
    """``res[name]`` formatted, "-" if absent."""
    return format(res[name], fmt) if name in res else "-"


def table(records: Sequence[dict[str, Any]]) -> str:
    """The Markdown tables: measurements with their targets, fits, targets over operators."""
    targets = {(t.stage, t.n): t for t in TARGETS}
    lines = ["| stage | operator | grid | n | CPU s | wall s | peak MB | load | detail | "
             "target | verdict |", "|---" * 11 + "|"]
    for rec in sorted_records(records):
        res = rec.get("result", {})
        target = targets.get((rec["stage"], rec["n"]))
        verdict = judge(target, rec) if target else None
        lines.append(
            f"| {rec['stage']} | {rec['operator']} | {rec['size']} x {rec['size']} | "
            f"{rec['n']} | {number(res, 'cpu_s', '.3g')} | {number(res, 'wall_s', '.3g')} | "
            f"{number(res, 'peak_rss_mb', '.0f')} | {machine_load(rec)} | {detail(rec)} | "
            f"{target.text if target else ''} | {verdict.status if verdict else ''} |")
    lines += ["", "| stage | operator | fitted over n | cpu ~ n^b |", "|---|---|---|---|"]
    lines += [f"| {f.stage} | {f.operator} | {', '.join(map(str, f.ns))} | "
              f"n^{f.exponent:.2f} |" for f in fits(records)]
    lines += ["", "| target | n | bound | verdict | witness |", "|---|---|---|---|---|"]
    for target in TARGETS:
        v = judge_all(target, records)
        lines.append(f"| {target.stage} | {target.n} | {target.text} | {v.status} | "
                     f"{v.witness} |")
    return "\n".join(lines) + "\n" + comparison(records)


def machine_load(record: dict[str, Any]) -> str:
    """The 1-minute load averages at the stage's start and end ("-" if it did not run)."""
    if "load_start" not in record:
        return "-"
    end = record.get("load_end")
    return f"{record['load_start']:.1f}" + ("" if end is None else f"-{end:.1f}")


def comparison(records: Sequence[dict[str, Any]], sizes: Sequence[int] = COMPARED) -> str:
    """The quake and loop of the structured operators beside the dense ones at ``sizes``
    (both finished): mean slip, peak slip rate and their relative differences, steps,
    events or joint-step evaluations, CPU s.  Empty when no pair finished."""
    found = {key(r): r for r in records if finished(r)}
    lines = []
    for stage in ("quake", "loop"):
        for n in sizes:
            size = round(n ** 0.5)
            dense = found.get((stage, size, "dense"))
            for operator in OPERATORS[1:]:
                other = found.get((stage, size, operator))
                if dense is None or other is None:
                    continue
                a, b = dense["result"], other["result"]
                count = "events" if stage == "quake" else "evaluations"
                lines.append(
                    f"| {stage} | {n} | {operator} | {a['final_mean_slip']:.10f} | "
                    f"{b['final_mean_slip']:.10f} | {_relative(a, b, 'final_mean_slip')} | "
                    f"{a['peak_rate']:.6g} | {b['peak_rate']:.6g} | "
                    f"{_relative(a, b, 'peak_rate')} | {a['steps']} / {b['steps']} | "
                    f"{a[count]} / {b[count]} {count} | {a['cpu_s']:.3g} / {b['cpu_s']:.3g} |")
    if not lines:
        return ""
    return "\n".join(["", "Structured against dense (the same stage and n, both finished):", "",
                      "| stage | n | operator | mean slip dense (m) | mean slip (m) | "
                      "rel. diff. | peak rate dense (m/s) | peak rate (m/s) | rel. diff. | "
                      "steps dense / op. | events or evaluations dense / op. | "
                      "CPU s dense / op. |", "|---" * 12 + "|", *lines]) + "\n"


def _relative(dense: dict[str, Any], other: dict[str, Any], name: str) -> str:
    """|other - dense| / |dense| of ``name``, formatted."""
    return f"{abs(other[name] - dense[name]) / abs(dense[name]):.1e}"


def header(records: Sequence[dict[str, Any]], figure: Path | None) -> str:
    """Where the numbers come from: commands, commits, UTC times and load averages."""
    commands = sorted({r["command"] for r in records})
    commits = sorted({r["commit"] for r in records})
    starts = sorted(r["started_utc"] for r in records if r["status"] != NOT_AVAILABLE)
    loads = [r[k] for r in records for k in ("load_start", "load_end") if k in r]
    lines = ["# Cost against the fault size, per K_s operator", "",
             "Measured by " + "; ".join(f"`{c}`" for c in commands) + f" at commit(s) "
             f"{', '.join(commits)}" + (f", {starts[0]} to {starts[-1]} (case starts, UTC)"
                                        if starts else "")
             + (f"; 1-minute load average {min(loads):.1f}-{max(loads):.1f} at the case "
                f"starts and ends (2 cores)" if loads else "") + ".",
             "", "Every (stage, n, operator) ran in its own process "
             "(`benchmarks/fault_cases.py`, one BLAS thread, one at a time). CPU s and wall s "
             "are the stage's own (the kernel build and a first warm-up run excluded from the "
             "other stages); peak MB is the peak resident memory of the whole process "
             "(`ru_maxrss`, MiB). Stages: kernel = K_s alone as the operator "
             "(`operators.fault_kernel_operator`, cold cache); model = the parameter set "
             "(generator, dense n x n matrices; with fft above 2500 elements the mirror build "
             "from the FFT blocks); certify = `certify.certify`; quake = the "
             "60 s uncontrolled earthquake (event-driven, rtol 1e-6; dense: the generator's "
             "plant, mirror reduced where it applies; fft on an even grid: the folded plant "
             "built from the FFT blocks, nothing n x n, its plant build and warm-up counted); "
             "loop = the actuated closed loop of the `controlled` experiment (observer "
             "feedback; K_s by the operator, the simulator's matrices dense n x n). A stage "
             "stopped before its end (`--cap`, `--timeout`) says how far it got and is 'not "
             "finished', never a pass. Load: the 1-minute load average at the stage's start "
             "and end (2 cores, shared). Targets: issue #23 (CPU s, decimal GB).", ""]
    if figure is not None:
        lines += [f"![CPU s against n]({figure.name})", ""]
    return "\n".join(lines)


def stopped_points(records: Sequence[dict[str, Any]], stage: str, operator: str
                   ) -> list[tuple[int, float]]:
    """(n, CPU s so far) of the stage's runs that stopped before their end: a finished
    process that did not reach its end (its CPU s) or a stopped or killed one that left a
    progress line (that line's CPU s)."""
    points = []
    for rec in records:
        if rec["stage"] != stage or rec["operator"] != operator or finished(rec):
            continue
        if rec["status"] == DONE:
            points.append((rec["n"], rec["result"]["cpu_s"]))
        elif "progress" in rec:
            points.append((rec["n"], rec["progress"]["cpu_s"]))
    return points


def figure(records: Sequence[dict[str, Any]], path: Path) -> list[Path]:
    """Log-log CPU s against n per stage from the measurements; written as png and pdf."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = [s for s in STAGES if any(r["stage"] == s for r in records)]
    cols = min(3, max(1, len(stages)))
    rows = -(-len(stages) // cols) or 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    stage_fits = fits(records)
    for ax, stage in zip(axes.flat, stages, strict=False):
        for operator in OPERATORS:
            ended = [r for r in records if r["stage"] == stage and r["operator"] == operator
                     and finished(r)]
            if ended:
                ax.plot([r["n"] for r in ended], [r["result"]["cpu_s"] for r in ended],
                        MARKERS[operator], color=COLOURS[operator], label=operator)
            stopped = stopped_points(records, stage, operator)
            if stopped:
                ax.plot(*zip(*stopped, strict=True), MARKERS[operator], mfc="none",
                        color=COLOURS[operator],
                        label=f"{operator} stopped before its end (CPU s so far)")
        goals = [t for t in TARGETS if t.stage == stage]
        for fit in (f for f in stage_fits if f.stage == stage):
            ns = np.geomspace(min(fit.ns), max(fit.ns), 20)
            ax.plot(ns, fit.cpu(ns), "-", color=COLOURS[fit.operator], lw=1,
                    label=f"{fit.operator} n^{fit.exponent:.2f}")
            far = max([t.n for t in goals], default=0)
            if far > max(fit.ns):
                beyond = np.geomspace(max(fit.ns), far, 20)
                ax.plot(beyond, fit.cpu(beyond), ":", color=COLOURS[fit.operator], lw=1)
        for goal in goals:
            if goal.cpu_s is None:
                ax.axvline(goal.n, color="tab:red", ls="--", lw=0.8)
                ax.annotate(f"target n = {goal.n}: {goal.text}", (goal.n, 0.5),
                            xycoords=("data", "axes fraction"), rotation=90, fontsize=7,
                            ha="right", va="center", color="tab:red")
            else:
                ax.plot(goal.n, goal.cpu_s, "*", color="tab:red", ms=10)
                ax.annotate(goal.text, (goal.n, goal.cpu_s), fontsize=7, color="tab:red",
                            textcoords="offset points", xytext=(-7, -2), ha="right",
                            va="top")
        ax.set(xscale="log", yscale="log", title=stage, xlabel="n (elements)",
               ylabel="CPU s")
        ax.margins(x=0.08, y=0.12)
        ax.legend(fontsize=7, loc="upper left")
    for ax in list(axes.flat)[len(stages):]:
        ax.set_visible(False)
    fig.suptitle("measured CPU s (markers; open: stopped before the end), fitted power laws "
                 "(solid; dotted: extrapolated), issue #23 targets (red)", fontsize=9)
    fig.tight_layout()
    out = [path.with_suffix(".png"), path.with_suffix(".pdf")]
    for file in out:
        stamp = {"CreationDate": None} if file.suffix == ".pdf" else {}
        fig.savefig(file, dpi=150, metadata=stamp)
    plt.close(fig)
    return out


class ReportError(ValueError):
    """A measurement file or output name that cannot be used (the message says why)."""


def load(path: Path) -> list[dict[str, Any]]:
    """The records of a ``--json`` file (validated: format and the keys used here)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path}: expected a bench_scaling JSON file ({exc})") from None
    found = data.get("format") if isinstance(data, dict) else None
    if found != FORMAT:
        raise ReportError(f"{path}: expected {{\"format\": \"{FORMAT}\", \"records\": "
                          f"[...]}}, got format {found!r}")
    records = data.get("records")
    needed = {"stage", "size", "n", "operator", "status", "command", "commit", "started_utc"}
    for i, rec in enumerate(records if isinstance(records, list) else [None]):
        if not isinstance(rec, dict) or not needed <= set(rec):
            raise ReportError(f"{path}: records[{i}]: expected an object with keys "
                              f"{', '.join(sorted(needed))}")
        if rec["status"] == DONE and not {"cpu_s", "wall_s", "peak_rss_mb"} <= set(
                rec.get("result", {})):
            raise ReportError(f"{path}: records[{i}].result: expected cpu_s, wall_s and "
                              f"peak_rss_mb for a finished stage")
    return records


def save(path: Path, records: Sequence[dict[str, Any]]) -> None:
    """Write the records atomically (a stopped run keeps every record written so far)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"format": FORMAT, "records": list(records)}, indent=1) + "\n")
    tmp.replace(path)


def figure_path(value: str) -> Path:
    """``--figure`` argument: a .png or .pdf name (both are written)."""
    path = Path(value)
    if path.suffix not in (".png", ".pdf"):
        raise argparse.ArgumentTypeError(f"expected a .png or .pdf file name, got {value!r}")
    return path


def render(records: Sequence[dict[str, Any]], markdown: Path | None = None,
           figure_file: Path | None = None) -> str:
    """The tables (returned); with ``markdown`` also the document, with ``figure_file`` the
    figure (png and pdf) next to it."""
    text = table(records)
    if figure_file is not None:
        for file in figure(records, figure_file):
            print(f"figure written to {file}")
    if markdown is not None:
        markdown.write_text(header(records, figure_file) + "\n" + text)
        print(f"tables written to {markdown}")
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", type=Path, help="measurements saved by bench_scaling.py --json")
    ap.add_argument("--markdown", type=Path, default=None, help="write the document here")
    ap.add_argument("--figure", type=figure_path, default=None,
                    help="write the figure here (.png or .pdf; both are written)")
    args = ap.parse_args(argv)
    try:
        print(render(load(args.json), args.markdown, args.figure), end="")
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
