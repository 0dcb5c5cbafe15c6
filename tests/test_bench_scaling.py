"""The machinery of the scaling table and figure (``benchmarks/bench_scaling.py``,
``benchmarks/scaling_report.py``) on synthetic measurements: the power-law fit, the target
verdicts, the 'not available' rows, the JSON round trip.  Nothing is timed here."""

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
