"""Run every check of the paper's conditions on one parameter set: :func:`certify`."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import replace
from functools import partial

import numpy as np

from passivity_cert.checks import (
    feasibility,
    observer,
    passivity_maps,
    sector,
    sliding_observer,
    structural,
)
from passivity_cert.model import fault as _fault
from passivity_cert.model.mirror import mirror_partner
from passivity_cert.model.parameters import ParameterSet
from passivity_cert.plausibility import plausibility_notes
from passivity_cert.results import Certificate, Check, Margin, Status
from passivity_cert.verify.memory import shared_verifications
from passivity_cert.verify.mirror import mirrored_verifications

__all__ = ["CHECK_IDS", "FEASIBILITY_LIMIT", "certify", "safety_net"]


def _guarded(check_id: str, needs: str, run: Callable[[], Check]) -> Callable[[], Check]:
    """The check, with a singular matrix it cannot invert reported as a failure naming the
    input it needs (``needs``), not an exception."""

    def guarded() -> Check:
        try:
            return run()
        except np.linalg.LinAlgError as exc:
            return Check.not_evaluated(check_id, needs, f"a matrix it inverts is singular: "
                                                        f"{exc}",
                                       witness={"singular_input": needs})

    return guarded


def safety_net(check_id: str, run: Callable[[], Check]) -> Check:
    """The check's verdict; an exception it raises (a case its own input checks missed) is a
    failure naming the check and the exception, never a traceback and never a pass."""
    try:
        return run()
    except Exception as exc:                    # reported as the check's failure
        reason = f"{type(exc).__name__}: {exc}"
        return Check(id=check_id, status=Status.FAIL, margin=Margin(-math.inf, -math.inf),
                     method="not evaluated (the check raised an exception)",
                     detail=f"not certified: {check_id} raised {reason}",
                     witness={"exception": type(exc).__name__, "message": str(exc)})


_NOMINAL_MASS = "a nonsingular nominal mass (observer.nominal_mass, default plant.mass)"

FEASIBILITY_LIMIT = _fault.MAX_ELEMENTS
"""Largest n at which ``pressure_feasibility`` runs on the whole Jacobian; above it only a
mirror-symmetric set's, on its halves (``checks.feasibility_mirror``), else not available."""


def _registry(params: ParameterSet) -> dict[str, Callable[[], Check]]:
    """Check id -> thunk, in the fixed order of the certificate (A2, A3, A4, A5, A6, ...)."""
    bounds = sector.friction_bounds(params)
    p = params
    return {
        "A2_mass_spd": partial(structural.check_mass_spd, p),
        "A3_stiffness_symmetric": partial(structural.check_symmetric, "A3_stiffness_symmetric",
                                          p.stiffness, "K^or"),
        "A3_stiffness_pd": partial(structural.check_stiffness_pd, p),
        "A3_viscosity_symmetric": partial(structural.check_symmetric, "A3_viscosity_symmetric",
                                          p.viscosity, "H^or"),
        "A3_viscosity_pd": partial(structural.check_viscosity_pd, p),
        "A3_diffusion_symmetric": partial(structural.check_symmetric, "A3_diffusion_symmetric",
                                          p.diffusion, "C_h"),
        "A3_diffusion_pd": partial(structural.check_diffusion_pd, p),
        "A4_mu_min": partial(sector.check_mu_min, p, bounds),
        "A5_sector": partial(sector.check_sector, p, bounds),
        "A6_relation_matrix": partial(structural.check_relation_matrix, p),
        "Ct_left_inverse": partial(structural.check_ct_left_inverse, p),
        "cond1_lambda_delta": partial(sector.check_cond1_lambda_delta, p, bounds),
        "cond1_lambda_v": partial(sector.check_cond1_lambda_v, p, bounds),
        "theorem2_lambda_xi": partial(passivity_maps.check_integral_gain, p),
        "lemma1_passivity_map": partial(passivity_maps.check_lemma1_passivity_map, p, bounds),
        "observer_hurwitz": _guarded("observer_hurwitz", _NOMINAL_MASS,
                                     partial(observer.check_observer_hurwitz, p)),
        "observer_sliding_detectable": _guarded(
            "observer_sliding_detectable", _NOMINAL_MASS,
            partial(sliding_observer.check_observer_sliding_detectable, p)),
        "observer_sliding_hurwitz": _guarded(
            "observer_sliding_hurwitz", _NOMINAL_MASS,
            partial(sliding_observer.check_observer_sliding_hurwitz, p)),
        "observer_friction_well_posed": _guarded(
            "observer_friction_well_posed", _NOMINAL_MASS,
            partial(sliding_observer.check_observer_friction_well_posed, p)),
        "pressure_feasibility": _guarded(
            "pressure_feasibility", "a nonsingular diffusion matrix (actuation.diffusion) and "
            "relation matrix Gram C_p^T C_p (A6)",
            partial(feasibility.check_pressure_feasibility, p,
                    dense_limit=FEASIBILITY_LIMIT)),
    }


_OBSERVER_CHECKS = ("observer_hurwitz", "observer_sliding_detectable", "observer_sliding_hurwitz",
                    "observer_friction_well_posed")


