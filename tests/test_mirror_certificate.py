"""The n = 10,000 code paths at small n: the mirror build of the parameter set
(``model.mirror``), the mirror-split positive-definiteness tests (``verify.mirror``) and the
certificate through them agree with today's dense path at 10 x 10 and 12 x 12."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from passivity_cert.certify import certify
from passivity_cert.checks import observer, sliding_observer
from passivity_cert.model import fault, kernel, operator_base, operators
from passivity_cert.model.mirror import (
    assemble_mirrored,
    grid_mirror,
    mirror_blocks,
    mirror_partner,
    mirrored_stiffness_matrices,
)
from passivity_cert.results import Status
from passivity_cert.verify.mirror import MirrorSplit, mirrored_verifications, symmetric_eigh
from passivity_cert.verify.rigorous import verify_positive_definite

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from fault_cases import fault_parameters

certify_module = sys.modules["passivity_cert.certify"]

MATRICES = ("mass", "stiffness", "viscosity", "nominal_mass", "nominal_stiffness",
            "nominal_viscosity")


def _spec_models(spec: fault.FaultSpec) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return ((spec.shear_modulus, spec.density, spec.slab_length, spec.damping_ratio),
            (spec.nominal_shear_modulus * spec.shear_modulus, spec.nominal_density * spec.density,
             spec.nominal_length * spec.slab_length, spec.nominal_damping * spec.damping_ratio))


@pytest.mark.parametrize("nx, nz", [(10, 10), (12, 12), (8, 5)])
def test_mirror_build_equals_the_dense_model(nx, nz):
    spec = fault.FaultSpec(nx=nx, nz=nz, kernel="cutde")
    dense = fault.generate_fault(spec)
    blocks = operators.toeplitz_blocks(nx, nz, spec.length, spec.depth, poisson=spec.poisson)
    assert np.array_equal(assemble_mirrored(*mirror_blocks(blocks), nx),
                          kernel.interaction_matrix(nx, nz, spec.length, spec.depth,
                                                    poisson=spec.poisson))
    plant, nominal = _spec_models(spec)
    built = mirrored_stiffness_matrices(blocks, dense.normal_stress, plant=plant,
                                        nominal=nominal)
    assert built.rescale_factor == pytest.approx(dense.rescale_factor, rel=1e-13)
    _, partner = grid_mirror(nx, nz)
    for name in MATRICES:
        a, b = getattr(dense, name), getattr(built, name)
        assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a)), name
        assert np.array_equal(b, b.T) and np.array_equal(b[np.ix_(partner, partner)], b), name
        assert not b.flags.writeable and b.base is None     # nothing can change it (memory)


def test_mirror_build_is_the_parameter_set_above_the_dense_limit(monkeypatch):
    dense = fault_parameters(10, 10)
    monkeypatch.setattr(fault, "MAX_ELEMENTS", 50)          # 10 x 10 is "large" here
    monkeypatch.setattr(certify_module, "FEASIBILITY_LIMIT", 50)
    mirrored = fault_parameters(10, 10, "fft")
    assert "matrices from the mirror halves" in mirrored.operator_choice.statement
    assert mirrored.operator == "fft"
    for name in MATRICES:
        a, b = getattr(dense, name), getattr(mirrored, name)
        assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a)), name
    # the parameter set holds the generated arrays themselves (no n x n copy)
    assert mirrored.stiffness is mirrored.raw["plant"]["stiffness"]
    assert np.array_equal(mirror_partner(mirrored.element_x, mirrored.element_z),
                          grid_mirror(10, 10)[1])
    cert = certify(mirrored, checks=["A3_stiffness_pd", "pressure_feasibility"])
    assert "mirror splitting" in cert.checks[0].method
    # above the dense limit pressure_feasibility runs on the mirror halves: the paper's
    # design is not proved (a symmetry-breaking bifurcation near r = 5 mm), with its witness
    assert "symmetric half of the along-strike mirror" in cert.checks[1].method
    assert cert.checks[1].witness["status"] == "not proved"
    assert not cert.certified
    # a set without the symmetry: not available above the limit, and why
    sigma = np.array(np.broadcast_to(mirrored.normal_stress, (mirrored.n,)))
    sigma[0] *= 1.0 + 1e-12
    from dataclasses import replace
    lopsided = certify(replace(mirrored, normal_stress=sigma), checks=["pressure_feasibility"])
    detail = lopsided.checks[0].detail
    assert detail.startswith("not available at n = 100: ") and "differ between mirror" in detail


def test_mirror_build_refused_when_memory_is_short(monkeypatch):
    monkeypatch.setattr(fault, "MAX_ELEMENTS", 50)
    for module in (operators, operator_base):    # the FFT operator fits, the 8 n x n do not
        monkeypatch.setattr(module, "available_memory", lambda *a, **k: 5 * 10**5)
    section = {"nx": 12, "nz": 12, "kernel": "cutde", "operator": "fft"}
    with pytest.raises(fault.ParameterError, match="mirror build") as info:
        fault.FaultSpec.from_mapping(section)
    assert info.value.key == "fault.nx"


def _plain_and_split(A, partner, **kw):
    plain = verify_positive_definite(A, **kw)
    with mirrored_verifications(partner):
        split = verify_positive_definite(A, **kw)
    return plain, split


@pytest.mark.parametrize("size", [10, 12])
def test_split_tests_agree_with_the_whole_matrix(size):
    params = fault_parameters(size, size)
    partner = mirror_partner(params.element_x, params.element_z)
    weak = params.stiffness - np.diag(params.normal_stress * 1.0)        # indefinite
    for A in (params.mass, params.stiffness, params.viscosity, weak):
        plain, split = _plain_and_split(A, partner)
        assert split.status == plain.status
        assert "mirror splitting" in split.method
        if plain.passed:
            assert split.lower_bound == pytest.approx(plain.lower_bound, rel=1e-9)
        else:
            assert split.witness["disproved"] and plain.witness["disproved"]
            assert split.eigenvalue_estimate == pytest.approx(plain.eigenvalue_estimate,
                                                              rel=1e-9)


def _two_block(a, b):
    """[[a, b], [b, a]] in the order R, PR of a partner i <-> i + k."""
    return np.block([[a, b], [b, a]])


def test_split_fails_an_indefinite_antisymmetric_half():
    k = 6
    A = _two_block(np.eye(k) * 1.0, np.eye(k) * 2.0)      # halves 3 I (sym) and -I (anti)
    partner = np.r_[np.arange(k, 2 * k), np.arange(k)]
    plain, split = _plain_and_split(A, partner)
    assert not plain.passed and not split.passed
    assert split.reason.startswith("antisymmetric half")
    x = split.witness["eigenvector"]
    assert split.witness["disproved"] and np.allclose(x[:k], -x[k:])


def test_split_counts_the_radius_and_the_asymmetry():
    k = 5
    A = _two_block(np.eye(k) * 1.0, np.eye(k) * 0.5)      # lambda_min = 0.5
    partner = np.r_[np.arange(k, 2 * k), np.arange(k)]
    radius = np.full(A.shape, 0.06)                       # ||R||_2 = 0.6 > 0.5
    plain, split = _plain_and_split(A, partner, radius=radius)
    assert not plain.passed and not split.passed
    small = np.full(A.shape, 0.01)
    plain, split = _plain_and_split(A, partner, radius=small)
    assert plain.passed and split.passed and split.lower_bound <= 0.5 - 0.1
    skewed = A.copy()
    skewed[0, 0] += 0.3                                   # not P-commuting: the average
    skewed[k, k] -= 0.3                                   # has 0.5, the deviation 0.3
    plain, split = _plain_and_split(skewed, partner)
    assert plain.passed and split.passed and "deviation" in split.method
    assert split.lower_bound <= plain.lower_bound
    skewed[0, 0] += 0.6                                   # deviation 0.6 > 0.5
    skewed[k, k] -= 0.6
    _, split = _plain_and_split(skewed, partner)
    assert not split.passed                               # not proved (true lambda_min < 0)


def test_symmetric_eigh_lifts_the_halves():
    params = fault_parameters(10, 10)
    S = params.stiffness - np.diag(params.normal_stress * 1.0)
    nu, phi = symmetric_eigh(S, params.mass)
    with mirrored_verifications(mirror_partner(params.element_x, params.element_z)):
        nu2, phi2 = symmetric_eigh(S, params.mass)
    assert nu.size == nu2.size > 0
    assert np.allclose(nu, nu2, rtol=1e-10)
    overlap = np.abs(phi.T @ params.mass @ phi2)
    assert np.allclose(overlap, np.eye(nu.size), atol=1e-8)


@pytest.mark.parametrize("m", [9.075e6, 0.37])
def test_symmetric_eigh_of_a_scalar_mass_is_the_generalised_problem(m):
    """M = m I: the standard problem of S scaled (nu = lambda / m, M-normalised), the pairs of
    the generalised eigh below the same value; any other mass is eigh's own answer."""
    rng = np.random.default_rng(4)
    X = rng.standard_normal((60, 60))
    S = (X + X.T) * 1e6
    lam = np.linalg.eigvalsh(S)
    upper = 0.5 * (lam[7] + lam[8]) / m                   # 8 eigenvalues below, in nu
    mass = m * np.eye(60)
    nu, phi = symmetric_eigh(S, mass, upper=upper)
    ref_nu, ref_phi = scipy.linalg.eigh(S, mass, subset_by_value=(-np.inf, upper))
    assert nu.size == ref_nu.size == 8
    np.testing.assert_allclose(nu, ref_nu, rtol=1e-12)
    np.testing.assert_allclose(phi.T @ mass @ phi, np.eye(8), atol=1e-12)
    np.testing.assert_allclose(np.abs(phi.T @ mass @ ref_phi), np.eye(8), atol=1e-9)
    diagonal = np.diag(np.linspace(m, 2 * m, 60))
    nu, phi = symmetric_eigh(S, diagonal, upper=upper)
    ref_nu, ref_phi = scipy.linalg.eigh(S, diagonal, subset_by_value=(-np.inf, upper))
    assert np.array_equal(nu, ref_nu) and np.array_equal(phi, ref_phi)


