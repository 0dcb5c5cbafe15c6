"""Sensor placement (passivity_cert.design.placement): margin, greedy, candidates, CLI."""

import itertools
import tomllib

import numpy as np
import pytest
import scipy.linalg

from passivity_cert import load_parameters
from passivity_cert.cli import main
from passivity_cert.design.placement import (
    _deficits,
    expand_candidates,
    fault_geometry,
    finsler_margin,
    greedy_placement,
    onset_stiffness,
)
from passivity_cert.model.errors import ParameterError

SMALL = """name = "small"
[fault]
nx = 4
nz = 2
wells_x = 2
wells_z = 1
[friction]
law = "slip_weakening"
mu_res = 0.5
dmu = -0.1
d_c = 0.15
[actuation]
diffusion = [[2.88e-07, 0.0], [0.0, 2.88e-07]]
well_pressure_min = [-15000000.0, -15000000.0]
well_pressure_max = [22500000.0, 22500000.0]
effective_stress_margin = 200000.0
[control]
lambda_delta = 400000000.0
lambda_v = 2999911998.7092957
lambda_xi = 50000000000.0
mu_min = 0.25
l_delta = 43000000.0
l_v = 1.0
storage_weight = 10000000.0
[reference]
d_max = 0.03
t_op = 31104000.0
[observer]
epsilon = 0.1
"""
# d_max = 0.03 m: pressure_feasibility proves the branch from r = 0 of this small fault to
# 0.03 m; it folds near r = 0.0348 m (docs/certificates.md)
# on the mirror plane x = 1500 m the strike rows are mirror symmetric: blind to the
# antisymmetric unstable mode of the small fault
SYMMETRIC = """
[[sensors]]
kind = "borehole_strain"
x = 1500.0
y = 300.0
z = 1500.0
component = "xy"
[[sensors]]
kind = "borehole_strain"
x = 1500.0
y = 800.0
z = 2500.0
component = "xy"
[[sensors]]
kind = "surface_velocity"
x = 1500.0
y = 800.0
component = "strike"
"""
ASYMMETRIC = """
[[sensors]]
kind = "borehole_strain"
x = 700.0
y = 300.0
z = 1500.0
component = "xy"
"""


def restricted_eigenvalues(S, rows):
    Z = scipy.linalg.null_space(rows)
    return np.linalg.eigvalsh(Z.T @ S @ Z)


def random_problem(rng, n=9, negative=3):
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    w = np.concatenate([-rng.uniform(1, 5, negative), rng.uniform(1, 5, n - negative)])
    return (Q * w) @ Q.T, rng.standard_normal((12, n))


@pytest.mark.parametrize("seed", range(5))
def test_batched_deficit_is_the_restriction_to_the_smaller_kernel(seed):
    """_deficits (Householder restriction, batched) against the null space computed directly."""
    rng = np.random.default_rng(seed)
    S, rows = random_problem(rng)
    Z = scipy.linalg.null_space(rows[:2])
    U = Z.T @ rows[2:].T
    U /= np.linalg.norm(U, axis=0)
    tau = 0.7
    got = _deficits(Z.T @ S @ Z, U, tau)
    want = [np.minimum(restricted_eigenvalues(S, rows[[0, 1, j]]) - tau, 0).sum()
            for j in range(2, 12)]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_margin_is_monotone_and_needs_as_many_rows_as_negative_eigenvalues(seed):
    rng = np.random.default_rng(seed)
    S, rows = random_problem(rng)
    margins = [finsler_margin(S, rows[:k]) for k in range(1, 9)]
    assert all(b >= a - 1e-12 for a, b in itertools.pairwise(margins))
    assert all(m < 0 for m in margins[:2])          # fewer rows than the 3 negative directions
    assert finsler_margin(S, rows[:0]) == pytest.approx(np.linalg.eigvalsh(S)[0])


