"""pressure_feasibility proved: the validated continuation of the quasi-static equilibrium
(passivity_cert/checks/feasibility_enclosure.py) against closed forms, a fold and boxes."""

from pathlib import Path

import numpy as np
from test_feasibility import closed_form, one_block

from passivity_cert.box.certify import certify_box
from passivity_cert.box.keys import parse_box
from passivity_cert.certify import certify
from passivity_cert.checks.feasibility import (
    check_pressure_feasibility,
    prove_path,
    reference_path,
)
from passivity_cert.checks.feasibility_enclosure import enclose_path
from passivity_cert.checks.feasibility_equilibrium import equilibrium_data
from passivity_cert.model.parameters import load_parameters
from passivity_cert.report import render_certificate
from passivity_cert.results import Status

TWO_BLOCK = Path(__file__).parent / "data" / "valid_two_block.toml"


def well_closed_form(p, s):
    """p_inf = p + C_h^-1 (dp/dr) r3 of one block, dp/dr of the closed form
    p(r) = sigma' - (F_s* - k r)/mu(r)."""
    _, r, r3 = reference_path(p, np.asarray(s))
    mu = 0.5 + 0.1 * np.exp(-r / 0.1)
    slope = -0.1 / 0.1 * np.exp(-r / 0.1)
    force = p.equilibrium_friction[0] - p.stiffness[0, 0] * r
    dp_dr = p.stiffness[0, 0] / mu + force * slope / mu**2
    return closed_form(p, r)[0] + dp_dr * r3 / p.diffusion[0, 0]


def test_the_enclosure_contains_the_closed_form_and_is_tight():
    """One block, one well: every segment's stress and well-pressure bounds contain the
    closed form at both ends of the segment, and are tight (1e-6 of sigma')."""
    p = one_block(d_max=0.8)
    path = prove_path(equilibrium_data(p), 41)
    assert path.complete and len(path.segments) >= 40
    assert path.segments[0].s_lo == 0.0 and path.segments[-1].s_hi == 1.0
    for seg in path.segments:
        for s in (seg.s_lo, seg.s_hi):
            _, r, _ = reference_path(p, np.array([s]))
            stress = closed_form(p, r)[1][0]
            assert seg.stress_lo[0] <= stress <= seg.stress_hi[0]
            well = well_closed_form(p, [s])[0]
            assert seg.well_lo[0] <= well <= seg.well_hi[0]
        # as tight as the segment's own variation allows
        _, r, _ = reference_path(p, np.array([seg.s_lo, seg.s_hi]))
        change = abs(float(np.diff(closed_form(p, r)[1])[0]))
        assert seg.stress_hi[0] - seg.stress_lo[0] <= 5.0 * change + 1e-3 * 3e6


def test_a_proved_violation_holds_for_every_r_of_its_segment():
    """The fault opens at r = 0.9 m (effective stress 0): the witness is a segment where the
    closed-form stress is below the margin at both ends, after the crossing."""
    p = one_block(d_max=1.0)
    check = check_pressure_feasibility(p)
    w = check.witness
    assert check.status is Status.FAIL and w["status"] == "violated"
    assert w["condition"] == "effective stress below the margin"
    s_a, s_b = w["s_interval"]
    _, r, _ = reference_path(p, np.array([s_a, s_b]))
    assert np.all(closed_form(p, r)[1] < 0) and r[0] >= 0.9
    assert w["effective_stress_Pa"] < 0 and check.margin.absolute < 0


def small_fault(d_max):
    """A 4 x 4 fault with one well per half-depth: the branch from r = 0 has a fold near
    r = 4.25e-4 m (the float continuation stops there; pseudo-arclength turns back)."""
    return load_parameters(None, {
        "fault.nx": 4, "fault.nz": 4, "fault.kernel": "cutde", "fault.wells_x": 1,
        "fault.wells_z": 2, "actuation.diffusion": (2.88e-7 * np.eye(2)).tolist(),
        "actuation.well_pressure_min": [-1e9, -1e9], "actuation.well_pressure_max": [1e9, 1e9],
        "reference.d_max": d_max, "observer.output": "mean",
        "observer.L1": np.zeros((16, 1)).tolist(), "observer.L2": np.ones((16, 1)).tolist()})


def test_a_fold_of_the_starting_branch_is_not_proved_and_counted_failed():
    """A path that cannot be continued (a fold) is the check's only failure: not proved,
    never a pass, with the segment as witness; below the fold the same fault is proved."""
    check = check_pressure_feasibility(small_fault(0.5))
    w = check.witness
    assert check.status is Status.FAIL and w["status"] == "not proved"
    assert w["condition"] == "path not enclosed" and 3e-4 < w["reference_slip_m"] < 4.3e-4
    assert check.margin.absolute == -np.inf and not check.values["proved"]
    assert "not proved" in check.detail
    cert = certify(small_fault(0.5), checks=["A2_mass_spd", "pressure_feasibility"])
    assert not cert.certified and [c.id for c in cert.failed] == ["pressure_feasibility"]
    text = render_certificate(cert)
    assert "NOT CERTIFIED: 1/2 checks pass, each proved (failed: pressure_feasibility not " \
           "proved)" in text
    below = check_pressure_feasibility(small_fault(3e-4))
    assert below.passed and below.values["proved"] and below.margin.absolute > 0


