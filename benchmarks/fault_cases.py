"""Benchmark cases on the paper's fault and on generated faults of any grid (shared by the
``bench_speed`` and ``bench_scaling`` scripts).

Each case runs in its own process (``python benchmarks/fault_cases.py CASE [options]``) and
prints one JSON line: wall and compile seconds, CPU seconds of the integration (less
sensitive than the wall time to other jobs on the machine), peak resident memory, and the
numbers that must not change (final mean slip, worst tracking error, peak slip rate, verdict
inputs).  A case can be run against another checkout of the code (``bench_speed --baseline
DIR``): the process then imports ``sim`` and ``passivity_cert`` from there.

Cases:

* ``kernel NX NZ``: the cutde interaction matrix and the generated fault (cold kernel cache);
* ``operator NX NZ``: K_s alone as the ``--operator`` kind (default dense),
  ``passivity_cert.model.operators.fault_kernel_operator`` from a cold kernel cache (no
  parameter set: the only case beyond the generator's n <= 2500);
* ``certify NX NZ``: ``passivity_cert.certify.certify`` on the generated fault;
* ``quake NX NZ [T] [RTOL] [mirror|full]``: the uncontrolled earthquake from u(0) =
  (1 + 1e-5) u*, T s (60), event-driven at rtol RTOL, atol 1e-3 RTOL (default 1e-8: the
  ``uncontrolled`` experiment's tolerances), folded onto one element of each along-strike
  mirror pair where the fault is mirror symmetric (``mirror``, the experiment's default,
  ``sim.mirror``) or on every element (``full``); with ``--operator fft`` on an even grid
  (``mirror``) the folded plant built from the FFT operator's blocks
  (``benchmarks/quake_folded.py``, nothing n x n; plant and quake both counted);
* ``loop NX NZ [DAYS] [observer|full] [mirror|unfolded]``: the actuated closed loop of the
  ``controlled`` experiment (its options: rtol 1e-3, per-block atol, h_max 2e4 s), DAYS days
  (360), folded onto one element of each mirror pair as the experiment does
  (``sim.mirror_loop``, from 400 elements; ``unfolded``: every element); the warm-up
  (``compile_s``) is one second of the loop on a 4 x 4 fault (compilation only), so the
  timed run (``cpu_s``: the fold, every step operator and factorisation of the full size,
  the integration) pays them itself; ``model_cpu_s`` is the parameter set's build before it.
  ``--step-matrices auto|dense|krylov``: the loop's step matrices (``sim.loop_memory``).
  ``--cap S``: the run stops itself after S wall seconds of integration (status "stopped",
  the day reached and the counters so far reported); ``--progress FILE``: a JSON line of
  day, accepted steps, CPU and wall seconds appended about every minute (kept if the
  process is killed).

``NX NZ`` = ``paper`` takes the embedded paper fault (the group's 10 x 10 kernel).
``--operator dense|fft|hmatrix`` sets the generated fault's ``fault.operator`` (how K_s is
built); the case then also reports ``operator`` (the parameter set's) and ``matrices`` (how
the parameter set holds M, K, H).  Without it the cases run as before (``fault.operator`` =
auto) with the same keys.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import resource
import subprocess
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

DAY = 86400.0
ATOL = {"slip": 1e-4, "displacement": 1e-4, "velocity": 1e-6, "controller": 1e-4}
"""The per-block tolerances of ``experiments/controlled.py`` (copied: baselines may differ)."""


def run_case(args: list[str], tree: Path, timeout: float) -> dict[str, Any]:
    """Run one case in a fresh process importing the code of ``tree``; its JSON line as a dict
    (``{"error": ...}`` on a timeout or failure)."""
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1")
    try:
        out = subprocess.run([sys.executable, __file__, *args], cwd=tree, env=env,
                             capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"> {timeout:g} s", "timeout_s": timeout}
    if out.returncode != 0:
        last = out.stderr.strip().splitlines() or [f"exit code {out.returncode}"]
        return {"error": last[-1][:60]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _paper_raw() -> dict[str, Any]:
    return tomllib.loads(resources.files("passivity_cert.data").joinpath(
        "paper_fault.toml").read_text())


def fault_parameters(nx: int | None, nz: int | None, operator: str | None = None) -> Any:
    """The paper fault (None) or the paper's fault generated on an nx x nz grid with cutde.

    The fault keeps the paper's 3 x 3 km and every other section of the embedded set; L1 = 0,
    L2 = 1 for the observer, and the tightest l_delta (the grid's sigma'_max is deeper).
    ``operator`` is ``fault.operator`` (None: the key left out, "auto").
    """
    from passivity_cert import load_parameters, parameters_from_dict

    if nx is None:
        return load_parameters()
    raw = _paper_raw()
    n = nx * nz
    raw["fault"].update(nx=nx, nz=nz, kernel="cutde")
    if operator is not None:
        raw["fault"]["operator"] = operator
    del raw["fault"]["kernel_scale"]
    raw["observer"].update(L1=np.zeros((n, 1)).tolist(), L2=np.ones((n, 1)).tolist())
    del raw["control"]["l_delta"]
    return parameters_from_dict(raw)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _operator_keys(params: Any, operator: str | None) -> dict[str, Any]:
    """``operator`` and ``matrices`` of the parameter set, reported only with ``--operator``."""
    if operator is None:
        return {}
    dense = isinstance(params.stiffness, np.ndarray)
    return {"operator": params.operator,
            "matrices": "dense n x n" if dense else type(params.stiffness).__name__}


def case_kernel(nx: int, nz: int, operator: str | None = None) -> dict[str, Any]:
    from passivity_cert.model import kernel

    kernel.clear_kernel_cache()
    t, cpu = time.perf_counter(), time.process_time()
    params = fault_parameters(nx, nz, operator)
    return {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - cpu,
            "n": params.n, **_operator_keys(params, operator)}


def case_operator(nx: int, nz: int, operator: str | None = None) -> dict[str, Any]:
    from passivity_cert.model import kernel, operators

    fault = _paper_raw()["fault"]
    kind = operator or operators.DENSE
    kernel.clear_kernel_cache()
    t, cpu = time.perf_counter(), time.process_time()
    op = operators.fault_kernel_operator(kind, nx, nz, fault["length"], fault["depth"],
                                         poisson=fault["poisson"])
    return {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - cpu,
            "n": nx * nz, "operator": op.kind, "memory_mb": op.memory_bytes / 2**20,
            "accuracy": op.accuracy.method}


def case_certify(nx: int | None, nz: int | None,
                 operator: str | None = None) -> dict[str, Any]:
    from passivity_cert.certify import certify

    params = fault_parameters(nx, nz, operator)
    t, cpu = time.perf_counter(), time.process_time()
    cert = certify(params)
    return {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - cpu,
            "n": params.n, "certified": cert.certified,
            "failed": [c.id for c in cert.checks if c.status != "pass"],
            **_operator_keys(params, operator)}


def _first_run(run: Any) -> float:
    """Seconds of a first, tiny run: the compiled kernels are loaded (or compiled) there, also
    for a baseline whose integrators do not report ``compile_s``."""
    t = time.perf_counter()
    run()
    return time.perf_counter() - t


def _peak(res: Any) -> tuple[float, float]:
    peak = getattr(res, "peak_slip_rate", None)
    if peak is not None:
        return float(peak.value), float(peak.time)
    speed = np.abs(res.velocity)
    k = int(np.unravel_index(np.argmax(speed), speed.shape)[0])
    return float(speed.max()), float(res.t[k])


def case_quake(nx: int | None, nz: int | None, t_end: float = 60.0,
               rtol: float | str = 1e-8, mode: str = "mirror",
               operator: str | None = None) -> dict[str, Any]:
    import sim
    from sim.system import shifted_origin

    if mode not in ("mirror", "full"):
        raise SystemExit(f"quake: expected mirror or full after RTOL, got {mode!r}")
    if nx is not None and operator == "fft" and mode == "mirror" and nx % 2 == 0:
        return _quake_folded(nx, nz, t_end, float(rtol))      # the structured path, any n

    params = fault_parameters(nx, nz, operator)
    system = sim.FrictionSystem.from_parameters(params)
    delta0, u_star, v0 = shifted_origin(params)
    x0 = (delta0, (1.0 + 1e-5) * u_star, v0)
    compile_s = _first_run(lambda: sim.simulate(system, (0.0, 1e-3), x0, method="events"))
    t, cpu = time.perf_counter(), time.process_time()
    rtol = float(rtol)
    if mode == "mirror":
        from sim.mirror import mirror_partner, simulate_mirrored

        res, reduction = simulate_mirrored(system, (0.0, t_end), x0,
                                           mirror_partner(params.element_x, params.element_z),
                                           rtol=rtol, atol=1e-3 * rtol)
        mirror = "not used" if reduction is None else reduction.status
    else:
        res = sim.simulate(system, (0.0, t_end), x0, method="events", rtol=rtol,
                           atol=1e-3 * rtol)
        mirror = "not used"
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    value, when = _peak(res)
    return {"wall_s": wall, "cpu_s": cpu, "compile_s": compile_s, "n": params.n,
            "mirror": mirror, "status": res.status, "events": len(res.events),
            "steps": res.counters["steps"],
            "final_mean_slip": float(np.mean(res.slip[-1] - delta0)),
            "peak_rate": value, "peak_time": when, **_operator_keys(params, operator)}


def _quake_folded(nx: int, nz: int, t_end: float, rtol: float) -> dict[str, Any]:
    """The quake case above the generator's dense limit with ``--operator fft``: the
    mirror-folded plant built from the FFT operator's blocks (``benchmarks/quake_folded.py``),
    the whole run a user waits for (plant from a cold kernel, start, compile, quake) in
    ``cpu_s``."""
    from quake_folded import run

    out = run(nx, nz, t_end, rtol)
    stages = out["stages"]
    return {"wall_s": sum(s["wall_s"] for s in stages.values()), "cpu_s": out["total_cpu_s"],
            "compile_s": stages["compile"]["wall_s"], "n": out["n"],
            "mirror": f"folded plant from the FFT blocks (n/2 = {out['folded_n']}; plant "
                      f"{stages['plant']['cpu_s']:g} s, quake {stages['quake']['cpu_s']:g} s "
                      "CPU, both counted)",
            "status": out["status"], "events": out["events"], "steps": out["steps"],
            "final_mean_slip": out["final_mean_slip_m"], "peak_rate": out["peak_rate_m_s"],
            "peak_time": out["peak_time_s"], "operator": "fft",
            "matrices": "folded (n/2 x n/2)"}


class LoopMonitor:
    """The loop's ``stop`` monitor: counts accepted steps, appends a progress line to
    ``progress`` (a path, or None) every ``every`` wall seconds and stops the run once
    ``cap`` wall seconds (None: no cap) have passed since it was made."""

    def __init__(self, cap: float | None, progress: str | None, every: float = 60.0):
        self.cap, self.progress, self.every = cap, progress, every
        self.steps, self.t0, self.cpu0 = 0, time.perf_counter(), time.process_time()
        self.last = self.t0

    def line(self, t: float) -> dict[str, float]:
        """The progress so far: day reached, accepted steps, CPU and wall seconds."""
        return {"day": t / DAY, "steps": self.steps,
                "cpu_s": time.process_time() - self.cpu0,
                "wall_s": time.perf_counter() - self.t0, "peak_rss_mb": _peak_rss_mb()}

    def __call__(self, t: float, *state: Any) -> str | None:
        self.steps += 1
        now = time.perf_counter()
        if self.progress is not None and now - self.last >= self.every:
            self.last = now
            with open(self.progress, "a") as out:
                out.write(json.dumps(self.line(t)) + "\n")
        if self.cap is not None and now - self.t0 > self.cap:
            return f"stopped by the cap of {self.cap:g} s wall (--cap)"
        return None


LOOP_H_MAX = 2e4
"""The loop's largest step (s), as the controlled experiment's h_max_s."""


def case_loop(nx: int | None, nz: int | None, days: float = 360.0,
              feedback: str = "observer", fold: str = "mirror", operator: str | None = None,
              cap: float | None = None, progress: str | None = None,
              step_matrices: str = "auto") -> dict[str, Any]:
    from sim.controllers import reference
    from sim.mirror_loop import expand_loop_result, mirrored_closed_loop
    from sim.timestepping import integrate

    if fold not in ("mirror", "unfolded"):
        raise SystemExit(f"loop: expected mirror or unfolded after the feedback, got {fold!r}")
    observer = feedback == "observer"

    def first_second(params: Any) -> Any:
        loop, _ = mirrored_closed_loop(params, "actuated", observer=observer)
        return integrate(loop.plant, (0.0, 1.0), loop.initial_state, rtol=1e-3,
                         atol=dict(ATOL), h0=1.0, controller=loop.controller)

    # the warm-up only compiles: one second of the same loop on a 4 x 4 fault (numba's
    # kernels do not depend on n); the full-size run below pays its own first steps
    compile_s = _first_run(lambda: first_second(fault_parameters(4, 4, operator)))
    cpu = time.process_time()
    params = fault_parameters(nx, nz, operator)
    model_cpu = time.process_time() - cpu
    t, cpu = time.perf_counter(), time.process_time()
    # the loop the controlled experiment runs: folded onto one element of each mirror pair
    # when it is mirror symmetric (sim.mirror_loop), unless "unfolded"
    loop, reduction = mirrored_closed_loop(params, "actuated", observer=observer,
                                           mirror=fold == "mirror", step_matrices=step_matrices,
                                           steps=int(days * DAY / LOOP_H_MAX))
    keys = {"n": params.n, "d_max": params.d_max, "t_op": params.t_op,
            **_operator_keys(params, operator)}
    x0 = loop.initial_state
    delta0 = np.array(params.initial_slip)
    del params          # the folded loop holds its own (n/2) matrices
    monitor = LoopMonitor(cap, progress)
    res = integrate(loop.plant, (0.0, days * DAY), x0, controller=loop.controller, rtol=1e-3,
                    atol=dict(ATOL), h0=1.0, h_max=LOOP_H_MAX, stop=monitor,
                    step_matrices=loop.step_matrices)
    res = expand_loop_result(res, reduction, loop.controller)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    mean_slip = np.mean(res.slip - delta0, axis=1)
    ref = np.array([reference(tk, keys["d_max"], keys["t_op"])[0] for tk in res.t])
    value, when = _peak(res)
    return {"wall_s": wall, "cpu_s": cpu, "model_cpu_s": model_cpu, "compile_s": compile_s,
            "mirror": ("not used" if reduction is None else
                       f"{reduction.status}{': ' + reduction.reason if reduction.reason else ''}"),
            "step_matrices": f"{loop.step_matrices} ({loop.step_matrices_reason})",
            "status": res.status, "message": res.message, "days": days,
            "t_end_days": float(res.t[-1] / DAY),
            "steps": res.counters["steps"], "rejected": res.counters["rejected"],
            "evaluations": res.counters["rhs_evals"], "lcp_solves": res.counters["lcp_solves"],
            "final_mean_slip": float(mean_slip[-1]),
            "worst_tracking": float(np.max(np.abs(mean_slip - ref))),
            "peak_rate": value, "peak_time_days": when / DAY,
            **{k: v for k, v in keys.items() if k not in ("d_max", "t_op")}}


CASES = {"kernel": case_kernel, "operator": case_operator, "certify": case_certify,
         "quake": case_quake, "loop": case_loop}


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog="CASE and its arguments: see the module docstring "
                                        "(e.g. quake paper 60 1e-8, loop 20 20 360 observer)")
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("grid", nargs="+", metavar="ARG", help="NX NZ (or paper), then the "
                                                           "case's own arguments")
    ap.add_argument("--operator", choices=("dense", "fft", "hmatrix"), default=None,
                    help="fault.operator of the generated fault (how K_s is built)")
    ap.add_argument("--cap", type=float, default=None,
                    help="loop: stop after this many wall seconds of integration")
    ap.add_argument("--progress", default=None,
                    help="loop: append a progress line to this file about every minute")
    ap.add_argument("--step-matrices", choices=("auto", "dense", "krylov"), default=None,
                    help="loop: the step matrices as arrays or products (default auto)")
    args = ap.parse_args(argv)
    if ((args.cap is not None or args.progress is not None or args.step_matrices is not None)
            and args.case != "loop"):
        ap.error("--cap, --progress and --step-matrices are options of the loop case")
    name, grid = args.case, args.grid
    if grid[0] == "paper":
        if args.operator is not None or name == "operator":
            ap.error("--operator and the operator case need a generated grid NX NZ, not paper")
        dims, rest = (None, None), grid[1:]
    else:
        dims, rest = (int(grid[0]), int(grid[1])), grid[2:]
    extra: list[Any] = [float(rest[0]), *rest[1:]] if rest else []
    loop_options = ({"cap": args.cap, "progress": args.progress,
                     "step_matrices": args.step_matrices or "auto"} if name == "loop" else {})
    out = CASES[name](*dims, *extra, operator=args.operator, **loop_options)
    out["peak_rss_mb"] = _peak_rss_mb()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
