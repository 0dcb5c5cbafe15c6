"""pressure_feasibility with subnormal scales (C_h = 5e-324 1/s, t_op = 5e-324 s) and pump
bounds: C_h^-1 dp/dt overflows, the enclosure of the well pressures is inf on every segment
and no bisection can decide it.  The check stops at once, not proved, saying what overflowed
(it used to bisect every segment to the deepest level in subnormal arithmetic: > 120 s)."""

import signal
from pathlib import Path

import pytest

from passivity_cert import load_parameters
from passivity_cert.checks.feasibility import check_pressure_feasibility

TEXT = (Path(__file__).parent / "data" / "valid_two_block.toml").read_text()
PUMPS = "diffusion = [[2.88e-7]]         # 1/s\nwell_pressure_min = -1e6\nwell_pressure_max = 1e6"


@pytest.mark.parametrize(("entry", "tiny"), [("diffusion = [[2.88e-7]]", "diffusion = [[5e-324]]"),
                                             ("t_op = 1.0e6", "t_op = 5e-324")])
def test_subnormal_scale_stops_with_an_overflow(tmp_path, entry, tiny):
    text = TEXT.replace("diffusion = [[2.88e-7]]         # 1/s", PUMPS)
    assert entry in text
    path = tmp_path / "tiny.toml"
    path.write_text(text.replace(entry, tiny))
    params = load_parameters(path)

    def too_slow(*_):
        raise TimeoutError("pressure_feasibility did not stop within 30 s")

    old = signal.signal(signal.SIGALRM, too_slow)
    signal.alarm(30)
    try:
        check = check_pressure_feasibility(params)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert not check.passed
    assert "overflowed" in check.detail and "well pressures" in check.detail, check.detail


def test_tiny_but_normal_t_op_still_proves_the_violation(tmp_path):
    """t_op = 1e-300: the rate overflows on the wide segments only; bisection reaches
    segments where the pumps' bound is proved broken (the verdict is not softened)."""
    text = TEXT.replace("diffusion = [[2.88e-7]]         # 1/s", PUMPS)
    path = tmp_path / "small.toml"
    path.write_text(text.replace("t_op = 1.0e6", "t_op = 1e-300"))
    check = check_pressure_feasibility(load_parameters(path))
    assert not check.passed and check.witness["status"] == "violated", check.detail