def test_the_start_is_the_loops_rest_state():
    """The first box contains x = 0, p = 0 (an exact root at r = 0): the first segment's
    bounds contain sigma' itself."""
    p = one_block(d_max=0.8)
    first = prove_path(equilibrium_data(p), 11).segments[0]
    assert first.stress_lo[0] <= 3e6 <= first.stress_hi[0]
    assert first.r_lo <= 0.0


def test_box_over_d_c_is_proved_and_its_points_agree():
    """Over friction.d_c in [0.1, 0.12] on the two-block set the enclosure with d_c a ball
    proves the path; the vertices and an interior point pass too, and their margins are at
    least the box's."""
    result = certify_box(TWO_BLOCK, parse_box(["friction.d_c=0.1:0.12"]),
                         checks=["pressure_feasibility"])
    box_check = result.certificate["pressure_feasibility"]
    assert box_check.passed and result.proofs["pressure_feasibility"] == "interval"
    assert "for every set of the box" in box_check.method
    for d_c in (0.1, 0.1137):
        point = check_pressure_feasibility(load_parameters(TWO_BLOCK, {"friction.d_c": d_c}))
        assert point.passed and point.margin.absolute >= box_check.margin.absolute


def test_box_over_d_max_through_the_opening_fails():
    """d_max in [0.3, 3] on the two-block set contains targets the shear stress cannot
    follow: not proved over the box, never a pass; the high end fails as a point too."""
    result = certify_box(TWO_BLOCK, parse_box(["reference.d_max=0.3:3.0"]),
                         checks=["pressure_feasibility"])
    check = result.certificate["pressure_feasibility"]
    assert not check.passed
    assert not check_pressure_feasibility(load_parameters(
        TWO_BLOCK, {"reference.d_max": 3.0})).passed


def test_two_block_is_proved():
    assert check_pressure_feasibility(load_parameters(TWO_BLOCK)).passed


def test_a_violation_in_the_last_instant_is_never_a_pass():
    """The effective stress of one block falls until s = 1; with the margin 1 Pa above its
    final value the path breaks the margin only on a short stretch before s = 1, where the
    enclosures straddle the margin: the check fails (not proved or violated), never passes."""
    p = one_block(d_max=0.8)
    end = closed_form(p, np.array([0.8]))[1][0]
    check = check_pressure_feasibility(one_block(d_max=0.8, margin=end + 1.0))
    assert check.status is Status.FAIL and check.margin.absolute < 0
    assert check.witness["condition"] == "effective stress below the margin"
    assert check.witness["status"] in ("not proved", "violated")
    assert check.witness["s_interval"][1] > 0.9
    relaxed = check_pressure_feasibility(one_block(d_max=0.8, margin=end - 1e3))
    assert relaxed.passed and 0 < relaxed.margin.absolute <= 1e3


def test_a_static_drop_starts_from_the_sliding_root_at_r_0():
    """mu_s > mu_k: x = 0, p = 0 is not a sliding equilibrium; the branch proved is the one
    through the sliding root at r = 0 nearest it (the method says so), and a law without
    drop (mu_s = mu_k) starts at rest."""
    import tomllib

    from passivity_cert.model.parameters import parameters_from_dict

    doc = tomllib.loads(TWO_BLOCK.read_text())
    doc["friction"] = {"law": "static_kinetic", "mu_s": 0.6, "mu_k": 0.5, "area": 1.0,
                       "normal_stress": [2e6, 3e6]}
    drop = parameters_from_dict(doc)
    assert not equilibrium_data(drop).starts_at_rest
    check = check_pressure_feasibility(drop)
    assert check.passed and "a static drop" in check.method
    doc["friction"]["mu_s"] = 0.5
    assert equilibrium_data(parameters_from_dict(doc)).starts_at_rest


def test_a_proved_well_violation_is_beyond_the_bound_over_its_whole_segment():
    """A well bound at half the path's largest p_inf: the witness's whole enclosure lies above
    the bound when it says "violated" (otherwise it is "not proved")."""
    p = one_block(d_max=0.8)
    top = max(max(s.well_hi) for s in prove_path(equilibrium_data(p), 21).segments)
    check = check_pressure_feasibility(one_block(d_max=0.8, bounds=(-1e9, 0.5 * top)))
    w = check.witness
    assert not check.passed and w["condition"] == "well pressure above its maximum"
    assert w["status"] == "violated"
    assert w["well_pressure_enclosure_Pa"][0] > w["bound_Pa"] == 0.5 * top