def test_mirror_split_refuses_a_permutation_that_is_not_a_mirror():
    with pytest.raises(ValueError, match="involution"):
        MirrorSplit.from_partner([1, 2, 0])
    with pytest.raises(ValueError, match="involution"):
        MirrorSplit.from_partner([0, 1])


@pytest.mark.parametrize("size", [10, 12])
def test_certificate_through_the_halves_agrees(size, monkeypatch):
    """The large-n routes (energy, passive injection) forced at small n, whole matrices
    against the mirror halves: the same verdicts, the same margins to rounding."""
    monkeypatch.setattr(observer, "DENSE_SPECTRUM_LIMIT", 0)
    monkeypatch.setattr(sliding_observer, "DENSE_SPECTRUM_LIMIT", 0)
    params = fault_parameters(size, size)
    whole = certify(params, mirror=False)
    halves = certify(params, mirror=True)
    assert whole.certified == halves.certified
    routed = 0
    for a, b in zip(whole.checks, halves.checks, strict=True):
        assert a.status == b.status, a.id
        if math.isfinite(a.margin.absolute):
            assert b.margin.absolute == pytest.approx(a.margin.absolute, rel=1e-7, abs=1e-9)
        routed += "mirror splitting" in b.method
    assert routed >= 3
    energy = {c.id: c for c in halves.checks}
    assert "error energy" in energy["observer_hurwitz"].method
    assert energy["observer_hurwitz"].passed