def test_greedy_picks_the_asymmetric_row():
    """A mirror-symmetric S with an antisymmetric negative mode: rows invariant under the mirror
    cannot lift it; the greedy choice must take the one asymmetric row."""
    n = 6
    P = np.eye(n)[::-1]                                 # the mirror
    rng = np.random.default_rng(1)
    A = rng.standard_normal((n, n))
    S = A @ A.T + np.eye(n)
    S = 0.5 * (S + P @ S @ P)                           # commutes with the mirror
    anti = np.array([1.0, 0.5, 0.2, -0.2, -0.5, -1.0]) / np.sqrt(2.6)
    S -= (anti @ S @ anti + 1.0) * np.outer(anti, anti)  # a negative antisymmetric direction
    assert np.allclose(S, P @ S @ P) and np.linalg.eigvalsh(S)[0] < 0
    symmetric = rng.standard_normal((4, n))
    symmetric = symmetric + symmetric @ P
    asymmetric = np.array([[1.0, 0.3, 0.0, 0.0, 0.1, 0.0]])
    rows = np.vstack([np.zeros((1, n)), symmetric, asymmetric])     # a zero row sees nothing
    assert finsler_margin(S, symmetric) < 0
    chosen, steps = greedy_placement(S, rows, 1e-3, 6)
    assert chosen[0] == 5 and 0 not in chosen and steps[-1].margin >= 1e-3
    assert [st.count for st in steps] == list(range(1, len(chosen) + 1))


def small_params(tmp_path, candidates):
    base = tmp_path / "small.toml"
    base.write_text(SMALL)
    cand = tmp_path / "candidates.toml"
    cand.write_text(candidates)
    return base, cand


def test_small_fault_has_an_antisymmetric_unstable_mode(tmp_path):
    base, _ = small_params(tmp_path, SYMMETRIC)
    p = load_parameters(base)
    w, V = np.linalg.eigh(onset_stiffness(p))
    assert np.sum(w < 0) == 2
    modes = V[:, :2].T.reshape(2, 2, 4)
    assert np.allclose(modes[0], modes[0][:, ::-1]) and np.allclose(modes[1], -modes[1][:, ::-1])


