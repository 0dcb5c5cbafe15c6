"""The whole ``python -m experiments controlled --params FILE`` run a user waits for, by fault size.

    python benchmarks/bench_controlled_scaling.py [--sizes 20,30,50] [--days 360]
        [--markdown PATH] [--timeout S]

For each N a parameter file is written the way a user makes one (docs/fault_model.md): the
embedded ``paper_fault.toml`` with ``[fault] nx = N, nz = N, kernel = "cutde"``, the stored
kernel's ``kernel_scale`` and the 10 x 10 ``l_delta`` removed (the tightest bound is used),
``L1``, ``L2`` scalars that broadcast.  Each run is a fresh process from a cold start: an empty
result cache (a temporary ``EXPERIMENTS_CACHE``), the cutde kernel built in the process, figures
and ``summary.json`` written; only numba's on-disk cache of compiled kernels is reused (a
warm-up that only compiles).  The process runs ``experiments.__main__.main`` with timers around
its stages and prints one JSON line; the table gives, per size, the CPU seconds of the whole
process (``getrusage``), its wall seconds, peak resident memory, and the CPU split into

- parameters: ``load_parameters`` (cutde kernel, rescaling, the modal eigendecompositions);
- integration: ``sim.timestepping.integrate`` of the closed loop (its first step's set-up at
  full size included, numba's compilation or cache load too: ``compile``);
- monitors: the assumption monitors (``experiments.monitors.assumption_monitors``) and the
  certified decay rate the observer verdict compares with (``certified_sliding_rate``);
- series: ``controller_series`` (twice: summary and figures);
- figures: drawing and saving the three figures (without their series);
- rest: imports, saving the results, the other verdicts.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

STAGES = ("parameters", "integration", "monitors", "series", "figures")
REPO = Path(__file__).resolve().parent.parent


def parameter_file(n_side: int, path: Path) -> Path:
    """Write the paper fault on an ``n_side x n_side`` cutde grid to ``path`` (module doc)."""
    text = resources.files("passivity_cert.data").joinpath("paper_fault.toml").read_text()
    text = text.replace('name = "paper_fault"', f'name = "fault_{n_side}x{n_side}"')
    text = re.sub(r"(?m)^nx = \d+", f"nx = {n_side}", text)
    text = re.sub(r"(?m)^nz = \d+", f"nz = {n_side}", text)
    text = re.sub(r'(?m)^kernel = "[^"]*"', 'kernel = "cutde"', text)
    text = re.sub(r"(?m)^(kernel_scale|l_delta) = .*\n", "", text)
    path.write_text(text)
    return path


class StageClock:
    """Exclusive CPU seconds per stage: a timed call inside another counts only for itself."""

    def __init__(self) -> None:
        self.cpu = dict.fromkeys(STAGES, 0.0)
        self._stack: list[list[float]] = []

    def wrap(self, stage: str, func: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            frame = [time.process_time(), 0.0]
            self._stack.append(frame)
            try:
                return func(*args, **kwargs)
            finally:
                self._stack.pop()
                spent = time.process_time() - frame[0]
                self.cpu[stage] += spent - frame[1]
                if self._stack:
                    self._stack[-1][1] += spent
                print(f"[bench] {stage} +{spent - frame[1]:.1f} CPU s", file=sys.stderr,
                      flush=True)
        return timed


def run_case(params_file: str, out_dir: str, days: float) -> dict[str, Any]:
    """In this process: ``python -m experiments controlled`` on the file, stage by stage."""
    import experiments.__main__ as cli
    from experiments import controlled, monitors, runner

    clock = StageClock()
    runner.load_parameters = clock.wrap("parameters", runner.load_parameters)
    controlled.integrate = clock.wrap("integration", controlled.integrate)
    monitors.assumption_monitors = clock.wrap("monitors", monitors.assumption_monitors)
    controlled.certified_sliding_rate = clock.wrap("monitors",
                                                   controlled.certified_sliding_rate)
    controlled.controller_series = clock.wrap("series", controlled.controller_series)
    for name in ("plot_states", "pressure_figure", "theorem3_figure"):
        setattr(controlled, name, clock.wrap("figures", getattr(controlled, name)))
    argv = ["controlled", "--params", params_file, "--out", out_dir, "--no-progress"]
    if days != 360.0:
        argv += ["--set", f"t_end_days={days}"]
    wall, cpu = time.perf_counter(), time.process_time()
    status = cli.main(argv)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    summary = json.loads((Path(out_dir) / "summary.json").read_text())
    verdicts = summary.get("verdicts", {})
    return {"exit": status, "wall_s": wall, "cpu_s": cpu, "stages_cpu_s": clock.cpu,
            "compile_s": summary.get("compile_s"), "steps": summary.get("steps"),
            "rejected": summary.get("rejected"),
            "t_end_days": summary.get("t_end_days"), "status": summary.get("status"),
            "final_mean_slip": summary.get("final_mean_slip"),
            "max_slip_rate": summary.get("max_slip_rate"),
            "verdicts": {k: v.get("verdict") for k, v in verdicts.items()},
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def measure(n_side: int, days: float, timeout: float, tree: Path) -> dict[str, Any]:
    """One cold run in a fresh process (module docstring); ``{"error": ...}`` on failure."""
    with tempfile.TemporaryDirectory(prefix="bench-controlled-") as tmp:
        tmp_path = Path(tmp)
        params = parameter_file(n_side, tmp_path / f"fault_{n_side}x{n_side}.toml")
        env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1",
                   OMP_NUM_THREADS="1", MPLBACKEND="Agg",
                   EXPERIMENTS_CACHE=str(tmp_path / "cache"))
        cmd = [sys.executable, __file__, "--case", str(params), str(tmp_path / "out"),
               str(days)]
        try:
            out = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True,
                                 timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"error": f"> {timeout:g} s wall"}
    if out.returncode != 0 or not out.stdout.strip():
        return {"error": (out.stderr.strip().splitlines() or ["no output"])[-1][:80]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(rows: dict[int, dict[str, Any]]) -> str:
    """The markdown table of the measured sizes."""
    head = ("| grid | n | CPU s (wall s) | peak MB | parameters | integration | monitors | "
            "series | figures | rest | steps | final mean slip |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for side, r in rows.items():
        if "error" in r:
            lines.append(f"| {side} x {side} | {side * side} | {r['error']} |" + " |" * 10)
            continue
        st = r["stages_cpu_s"]
        rest = r["cpu_s"] - sum(st.values())
        lines.append(
            f"| {side} x {side} | {side * side} | {r['cpu_s']:.1f} ({r['wall_s']:.1f}) | "
            f"{r['peak_rss_mb']:.0f} | " + " | ".join(f"{st[k]:.1f}" for k in STAGES)
            + f" | {rest:.1f} | {r['steps']} | {r['final_mean_slip']:.6g} m |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--case"]:
        print(json.dumps(run_case(argv[1], argv[2], float(argv[3]))))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20,30,50", help="grid sides N (N x N elements)")
    ap.add_argument("--days", type=float, default=360.0, help="t_end_days (default 360)")
    ap.add_argument("--timeout", type=float, default=7200.0, help="wall seconds per run")
    ap.add_argument("--tree", type=Path, default=REPO, help="checkout whose code is timed")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    args = ap.parse_args(argv)
    rows = {}
    for side in (int(s) for s in args.sizes.split(",")):
        rows[side] = measure(side, args.days, args.timeout, args.tree.resolve())
        print(json.dumps({"grid": side, **rows[side]}), file=sys.stderr, flush=True)
    text = table(rows)
    print(text)
    if args.markdown is not None:
        args.markdown.write_text(text + "\n")


if __name__ == "__main__":
    main()