def _prerequisites(params: ParameterSet, registry: dict[str, Callable[[], Check]]
                   ) -> dict[str, tuple[str, str, str, Callable[[], Check]]]:
    """The dependency rule: check id -> (what it needs, the id of the check deciding it, why
    it does not hold when that check fails, that check).

    A check whose prerequisite fails is not evaluated (its numbers would be meaningless or a
    solver's error): K = M^-1 K^or and H = M^-1 H^or need M > 0 (A2); the observer's error
    matrices are formed with M_0^-1, so the observer checks need M_0 > 0, which is A2 when the
    nominal mass is the plant's and otherwise the same test on ``observer.nominal_mass``.
    """
    mass = ("M > 0", "A2_mass_spd", "A2_mass_spd failed", registry["A2_mass_spd"])
    if params.nominal_mass is params.mass or np.array_equal(params.nominal_mass, params.mass):
        nominal = ("M_0 = M > 0", *mass[1:])
    else:
        nominal = ("M_0 > 0", "nominal_mass_spd", "observer.nominal_mass is not proved "
                   "positive definite (the test of A2_mass_spd)",
                   partial(structural.check_mass_spd, replace(params, mass=params.nominal_mass)))
    return {"A3_stiffness_pd": mass, "A3_viscosity_pd": mass,
            **dict.fromkeys(_OBSERVER_CHECKS, nominal)}


CHECK_IDS: tuple[str, ...] = (
    "A2_mass_spd", "A3_stiffness_symmetric", "A3_stiffness_pd", "A3_viscosity_symmetric",
    "A3_viscosity_pd", "A3_diffusion_symmetric", "A3_diffusion_pd", "A4_mu_min", "A5_sector",
    "A6_relation_matrix", "Ct_left_inverse", "cond1_lambda_delta", "cond1_lambda_v",
    "theorem2_lambda_xi", "lemma1_passivity_map", "observer_hurwitz", "observer_sliding_detectable",
    "observer_sliding_hurwitz", "observer_friction_well_posed", "pressure_feasibility",
)


def _mirror_context(params: ParameterSet, mirror: bool | None) -> AbstractContextManager:
    """The mirror splitting of every positive-definiteness question (``verify.mirror``) when
    ``mirror`` is True, or None and the set is larger than the dense build
    (``fault.MAX_ELEMENTS``);
    only for a fault with an along-strike mirror (element centres given, even nx)."""
    partner = mirror_partner(params.element_x, params.element_z)
    use = params.n > _fault.MAX_ELEMENTS if mirror is None else mirror
    if not use or partner is None:
        return nullcontext()
    return mirrored_verifications(partner)


def certify(params: ParameterSet, *, checks: str | Iterable[str] | None = None,
            mirror: bool | None = None) -> Certificate:
    """Check a parameter set against every condition of the paper.

    Parameters
    ----------
    params : ParameterSet
        The validated parameter set.
    checks : str, iterable of str, or None
        Check id(s) to run (always in the fixed order of ``CHECK_IDS``); None runs all.
    mirror : bool or None
        Answer every positive-definiteness question on the symmetric and antisymmetric halves
        of the fault's along-strike mirror (:mod:`passivity_cert.verify.mirror`: exact, 1/4
        of the flops); None: above ``fault.MAX_ELEMENTS`` elements.  Without a mirror
        (no element centres, odd nx) the questions are asked on the whole matrices.

    Returns
    -------
    Certificate
        One :class:`~passivity_cert.results.Check` per id; ``timing_s`` maps each id (and
        ``"total"``) to its wall time in seconds; ``operator`` states how K_s was built
        (``params.operator_choice``).  ``certified`` only when every check passes;
        ``notes`` are the plausibility notes of :mod:`passivity_cert.plausibility`, which no
        verdict depends on.
        Floating-point overflow raises no warning: an inf or NaN margin never passes, and the
        check's detail says what overflowed.

    Raises
    ------
    ValueError
        For an unknown check id.
    """
    wanted = CHECK_IDS if checks is None else (
        (checks,) if isinstance(checks, str) else tuple(checks))
    unknown = [c for c in wanted if c not in CHECK_IDS]
    if unknown:
        raise ValueError(f"unknown check id {unknown[0]!r}; expected one of {', '.join(CHECK_IDS)}")
    start = time.perf_counter()
    registry = _registry(params)
    prerequisites = _prerequisites(params, registry)
    decided: dict[str, Check] = {}

    def evaluate(check_id: str, run: Callable[[], Check]) -> Check:
        if check_id not in decided:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                decided[check_id] = safety_net(check_id, run)
        return decided[check_id]

    results: list[Check] = []
    timing: dict[str, float] = {"setup": time.perf_counter() - start}
    split = _mirror_context(params, mirror)
    with shared_verifications(), split:         # a positive-definiteness question asked twice: once
        for check_id in CHECK_IDS:
            if check_id not in wanted:
                continue
            t0 = time.perf_counter()
            needs, by, because, run = prerequisites.get(check_id, (None,) * 4)
            if needs is not None and not evaluate(by, run).passed:
                results.append(Check.not_evaluated(check_id, needs, because))
            else:
                results.append(evaluate(check_id, registry[check_id]))
            timing[check_id] = time.perf_counter() - t0
    timing["total"] = time.perf_counter() - start
    return Certificate(name=params.name, checks=tuple(results), timing_s=timing,
                       source=params.source, notes=plausibility_notes(params),
                       operator=_operator_statement(params, split))


def _operator_statement(params: ParameterSet, split: AbstractContextManager) -> dict:
    """``params.operator_choice.to_dict()``, its statement saying where the positive-
    definiteness tests ran on the mirror halves."""
    out = params.operator_choice.to_dict()
    if not isinstance(split, nullcontext):
        out["mirror_split"] = True
        out["statement"] += (f"; positive-definiteness tests on the mirror halves of "
                             f"{params.n // 2} (verify.mirror)")
    return out
