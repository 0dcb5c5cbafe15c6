"""SimulationResult: validation, save/load round trip, concatenate."""

import json

import numpy as np
import pytest

from sim.result import EventRecord, MethodSwitch, PeakRate, SimulationResult, concatenate


def make(t0: float, t1: float, n: int = 2, offset: float = 0.0) -> SimulationResult:
    t = np.linspace(t0, t1, 4)
    slip = np.outer(t, np.ones(n))
    return SimulationResult(
        t=t, slip=slip, displacement=slip + 1, velocity=np.ones((4, n)),
        modes=np.ones((4, n)), controller_state=np.zeros((4, 1)), pressure=np.ones((4, 1)),
        events=[EventRecord(t0 + 0.5, 1, "stick", -0.4, 0.5)],
        energy={"elastic": t**2, "kinetic": np.ones(4), "friction_dissipated": t - t0 + offset,
                "viscous_dissipated": np.zeros(4), "pressure_work": np.zeros(4),
                "external_work": np.zeros(4)},
        counters={"steps": 3, "lcp_solves": 5}, wall_s=0.25, method="timestepping",
        switches=[MethodSwitch(t0, "events", "timestepping", "rate")], compile_s=1.5,
        peak_slip_rate=PeakRate(2.0, t0 + 0.1, 1))


def test_save_load_round_trip(tmp_path):
    res = make(0.0, 3.0)
    path = res.save(tmp_path / "run")
    assert path.suffix == ".npz"
    back = SimulationResult.load(path)
    for key in ("t", "slip", "displacement", "velocity", "modes", "controller_state",
                "pressure"):
        np.testing.assert_array_equal(getattr(back, key), getattr(res, key))
    assert back.events == res.events and back.switches == res.switches
    assert back.compile_s == 1.5 and back.peak_slip_rate == res.peak_slip_rate
    assert back.counters["lcp_solves"] == 5 and back.counters["rejected"] == 0
    summary = json.loads(path.with_suffix(".json").read_text())
    assert summary["status"] == "success" and summary["events"][0]["transition"] == "stick"
    assert summary["final_energy"]["elastic"] == pytest.approx(9.0)


def test_concatenate_offsets_cumulative_energy_and_sums_counters():
    a, b = make(0.0, 3.0), make(3.0, 6.0)
    c = concatenate([a, b])
    assert c.t.size == 7                       # the repeated t = 3 row appears once
    np.testing.assert_allclose(c.energy["friction_dissipated"][-1], 6.0)
    np.testing.assert_allclose(c.energy["elastic"][-1], 36.0)
    assert c.counters["steps"] == 6 and len(c.events) == 2 and len(c.switches) == 2
    assert c.wall_s == pytest.approx(0.5) and c.compile_s == pytest.approx(3.0)
    assert c.peak_slip_rate == a.peak_slip_rate


def test_validation_names_the_field():
    with pytest.raises(ValueError, match="modes"):
        SimulationResult(t=[0, 1], slip=np.zeros((2, 1)), displacement=np.zeros((2, 1)),
                         velocity=np.zeros((2, 1)), modes=np.zeros((3, 1)))
    with pytest.raises(ValueError, match="status"):
        SimulationResult(t=[0], slip=np.zeros((1, 1)), displacement=np.zeros((1, 1)),
                         velocity=np.zeros((1, 1)), modes=np.zeros((1, 1)), status="ok")
    with pytest.raises(ValueError, match="begins before"):
        concatenate([make(0.0, 3.0), make(1.0, 4.0)])