def test_cli_placement_picks_the_asymmetric_station_and_certifies(tmp_path, capsys):
    base, cand = small_params(tmp_path, SYMMETRIC + ASYMMETRIC)
    out = tmp_path / "placed.toml"
    code = main(["design", str(base), "--sensors", str(cand), "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert code == 0, stdout + err
    assert "CERTIFIED" in stdout and "margin" in err
    assert "lower bound 2 sensors (inertia of K0 + W0); chosen 3" in stdout
    assert "certified observer_friction_well_posed: margin" in stdout
    placed = tomllib.loads(out.read_text())["observer"]["sensors"]
    assert {"kind": "borehole_strain", "x": 700.0, "y": 300.0, "z": 1500.0, "component": "xy",
            "noise_std": 1e-10} in placed
    assert len(placed) == 3
    assert (tmp_path / "placed_layout.png").stat().st_size > 10_000
    assert main(["check", str(out)]) == 0


def test_cli_placement_exits_1_when_no_subset_certifies(tmp_path, capsys):
    base, cand = small_params(tmp_path, SYMMETRIC)
    out = tmp_path / "placed.toml"
    code = main(["design", str(base), "--sensors", str(cand), "--out", str(out)])
    stdout, _ = capsys.readouterr()
    assert code == 1
    assert "not certified" in stdout and "best margin -" in stdout
    assert len(tomllib.loads(out.read_text())["observer"]["sensors"]) == 3
    assert (tmp_path / "placed_layout.png").exists()


def test_candidate_grids_and_their_errors(tmp_path):
    base, _ = small_params(tmp_path, SYMMETRIC)
    p = load_parameters(base)
    g = fault_geometry(p)
    grid = expand_candidates({"surface_grid": [{"spacing": 500.0, "radius": 1000.0,
                                                "components": ["up"]}]}, p, g)
    xy = np.array([(s.x, s.y) for s in grid])
    dx = np.maximum(0, np.maximum(-xy[:, 0], xy[:, 0] - 3000.0))
    assert np.all(np.hypot(dx, xy[:, 1]) <= 1000.0)
    assert not np.any((xy[:, 1] == 0) & (dx == 0))            # nothing on the trace
    assert {(3500.0, 0.0), (1500.0, 1000.0)} <= {tuple(v) for v in xy}
    wells = expand_candidates({"well_boreholes": [{"offsets": [150.0], "spacing": 500.0}]}, p, g)
    assert {s.x for s in wells} == {750.0, 2250.0} and {s.y for s in wells} == {150.0, -150.0}
    for doc, key in (({"surface_grid": [{"spacing": -1.0, "radius": 10.0}]},
                      "surface_grid[0].spacing"),
                     ({"borehole_grid": [{"x": [1.0], "y": [0.0], "z": [100.0]}]},
                      "borehole_grid[0]#0.y"),
                     ({"sensors": [{"kind": "surface_velocity", "x": 5.0, "y": 0.0,
                                    "component": "up"}]}, "sensors[0].y"),
                     ({"stations": []}, "stations")):
        with pytest.raises(ParameterError) as info:
            expand_candidates(doc, p, g)
        assert str(info.value).startswith(key + ":")


def test_design_skips_the_covering_when_a_cheap_check_fails(monkeypatch):
    """design_sliding_observer runs observer_sliding_hurwitz (minutes when it cannot succeed)
    only for a candidate that passes the cheap checks; else it is a failure, not evaluated."""
    from passivity_cert.design import sliding_gains
    from passivity_cert.results import Check, Margin, Status

    calls = []
    monkeypatch.setattr(sliding_gains, "check_observer_sliding_hurwitz",
                        lambda *a, **k: calls.append(1))
    monkeypatch.setattr(sliding_gains, "check_observer_friction_well_posed",
                        lambda *a, **k: Check(id="observer_friction_well_posed",
                                              status=Status.FAIL, margin=Margin(-1.0, -1.0, ""),
                                              method="stub", detail="stub"))
    from passivity_cert.model.parameters import apply_overrides, parameters_from_dict

    p = parameters_from_dict(apply_overrides(tomllib.loads(SMALL),
                                             {"observer.output": {"blocks": [4, 2]}}))
    lines = []
    design = sliding_gains.design_sliding_observer(p, progress=lines.append)
    assert calls == [] and not design.certified
    sliding = design.checks[1]
    assert sliding.id == "observer_sliding_hurwitz" and sliding.status is Status.FAIL
    assert "observer_friction_well_posed failed" in sliding.detail
    assert lines and all("observer_friction_well_posed FAIL" in line for line in lines)


def test_shipped_borehole_design_has_at_most_8_sensors_off_the_fault_and_a_margin():
    p = load_parameters("paper_fault_boreholes.toml")
    assert 1 <= len(p.sensors) <= 8 and p.m == len(p.sensors)
    assert {s.kind for s in p.sensors} <= {"surface_velocity", "borehole_strain"}
    assert all(s.component in ("strike", "normal", "up", "xx", "yy", "xy", "zz")
               for s in p.sensors)
    assert p.q == 25 and p.d_max == 0.35 and p.well_weights is not None   # per-well reach
    assert finsler_margin(onset_stiffness(p), p.output) > 1e5
    mirror = np.arange(100).reshape(10, 10)[:, ::-1].ravel()
    assert not np.allclose(p.output[:, mirror], p.output)      # not mirror symmetric


def test_shipped_borehole_design_certifies_as_a_whole(capsys):
    """7 borehole gauges and the 5 x 5 wells of ``design --reference`` at its largest proved
    d_max: every check passes, each proved (docs/certificates.md, "The paper's target")."""
    assert main(["check", "paper_fault_boreholes.toml"]) == 0
    assert "CERTIFIED: 20/20 checks pass, each proved" in capsys.readouterr().out


def test_cli_placement_stops_when_only_a_check_independent_of_the_sensors_fails(tmp_path,
                                                                                capsys):
    """At d_max = 0.3 m pressure_feasibility of the small fault is not proved (its branch
    folds near 0.0348 m): the first layout that passes every sensor check ends the search."""
    base, cand = small_params(tmp_path, SYMMETRIC + ASYMMETRIC)
    base.write_text(SMALL.replace("d_max = 0.03", "d_max = 0.3"))
    out = tmp_path / "placed.toml"
    code = main(["design", str(base), "--sensors", str(cand), "--out", str(out)])
    stdout, _ = capsys.readouterr()
    assert code == 1
    assert "every check that depends on the sensors passes, but pressure_feasibility" in stdout
    assert "with its gains" in stdout
    written = tomllib.loads(out.read_text())["observer"]
    assert len(written["sensors"]) == 3 and np.any(np.asarray(written["L1"]) != 0)
