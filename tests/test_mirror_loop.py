"""The along-strike mirror folding of the closed loop (``sim.mirror_loop``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experiments.perturbations import asymmetric_parameters
from passivity_cert.model.parameters import load_parameters
from sim.closed_loop import IntegralAction
from sim.controllers import build_closed_loop
from sim.mirror_loop import (
    MIRROR_MIN_N,
    expand_loop_result,
    expand_stop,
    loop_reduction,
    mirrored_closed_loop,
)
from sim.timestepping import integrate

DAY = 86400.0
ATOL = {"slip": 1e-4, "displacement": 1e-4, "velocity": 1e-6, "controller": 1e-4}


@pytest.fixture(scope="module")
def paper():
    """The embedded paper set (10 x 10, four wells in two mirror pairs, one averaged sensor)."""
    return load_parameters(None)


@pytest.fixture(scope="module")
def coupled(paper):
    """The paper set with every well also acting on its partner's elements (C_p + C_p P_w / 10)
    and diffusing into the partner well (C_h + C_h P_w / 10): mirror symmetric, with the fold's
    partner terms nonzero (the paper's C_p and C_h have none)."""
    wp = loop_reduction(paper).well_partner
    relation = np.asarray(paper.relation_matrix, dtype=float)
    diffusion = np.asarray(paper.diffusion, dtype=float)
    return dataclasses.replace(paper, relation_matrix=relation + 0.1 * relation[:, wp],
                               diffusion=diffusion + 0.1 * diffusion[:, wp], raw={})


@pytest.fixture(scope="module")
def reduction(coupled):
    return loop_reduction(coupled)


def _symmetric(rng, partner, shape=()):
    """A random vector (or columns) x with x = P x."""
    x = rng.standard_normal((partner.size, *shape))
    return 0.5 * (x + x[partner])


def test_paper_loop_is_folded(paper, reduction):
    assert loop_reduction(paper).status == "reduced"
    assert reduction.status == "reduced" and reduction.margin > 0
    assert reduction.representatives.size == 50 and reduction.wells.size == 2
    np.testing.assert_array_equal(reduction.well_partner[reduction.well_partner],
                                  np.arange(paper.q))
    folded = reduction.params
    assert folded.n == 50 and folded.q == 2 and folded.m == paper.m
    np.testing.assert_array_equal(folded.stiffness, folded.stiffness.T)


def test_folded_matrices_act_as_the_full_ones_on_symmetric_vectors(coupled, reduction):
    """X_R x_R = (X x)_R for every matrix of the set and x = P x (the fold's definition)."""
    paper = coupled
    rng = np.random.default_rng(0)
    rep, wells = reduction.representatives, reduction.wells
    folded = reduction.params
    u = _symmetric(rng, reduction.partner)
    p = _symmetric(rng, reduction.well_partner)
    y = rng.standard_normal(paper.m)     # the outputs are mirror invariant
    for key in ("mass", "stiffness", "viscosity", "nominal_mass", "nominal_stiffness",
                "nominal_viscosity"):
        np.testing.assert_allclose(getattr(folded, key) @ u[rep],
                                   (getattr(paper, key) @ u)[rep], rtol=1e-12, atol=0)
    np.testing.assert_allclose(folded.relation_matrix @ p[wells],
                               (paper.relation_matrix @ p)[rep], rtol=1e-12)
    np.testing.assert_allclose(folded.diffusion @ p[wells], (paper.diffusion @ p)[wells],
                               rtol=1e-12)
    np.testing.assert_allclose(folded.output @ u[rep], paper.output @ u, rtol=1e-12)
    for key in ("L1", "L2"):
        np.testing.assert_allclose(getattr(folded, key) @ y, (getattr(paper, key) @ y)[rep],
                                   rtol=1e-12)
    # the integral action's C_t = (C_p^T C_p)^-1 C_p^T of eq. (Ct): transposes and inverse fold
    full_ct = IntegralAction.from_relation_matrix(paper.relation_matrix).output_matrix
    folded_ct = IntegralAction.from_relation_matrix(folded.relation_matrix).output_matrix
    np.testing.assert_allclose(folded_ct @ u[rep], (full_ct @ u)[wells], rtol=1e-10)
    np.testing.assert_allclose(folded.element_reference, paper.element_reference[rep])


def _run(params, days, pressure_scale=None):
    loop = build_closed_loop(params, "actuated", observer=True, pressure_scale=pressure_scale)
    res = integrate(loop.plant, (0.0, days * DAY), loop.initial_state,
                    controller=loop.controller, rtol=1e-3, atol=dict(ATOL), h0=1.0, h_max=2e4)
    return res, loop


def test_folded_loop_is_the_full_loop(coupled, reduction):
    """30 days of the observer-fed loop of Theorem 3: the same steps, the mean slip to 1e-9 m
    (measured 2.6e-12 m), the pressures to the joint Newton's resolution: each run's end
    pressure has a residual within ``newton_tol`` max sigma' = 4.3 Pa, so two runs differ by
    up to twice that times the residual's conditioning (4 x admitted; measured 4.9 Pa early
    on, under 0.1 Pa of 2.3e5 Pa at the end), every controller state block expanded where the
    full run has it."""
    paper = coupled
    full, full_loop = _run(paper, 30.0)
    res, loop = _run(reduction.params, 30.0, reduction.pressure_scale)
    folded = expand_loop_result(res, reduction, loop.controller)
    # the same error control: the pressure's atol from the full K's diagonal
    assert (set(np.unique(loop.controller.state_scale))
            == set(np.unique(full_loop.controller.state_scale)))
    assert folded.slip.shape == full.slip.shape
    assert folded.counters["steps"] == full.counters["steps"]
    np.testing.assert_array_equal(folded.t, full.t)
    np.testing.assert_allclose(folded.slip[-1].mean(), full.slip[-1].mean(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(folded.slip, full.slip, rtol=0, atol=1e-8)
    newton = 4e-7 * float(np.max(paper.normal_stress))
    np.testing.assert_allclose(folded.pressure, full.pressure, rtol=0, atol=newton)
    np.testing.assert_allclose(folded.pressure[-1], full.pressure[-1], rtol=0, atol=0.1)
    n, q = paper.n, paper.q
    z_full, z_folded = full.controller_state, folded.controller_state
    np.testing.assert_allclose(z_folded[:, :3 * n], z_full[:, :3 * n], rtol=0, atol=1e-8)
    np.testing.assert_allclose(z_folded[:, 3 * n + q:3 * n + 2 * q],
                               z_full[:, 3 * n + q:3 * n + 2 * q], rtol=0, atol=newton)
    np.testing.assert_array_equal(z_folded[:, 3 * n + 2 * q:], z_full[:, 3 * n + 2 * q:])
    assert set(folded.energy) == set(full.energy)
    for key in folded.energy:
        np.testing.assert_allclose(folded.energy[key][-1], full.energy[key][-1], rtol=1e-6)


def test_stop_sees_the_full_loop(coupled, reduction):
    """``expand_stop`` hands the full loop's monitor the expanded state (its element index)."""
    loop, _ = mirrored_closed_loop(reduction.params, observer=True)
    seen = []

    def stop(t, slip, u, v, z):
        seen.append((slip.size, z.size))
        return f"element {int(np.argmax(slip))}"

    folded_stop = expand_stop(stop, reduction, loop.controller)
    half = reduction.representatives.size
    slip = np.arange(half, dtype=float)
    z = np.zeros(loop.controller.n_states)
    message = folded_stop(0.0, slip, slip, slip, z)
    assert seen == [(coupled.n, 4 * coupled.n + 2 * coupled.q)]
    biggest = reduction.representatives[half - 1]
    assert message in (f"element {biggest}", f"element {reduction.partner[biggest]}")
    assert expand_stop(None, reduction, loop.controller) is None


def test_asymmetric_loops_are_refused(paper):
    """A perturbed set, an asymmetric initial estimate or a gain off the mirror runs every
    element, and the reduction names the quantity."""
    perturbed = asymmetric_parameters(paper, 0.01, 0)
    refused = loop_reduction(perturbed)
    assert refused.status == "refused" and refused.params is None
    assert "not mirror symmetric" in refused.reason
    assert refused.reason.split()[0] in ("normal_stress", "friction.d_c", "nominal_stiffness",
                                         "stiffness")
    estimate = np.zeros(3 * paper.n)
    estimate[0] = 1e-9
    assert loop_reduction(paper, estimate).reason.startswith("initial_estimate.xhat1 ")
    symmetric = np.concatenate([np.full(paper.n, 1e-9), np.zeros(2 * paper.n)])
    assert loop_reduction(paper, symmetric).status == "reduced"
    L2 = np.array(paper.L2, dtype=float)
    L2[0] *= 2.0
    assert loop_reduction(dataclasses.replace(paper, L2=L2)).reason.startswith("observer.L2 ")
    sensor = np.zeros((1, paper.n))
    sensor[0, 0] = 1.0
    assert loop_reduction(dataclasses.replace(paper, output=sensor)).reason.startswith("output ")


def test_wells_off_the_pairs_are_refused(paper):
    """One well on all elements (on the mirror axis) cannot be folded with its transposes."""
    one = dataclasses.replace(paper, relation_matrix=np.ones((paper.n, 1)),
                              diffusion=np.ones((1, 1)), well_pressure_min=None,
                              well_pressure_max=None)
    assert "mirror axis" in loop_reduction(one).reason
    skew = np.array(paper.relation_matrix, dtype=float)
    skew[:, 0] *= 1.5
    assert "not mirror pairs" in loop_reduction(
        dataclasses.replace(paper, relation_matrix=skew)).reason


def test_small_loops_are_not_folded(paper):
    loop, reduction = mirrored_closed_loop(paper, observer=True)
    assert paper.n < MIRROR_MIN_N
    assert reduction.status == "not used" and loop.plant.n == paper.n
    loop, reduction = mirrored_closed_loop(paper, observer=True, mirror=False)
    assert reduction is None and loop.plant.n == paper.n