def test_dense_observer_routes_not_available_above_their_limit(monkeypatch):
    monkeypatch.setattr(observer, "DENSE_SPECTRUM_LIMIT", 0)
    monkeypatch.setattr(sliding_observer, "DENSE_SPECTRUM_LIMIT", 0)
    monkeypatch.setattr(observer, "DENSE_DECAY_LIMIT", 10)
    monkeypatch.setattr(sliding_observer, "DENSE_DECAY_LIMIT", 10)
    params = fault_parameters(6, 6)
    rng = np.random.default_rng(0)
    from dataclasses import replace
    gains = replace(params, L1=rng.standard_normal((params.n, 1)))   # L1 != 0: no energy
    for check in (observer.check_observer_hurwitz(gains),
                  sliding_observer.check_observer_sliding_hurwitz(gains)):
        assert not check.passed
        assert check.detail.startswith("not available at n = 36: ")


@pytest.mark.parametrize("block", ["rr", "rp", "pr", "pp", "none"])
def test_averaged_sees_a_change_in_any_block_of_any_row_block(block, monkeypatch):
    """The P-commuting test compares the partners' rows in blocks (of 2 here): a change of
    one entry in any of the four blocks, in the last row block, is a deviation > 0; none
    gives A's own blocks."""
    from passivity_cert.verify import mirror

    monkeypatch.setattr(mirror, "_ROWS", 2)
    k = 5
    rng = np.random.default_rng(4)
    a, b = rng.standard_normal((k, k)), rng.standard_normal((k, k))
    A = _two_block(a, b)
    partner = np.r_[np.arange(k, 2 * k), np.arange(k)]
    split = MirrorSplit.from_partner(partner)
    rows, cols = {"rr": (0, 0), "rp": (0, k), "pr": (k, 0), "pp": (k, k), "none": (0, 0)}[block]
    if block != "none":
        A[rows + k - 1, cols + 1] += 1e-9
    rr, rp, deviation = split.averaged(A)
    assert (deviation > 0) == (block != "none")
    if block == "none":
        assert np.array_equal(rr, a) and np.array_equal(rp, b)


