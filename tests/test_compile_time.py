"""Issue 12 (3): numba's compilation is not part of a run's wall time.

On a cold numba cache the first run of a process compiled the LCP kernels inside the
integrator's clock: ``python -m experiments uncontrolled`` reported 16.3 s on a fresh install
against 1.24 s on the rerun.  The integrators now warm the kernels before they start the
clock and report the compilation as ``compile_s``.
"""

import json
import os
import subprocess
import sys

import pytest

SCRIPT = """
import json
import sim
block = sim.FrictionSystem([[1.0]], [[1.0]], [[0.0]], sim.StaticKinetic(1.0, 0.5), 1.0,
                           external_force=lambda t: [-0.2 * t])
out = {}
for method in ("events", "timestepping"):
    res = sim.simulate(block, (0.0, 12.0), (0.0, 0.0, 0.0), method=method)
    out[method] = (res.wall_s, res.compile_s, len(res.events))
print(json.dumps(out))
"""


@pytest.mark.slow
def test_cold_numba_cache_compile_time_is_reported_apart_from_wall(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, check=True, timeout=600)
    runs = json.loads(out.stdout.strip().splitlines()[-1])
    wall_ev, compile_ev, events_ev = runs["events"]
    wall_ts, compile_ts, events_ts = runs["timestepping"]
    assert events_ev > 0 and events_ts > 0
    assert compile_ev > 0.5                     # the cold cache was compiled ...
    assert wall_ev < 0.5 * compile_ev           # ... outside the run's clock
    assert compile_ts == 0.0                    # already loaded in this process
    assert wall_ts < 0.5 * compile_ev