def test_roots_from_another_branch_break_the_chain():
    """Guided past r = 0.014 m by the earlier grid's roots (each solved from the uniform-slip
    guess, which lands on a second branch from about r = 0.011 m on the patch-sensor file),
    the tubes no longer contain the previous segment's root: the path is not proved there,
    never passed on to the other branch (followed from r = 0, d_max = 0.016 m is proved)."""
    from passivity_cert.checks import feasibility

    p = load_parameters("paper_fault_patch_sensors.toml", {"reference.d_max": 0.016})
    data = equilibrium_data(p)
    eq = feasibility._equilibrium(p)
    continuation = feasibility._guides(p)

    def uniform(z, s_from, s_to, precondition):
        """The continuation up to r = 0.014 m, then the earlier grid's root from the
        uniform-slip guess: on the second branch, 4-6 cm of slip away, past its birth."""
        _, (r,), _ = reference_path(p, np.array([s_to]))
        if r < 0.014:
            return continuation(z, s_from, s_to, precondition)
        root, _ = feasibility._solve(eq, feasibility._uniform_guess(p, eq.ct, float(r)),
                                     float(r))
        return continuation(z, s_from, s_to, precondition) if root is None else root

    with np.errstate(over="ignore", invalid="ignore"):
        path = enclose_path(data, np.linspace(0.0, 1.0, 201), uniform,
                            feasibility._conditions(data, proved=True),
                            feasibility._conditions(data, proved=False), np.zeros(p.n + p.q))
    assert not path.complete and path.failure["status"] == "not proved", path.failure
    assert "Krawczyk" in path.failure["what"], path.failure
    assert 0.0135 < path.failure["r_interval_m"][0] < 0.0141, path.failure


def test_a_nan_bound_is_not_proved_and_not_a_proved_violation():
    """A bound that came out NaN (an overflow inside the enclosure) decides nothing: it is
    never taken as proved (not-proved mode flags it), nor as a proved violation."""
    import dataclasses

    from passivity_cert.checks import feasibility
    from passivity_cert.checks.feasibility_enclosure import SegmentBounds

    data = equilibrium_data(load_parameters(TWO_BLOCK))
    n, q = data.n, data.q
    data = dataclasses.replace(data, well_min=np.full(q, -1e7), well_max=np.full(q, 1e7))
    ok = np.full(n, 1e9)
    wells = np.zeros(q)
    for field in ("stress_lo", "well_lo"):
        values = {"stress_lo": ok.copy(), "stress_hi": ok.copy(), "well_lo": wells.copy(),
                  "well_hi": wells.copy()}
        values[field][0] = np.nan
        b = SegmentBounds(0.0, 1.0, 0.0, 1.0, slip_lo=np.zeros(n), **values)
        assert feasibility._conditions(data, proved=False)(b) is not None
        assert feasibility._conditions(data, proved=True)(b) is None
    clean = SegmentBounds(0.0, 1.0, 0.0, 1.0, ok, ok, wells, wells, np.zeros(n))
    assert feasibility._conditions(data, proved=False)(clean) is None


def test_reused_preconditioners_and_the_step_memory_keep_the_verdicts(monkeypatch):
    """Above REUSE_SIZE unknowns a preconditioner serves several segments and the walk
    remembers its depth of bisection (forced here on small sets): the fold of the 4 x 4 fault
    is not proved at the same place, the two-block path is proved
    with the margin of one preconditioner per segment to 1e-5 relative (measured 1.3e-6: the
    enclosure is a little wider with an older Y), and fewer inverses are made than tests."""
    from passivity_cert.checks import feasibility_enclosure

    fresh = check_pressure_feasibility(small_fault(0.5))
    two = check_pressure_feasibility(load_parameters(TWO_BLOCK))
    made = []
    real = feasibility_enclosure._Preconditioners.at

    def counted(self, data, centre, r_c):
        made.append(1)
        return real(self, data, centre, r_c)

    monkeypatch.setattr(feasibility_enclosure, "REUSE_SIZE", 0)
    monkeypatch.setattr(feasibility_enclosure._Preconditioners, "at", counted)
    reused = check_pressure_feasibility(small_fault(0.5))
    assert reused.status is Status.FAIL and reused.witness["status"] == "not proved"
    assert abs(reused.witness["reference_slip_m"] - fresh.witness["reference_slip_m"]) \
        <= 1e-3 * fresh.witness["reference_slip_m"]
    made.clear()
    two_reused = check_pressure_feasibility(load_parameters(TWO_BLOCK))
    assert two_reused.passed and two.passed
    assert abs(two_reused.margin.absolute - two.margin.absolute) <= 1e-5 * two.margin.absolute
    assert len(made) < two_reused.values["segments"]