def test_split_answers_both_refinements_and_one_test_for_equal_halves(monkeypatch):
    """The halves of a block-diagonal mirror matrix (X_rp = 0) are one matrix, tested once;
    the unrefined answer is the split's own with refine=False."""
    from dataclasses import astuple

    from passivity_cert.verify import mirror

    calls = []
    plain = mirror.verification_answers
    monkeypatch.setattr(mirror, "verification_answers",
                        lambda *a, **k: calls.append(1) or plain(*a, **k))
    k = 6
    rng = np.random.default_rng(5)
    g = rng.standard_normal((k, k))
    A = _two_block(g @ g.T + np.eye(k), np.zeros((k, k)))
    split = MirrorSplit.from_partner(np.r_[np.arange(k, 2 * k), np.arange(k)])
    both = split.verify(A)
    assert len(calls) == 1 and set(both) == {False, True}
    assert repr(astuple(both[False])) == repr(astuple(split.verify(A, refine=False)[False]))
    assert both[True].lower_bound > both[False].lower_bound == 0.0


def _same(a, b) -> bool:
    """Bit for bit: floats (nan equal to nan, signed zeros told apart), arrays, containers."""
    if isinstance(a, dict):
        return (isinstance(b, dict) and a.keys() == b.keys()
                and all(_same(a[k], b[k]) for k in a if k != "time_s"))
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.shape == b.shape
                and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
                and np.array_equal(np.signbit(a), np.signbit(b)))
    if isinstance(a, float):
        if not isinstance(b, float):
            return False
        return (a == b and math.copysign(1, a) == math.copysign(1, b)) or (
            math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def test_the_memory_changes_no_field_of_the_certificate(monkeypatch):
    """The large-n routes at 20 x 20 through the halves (K0^or = K^or here: the observer's
    unrefined K0^or test is A3's), with and without the memory of shared_verifications
    (repeated and unrefined questions, the shared damping test): every check's status,
    margin, method, detail, values and witness bit for bit."""
    import contextlib

    monkeypatch.setattr(observer, "DENSE_SPECTRUM_LIMIT", 0)
    monkeypatch.setattr(sliding_observer, "DENSE_SPECTRUM_LIMIT", 0)
    params = fault_parameters(20, 20)
    assert np.array_equal(params.stiffness, params.nominal_stiffness)
    ids = [c for c in certify_module.CHECK_IDS if c != "pressure_feasibility"]
    shared = certify(params, checks=ids, mirror=True)
    monkeypatch.setattr(certify_module, "shared_verifications", contextlib.nullcontext)
    alone = certify(params, checks=ids, mirror=True)
    assert [c.status for c in shared.checks].count(Status.FAIL) == 2
    for a, b in zip(shared.checks, alone.checks, strict=True):
        for name in ("status", "margin", "method", "detail", "values", "witness"):
            x, y = getattr(a, name), getattr(b, name)
            if name == "margin":
                x, y = (x.absolute, x.relative, x.units), (y.absolute, y.relative, y.units)
            assert _same(x, y), (a.id, name)


@pytest.mark.parametrize("nx, nz", [(6, 5), (2, 3), (10, 10)])
def test_grid_blocks_are_the_gathered_blocks(nx, nz):
    """On a grid mirror the blocks are strided slices: the same arrays as the gathers, the
    same verdict on P-commuting (any block of any grid row changed) and the same average."""
    import dataclasses

    _, partner = grid_mirror(nx, nz)
    split = MirrorSplit.from_partner(partner)
    assert split.grid == (nz, nx)
    gathered = dataclasses.replace(split, grid=None)
    rng = np.random.default_rng(nx * nz)
    n = nx * nz
    A = rng.standard_normal((n, n))
    A = 0.5 * (A + A[np.ix_(partner, partner)])            # P-commuting
    cases = [A] + [A.copy() for _ in range(4)]
    r, p = split.representatives, split.partners
    for case, (rows, cols) in zip(cases[1:], [(r, r), (r, p), (p, r), (p, p)], strict=True):
        case[rows[-1], cols[1 % cols.size]] += 1e-9
    for case in cases:
        a, b = split.averaged(case), gathered.averaged(case)
        assert a[2] == b[2] and (a[2] == 0) == (case is A)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert MirrorSplit.from_partner(np.r_[np.arange(3, 6), np.arange(3)]).grid is None


@pytest.mark.parametrize("anti_low", [False, True])
def test_a_dominated_antisymmetric_half_is_not_tested(anti_low, monkeypatch):
    """Both halves indefinite: with the antisymmetric half's lambda_min far above the
    symmetric half's estimate it is not tested, and the answer is field for field the one
    that tests it; with it below, it is tested and its estimate is the answer's."""
    from dataclasses import astuple

    from passivity_cert.verify import mirror

    k = 8
    rng = np.random.default_rng(6)
    q, _ = np.linalg.qr(rng.standard_normal((k, k)))
    sym = q @ np.diag([-5.0, 1.0, 2, 3, 4, 5, 6, 7]) @ q.T
    anti = q @ np.diag([-1.0 if not anti_low else -9.0, 1, 2, 3, 4, 5, 6, 7]) @ q.T
    sym, anti = (np.triu(x) + np.triu(x, 1).T for x in (sym, anti))
    A = _two_block(0.5 * (sym + anti), 0.5 * (sym - anti))
    split = MirrorSplit.from_partner(np.r_[np.arange(k, 2 * k), np.arange(k)])
    calls = []
    plain = mirror.verification_answers
    monkeypatch.setattr(mirror, "verification_answers",
                        lambda *a, **kw: calls.append(1) or plain(*a, **kw))
    skipped = split.verify(A)
    assert len(calls) == (2 if anti_low else 1)
    monkeypatch.setattr(mirror, "proved_above", lambda *a: False)
    tested = split.verify(A)
    assert set(skipped) == set(tested) == {False, True}
    for flag in (False, True):
        assert repr(astuple(skipped[flag])) == repr(astuple(tested[flag]))
    assert skipped[True].eigenvalue_estimate == pytest.approx(-9.0 if anti_low else -5.0)
    assert skipped[True].reason.startswith("symmetric half")
