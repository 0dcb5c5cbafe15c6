"""CPU s, wall s and peak resident memory of every check of ``certify`` on an N x N fault.

    OPENBLAS_NUM_THREADS=1 python benchmarks/certify_per_check.py N [auto|on|off] [ID,ID,...]

Builds the paper's fault on an N x N grid (``fault_cases.fault_parameters``: cutde kernel,
L1 = 0, L2 = 1, l_delta omitted; above 2500 elements the mirror build) and runs
``certify(params, checks=ID, mirror=...)`` one check after the other in this process, inside
one ``shared_verifications`` block (a question asked again is answered from memory, as in
one ``certify``).  Prints one JSON line for the build and one per check: CPU and wall
seconds, the peak resident memory while it ran (sampled every 20 ms from ``/proc/self/statm``,
MiB, the parameter set included) and the verdict.  ``mirror``: ``auto`` (above 2500
elements), ``on`` or ``off`` (``docs/operators.md``, the certificate at n = 10,000).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import threading
import time

from fault_cases import fault_parameters

from passivity_cert.certify import CHECK_IDS, certify
from passivity_cert.verify.memory import shared_verifications

MIRROR = {"auto": None, "on": True, "off": False}


class PeakSampler:
    """The largest resident set size seen since :meth:`reset` (MiB), sampled in a thread."""

    def __init__(self, period: float = 0.02) -> None:
        self.period, self.peak = period, 0.0
        self.lock = threading.Lock()       # a reset is never overwritten by an older peak
        threading.Thread(target=self._run, daemon=True).start()

    @staticmethod
    def resident() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    def reset(self) -> float:
        with self.lock:
            self.peak = self.resident()
            return self.peak

    def _run(self) -> None:
        while True:
            with self.lock:
                self.peak = max(self.peak, self.resident())
            time.sleep(self.period)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("size", type=int, help="grid side N (n = N^2)")
    ap.add_argument("mirror", nargs="?", default="auto", choices=sorted(MIRROR))
    ap.add_argument("checks", nargs="?", default=",".join(CHECK_IDS),
                    help="comma-separated check ids (default: all)")
    args = ap.parse_args(argv)
    size, mirror, wanted = args.size, MIRROR[args.mirror], args.checks.split(",")
    sampler = PeakSampler()
    cpu, wall = time.process_time(), time.perf_counter()
    params = fault_parameters(size, size)
    print(json.dumps({"stage": "build", "n": params.n, "cpu_s": time.process_time() - cpu,
                      "wall_s": time.perf_counter() - wall, "peak_mb": sampler.peak,
                      "operator": params.operator_choice.statement}), flush=True)
    with shared_verifications():
        for check_id in wanted:
            base = sampler.reset()
            cpu, wall = time.process_time(), time.perf_counter()
            check = certify(params, checks=check_id, mirror=mirror).checks[0]
            print(json.dumps({"check": check_id, "cpu_s": round(time.process_time() - cpu, 2),
                              "wall_s": round(time.perf_counter() - wall, 2),
                              "peak_mb": round(sampler.peak), "base_mb": round(base),
                              "status": check.status.value, "margin": check.margin.absolute,
                              "detail": check.detail[:300]}), flush=True)
    print(json.dumps({"stage": "end", "ru_maxrss_mb":
                      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
