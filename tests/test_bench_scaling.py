"""The machinery of the scaling table and figure (``benchmarks/bench_scaling.py``,
``benchmarks/scaling_report.py``) on synthetic measurements: the power-law fit, the target
verdicts, the 'not available' rows, the JSON round trip.  Nothing is timed here."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_scaling
import scaling_report as report

GIB = 2**30


DETAIL = {"kernel": {"memory_mb": 1.0, "accuracy": "exact"},
          "loop": {"t_end_days": 360.0, "steps": 10, "evaluations": 20, "status": "success"},
          "quake": {"events": 1, "steps": 2, "status": "success"}}
"""What the cases report besides the timings (``benchmarks/fault_cases.py``)."""


def record(stage, size, operator="dense", cpu=None, peak_mb=100.0, status="done", reason=""):
    rec = {"stage": stage, "size": size, "n": size * size, "operator": operator,
           "status": status, "reason": reason, "command": "synthetic", "commit": "abc1234",
           "started_utc": "2026-12-23 00:00:00", "result": {}}
    if status == "done":
        rec["result"] = {"cpu_s": cpu, "wall_s": 1.5 * cpu, "peak_rss_mb": peak_mb,
                         **DETAIL.get(stage, {})}
    return rec


def target(stage, n):
    (found,) = [t for t in report.TARGETS if t.stage == stage and t.n == n]
    return found


def test_power_law_recovers_a_known_exponent_and_prefactor():
    ns = [100, 400, 900, 2500]
    b, a = report.power_law(ns, [3.0 * n**1.5 for n in ns])
    assert b == pytest.approx(1.5, rel=1e-12) and a == pytest.approx(3.0, rel=1e-10)
    assert report.power_law([100, 100], [1.0, 2.0]) is None


def test_fits_use_only_finished_sizes_per_stage_and_operator():
    records = [record("quake", 10, cpu=2.0), record("quake", 20, cpu=2.0 * 4**1.25),
               record("quake", 30, status="timeout", reason="stopped"),
               record("quake", 10, "fft", cpu=1.0), record("kernel", 10, "fft", cpu=0.1),
               record("kernel", 100, "fft", cpu=0.1 * 100**0.9)]
    fits = {(f.stage, f.operator): f for f in report.fits(records)}
    assert set(fits) == {("quake", "dense"), ("kernel", "fft")}
    assert fits["quake", "dense"].ns == (100, 400)
    assert fits["quake", "dense"].exponent == pytest.approx(1.25, rel=1e-12)
    assert fits["kernel", "fft"].exponent == pytest.approx(0.9, rel=1e-12)
    assert fits["kernel", "fft"].cpu(10_000) == pytest.approx(0.1 * 100**0.9, rel=1e-10)


def test_targets_met_not_met_and_not_run():
    quake = target("quake", 10_000)                       # <= 600 CPU s, <= 8 GB
    met = report.judge(quake, record("quake", 100, "fft", cpu=599.0, peak_mb=7e9 / 2**20))
    assert met.status == "met" and met.margin == pytest.approx(1 / 600)
    slow = report.judge(quake, record("quake", 100, "fft", cpu=601.0, peak_mb=100.0))
    assert slow.status == "not met" and slow.margin == pytest.approx(-1 / 600)
    big = report.judge(quake, record("quake", 100, "fft", cpu=10.0, peak_mb=8.1e9 / 2**20))
    assert big.status == "not met" and "8.1 GB vs 8 GB" in big.witness
    stopped = report.judge(quake, record("quake", 100, status="timeout", reason="stopped"))
    assert stopped.status == "not run" and stopped.margin is None
    assert report.judge(quake, None).status == "not run"
    built = report.judge(target("kernel", 10_000), record("kernel", 100, "fft", cpu=36.0))
    assert built.status == "met" and built.margin == 0.0


def test_a_target_is_met_if_one_operator_meets_it():
    loop = target("loop", 2500)                           # <= 300 CPU s
    records = [record("loop", 50, "dense", cpu=692.0), record("loop", 50, "fft", cpu=250.0),
               record("loop", 40, "fft", cpu=1.0)]
    best = report.judge_all(loop, records)
    assert best.status == "met" and best.operator == "fft"
    assert report.judge_all(loop, records[:1]).status == "not met"
    unavailable = record("certify", 100, status="not available", reason="not available: x")
    none = report.judge_all(target("certify", 10_000), [unavailable])
    assert none.status == "not run" and "not available: x" in none.witness
    assert report.judge_all(target("certify", 10_000), []).witness == "no measurement"


def test_a_size_that_does_not_fit_is_a_not_available_row():
    why = bench_scaling.availability("certify", 100, "dense", available=64 * GIB)
    assert why == ("not available: the parameter generator stores dense n x n matrices "
                   "(n <= 2500)")
    # the mirror build of the parameter set: fft, an even grid, its memory
    assert bench_scaling.availability("certify", 100, "fft", available=64 * GIB) is None
    assert bench_scaling.availability("certify", 99, "fft", available=64 * GIB) == why
    short = bench_scaling.availability("certify", 100, "fft", available=4 * GIB)
    assert short.startswith("not available: fault.nx: the mirror build")
    assert bench_scaling.availability("certify", 50, "dense", available=64 * GIB) is None
    dense = bench_scaling.availability("kernel", 100, "dense", available=GIB)
    assert dense.startswith("not available: fault.operator:") and "'fft'" in dense
    assert bench_scaling.availability("kernel", 100, "fft", available=GIB) is None
    # the quake runs folded from the FFT blocks above the generator's limit, dense does not
    assert bench_scaling.availability("quake", 100, "fft", available=GIB) is None
    assert bench_scaling.availability("quake", 100, "dense", available=64 * GIB) == why
    items = bench_scaling.plan([100], ["kernel", "loop"], ["dense", "fft"], available=GIB)
    rows = [bench_scaling.measure(item, None, {"command": "c", "commit": "x"}, None)
            for item in items if item.unavailable]
    assert [(r["stage"], r["operator"], r["status"]) for r in rows] == [
        ("kernel", "dense", "not available"), ("loop", "dense", "not available"),
        ("loop", "fft", "not available")]
    text = report.table(rows)
    assert text.count("| not available: ") == 3 and "| loop | 10000 | <= 1 h CPU" in text


def test_a_stopped_run_keeps_the_records_it_finished(tmp_path, monkeypatch):
    calls = []

    def fake_case(args, tree, timeout):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return {"cpu_s": 1.0, "wall_s": 2.0, "peak_rss_mb": 80.0, "n": 100, **DETAIL["kernel"]}

    monkeypatch.setattr(bench_scaling, "run_case", fake_case)
    out = tmp_path / "partial.json"
    with pytest.raises(KeyboardInterrupt):
        bench_scaling.main(["--sizes", "10", "--stages", "kernel,model", "--operators",
                            "fft", "--json", str(out)])
    (kept,) = report.load(out)
    assert calls[0][:4] == ["operator", "10", "10", "--operator"]
    assert kept["stage"] == "kernel" and kept["result"]["cpu_s"] == 1.0


def test_from_json_redraws_the_saved_table_and_figure(tmp_path, capsys):
    records = [record("kernel", 10, "fft", cpu=0.05), record("kernel", 100, "fft", cpu=36.0),
               record("loop", 10, cpu=8.0), record("loop", 20, cpu=10.0),
               record("loop", 100, status="not available", reason="not available: y")]
    saved = tmp_path / "m.json"
    report.save(saved, records)
    md, fig = tmp_path / "t.md", tmp_path / "f.png"
    assert bench_scaling.main(["--from-json", str(saved), "--markdown", str(md),
                               "--figure", str(fig)]) == 0
    text = report.table(records)
    assert text in capsys.readouterr().out and md.read_text().endswith(text)
    assert "| kernel | fft | 100 x 100 | 10000 | 36 | 54 | 100 |" in text
    assert "| kernel | 10000 | builds | met | fft: built |" in text
    assert f"n^{np.log(10 / 8) / np.log(4):.2f}" in text
    assert fig.stat().st_size > 0 and fig.with_suffix(".pdf").stat().st_size > 0
    assert report.load(saved) == records


def test_a_bad_measurement_file_is_exit_2_with_the_reason(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "other"}')
    assert bench_scaling.main(["--from-json", str(bad)]) == 2
    assert "expected {\"format\": \"bench_scaling/1\"" in capsys.readouterr().err
    report.save(bad, [{**record("kernel", 10, cpu=1.0), "result": {"cpu_s": 1.0}}])
    assert report.main([str(bad)]) == 2
    assert "records[0].result: expected cpu_s, wall_s and peak_rss_mb" in \
        capsys.readouterr().err


def stopped_loop(size, operator="fft", cpu=2700.0, day=123.4):
    """A loop stage that stopped itself at ``day`` (``fault_cases loop --cap``)."""
    rec = record("loop", size, operator, cpu=cpu, peak_mb=9000.0)
    rec["result"].update(status="stopped", t_end_days=day, days=360.0, steps=777,
                         message="t = 1: stopped by the cap of 2700 s wall (--cap)")
    return rec


def test_a_loop_stopped_by_the_cap_is_not_finished_and_left_out_of_the_fits():
    loop = target("loop", 10_000)                         # <= 3600 CPU s, <= 12 GB
    capped = stopped_loop(100)                            # under both bounds, yet not a pass
    verdict = report.judge(loop, capped)
    assert verdict.status == "not finished" and verdict.margin is None
    assert "STOPPED at day 123.4 of 360 after 2700 CPU s, 777 steps" in verdict.witness
    records = [record("loop", 10, "fft", cpu=8.0), record("loop", 20, "fft", cpu=32.0),
               capped]
    (fit,) = report.fits(records)
    assert fit.ns == (100, 400) and fit.exponent == pytest.approx(1.0, rel=1e-12)
    assert report.judge_all(loop, records).status == "not finished"
    failed_quake = record("quake", 100, "fft", cpu=10.0)
    failed_quake["result"]["status"] = "failed"
    assert report.judge(target("quake", 10_000), failed_quake).status == "not finished"


def test_the_markdown_of_a_partial_run(tmp_path):
    killed = record("loop", 100, "fft", status="timeout", reason="stopped after 5400 s wall")
    killed["progress"] = {"day": 200.25, "steps": 900, "cpu_s": 5000.0, "wall_s": 5300.0,
                          "peak_rss_mb": 9500.0}
    quake = {"final_mean_slip": 0.2444, "peak_rate": 1.5, "steps": 1356, "events": 2500}
    dense, fft = record("quake", 30, cpu=3.0), record("quake", 30, "fft", cpu=4.0)
    dense["result"].update(quake)
    fft["result"].update(quake, final_mean_slip=0.2444 * (1 + 2e-9))
    records = [record("kernel", 100, "fft", cpu=34.0), dense, fft, killed,
               stopped_loop(50, "dense")]
    saved, md = tmp_path / "partial.json", tmp_path / "partial.md"
    report.save(saved, records)
    report.render(report.load(saved), md)
    text = md.read_text()
    assert ("| loop | fft | 100 x 100 | 10000 | - | - | - | - | stopped after 5400 s wall; "
            "last progress: day 200.2 after 5000 CPU s, 900 steps, 9500 MB | <= 1 h CPU, "
            "<= 12 GB | not run |") in text
    assert "| loop | 2500 | <= 5 min CPU | not finished | dense: STOPPED at day 123.4" in text
    assert ("| quake | 900 | fft | 0.2444000000 | 0.2444000005 | 2.0e-09 | 1.5 | 1.5 | "
            "0.0e+00 | 1356 / 1356 | 2500 / 2500 events | 3 / 4 |") in text
    assert "| kernel | 10000 | builds | met | fft: built |" in text
    assert report.stopped_points(records, "loop", "fft") == [(10_000, 5000.0)]
    assert report.stopped_points(records, "loop", "dense") == [(2500, 2700.0)]
    assert report.stopped_points(records, "quake", "fft") == []


def test_a_killed_loop_keeps_its_last_progress_line(tmp_path, monkeypatch):
    out = tmp_path / "run.json"

    def killed_case(args, tree, timeout):
        assert args[-4:-2] == ["--cap", "60"]
        Path(args[-1]).write_text('{"day": 1.0, "steps": 5, "cpu_s": 9.0, "wall_s": 9.5, '
                                  '"peak_rss_mb": 80.0}\n{"day": 2.5, "steps": 11, "cpu_s": '
                                  '19.0, "wall_s": 20.0, "peak_rss_mb": 81.0}\n')
        return {"error": "> 30 s", "timeout_s": timeout}

    monkeypatch.setattr(bench_scaling, "run_case", killed_case)
    bench_scaling.main(["--sizes", "4", "--stages", "loop", "--operators", "dense",
                        "--timeout", "30", "--cap", "60", "--json", str(out)])
    (rec,) = report.load(out)
    assert rec["status"] == "timeout" and rec["progress"]["day"] == 2.5
    assert "last progress: day 2.5 after 19 CPU s, 11 steps" in report.detail(rec)


def test_the_loop_monitor_writes_progress_and_stops_at_the_cap(tmp_path):
    import fault_cases

    log = tmp_path / "progress"
    free = fault_cases.LoopMonitor(None, str(log), every=0.0)
    assert free(86400.0) is None and free(2 * 86400.0) is None
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(p["day"], p["steps"]) for p in lines] == [(1.0, 1), (2.0, 2)]
    capped = fault_cases.LoopMonitor(0.0, None)
    assert "stopped by the cap of 0 s wall" in capped(1.0)


def test_big_stages_hold_the_lock_and_small_ones_do_not(tmp_path):
    import fcntl

    path = tmp_path / "bigmem.lock"
    assert bench_scaling.big_memory_lock(path, 900, 2500) is None
    assert bench_scaling.big_memory_lock(None, 10_000, 2500) is None
    held = bench_scaling.big_memory_lock(path, 2500, 2500)
    with open(path) as other:
        with pytest.raises(BlockingIOError):
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.close()
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
