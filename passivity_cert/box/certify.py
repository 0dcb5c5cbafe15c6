"""One certificate for every parameter set of a box: :func:`certify_box` (``check --box``).

Each check of :data:`passivity_cert.certify.CHECK_IDS` is decided over the box by the method
its inputs allow (``docs/box_certificates.md``):

* ``independent``: the check reads none of the box's keys (``READS``); it is evaluated once at
  the reference corner and holds for every point, since every point has the same inputs;
* ``interval``: A4, A5, (cond1), Lemma 1 in interval arithmetic with the box's intervals as
  balls (:mod:`passivity_cert.box.friction`);
* ``family`` / ``vertices``: the observer checks through an affine one-parameter family with
  common Lyapunov matrices, or a vertex argument on matrices affine in one parameter
  (:mod:`passivity_cert.box.observer`);
* ``interval`` too: ``pressure_feasibility`` by the validated continuation with the box's
  keys as balls (:func:`passivity_cert.checks.feasibility.check_pressure_feasibility_box`);
* ``none``: a check without a box method (a new check not yet handled) fails as not provable.

A check that is not proved fails; its witness is a vertex where the point check fails (a true
counterexample, with the point check's own witness), or else the box itself (every vertex
passes: the box method could not prove it, and ``split`` may).  With ``split = DEPTH`` a box
that is not certified is bisected (the widest key among those the failing checks read, at its
midpoint) down to DEPTH levels; checks proved over a box hold on its halves and are not
recomputed there; the leaves are reported with their verdicts.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

from passivity_cert.box import elastic as box_elastic
from passivity_cert.box import friction as box_friction
from passivity_cert.box import observer as box_observer
from passivity_cert.box.keys import BoxModel, ParameterBox, VertexSets
from passivity_cert.certify import CHECK_IDS, certify, safety_net
from passivity_cert.checks.feasibility import check_pressure_feasibility_box
from passivity_cert.plausibility import plausibility_notes
from passivity_cert.report import render_certificate
from passivity_cert.results import Certificate, Check, Margin, Status, jsonable

__all__ = ["READS", "BoxCertificate", "SubBox", "certify_box", "render_box"]

_STRUCTURAL = ("A3_diffusion_symmetric", "A3_diffusion_pd", "A6_relation_matrix",
               "Ct_left_inverse")
_ELASTIC = frozenset({"shear_modulus", "density", "damping_ratio", "nominal"})
READS: dict[str, frozenset[str]] = {
    **{check_id: frozenset() for check_id in _STRUCTURAL},
    "A2_mass_spd": frozenset({"density"}),
    "A3_stiffness_symmetric": frozenset({"shear_modulus"}),
    "A3_stiffness_pd": frozenset({"shear_modulus", "density"}),
    "A3_viscosity_symmetric": frozenset({"shear_modulus", "density", "damping_ratio"}),
    "A3_viscosity_pd": frozenset({"shear_modulus", "density", "damping_ratio"}),
    "A4_mu_min": frozenset({"law", "delta0", "mu_min"}),
    "A5_sector": frozenset({"law", "delta0", "stress", "l_delta", "l_v"}),
    "cond1_lambda_delta": frozenset({"law", "delta0", "stress", "lambda_delta", "l_delta",
                                     "mu_min", "storage_weight"}),
    "cond1_lambda_v": frozenset({"law", "delta0", "lambda_v", "l_v", "mu_min"}),
    "theorem2_lambda_xi": frozenset({"lambda_xi"}),
    "lemma1_passivity_map": frozenset({"law", "delta0", "stress", "lambda_delta",
                                       "lambda_v", "storage_weight"}),
    "observer_hurwitz": frozenset({"epsilon"}) | _ELASTIC,
    "observer_sliding_detectable": frozenset({"law", "delta0", "stress"}) | _ELASTIC,
    "observer_sliding_hurwitz": frozenset({"law", "delta0", "stress", "epsilon"}) | _ELASTIC,
    "observer_friction_well_posed": frozenset({"epsilon"}) | _ELASTIC,
    "pressure_feasibility": frozenset({"law", "delta0", "stress", "reference",
                                       "stress_margin", "shear_modulus"}),
}
"""The kinds of input (``passivity_cert.box.keys.KEY_KINDS``) each check reads."""

_METHODS: dict[str, tuple[str, Callable[[BoxModel], Check]]] = {
    "A4_mu_min": ("interval", box_friction.check_mu_min),
    "A5_sector": ("interval", box_friction.check_sector),
    "cond1_lambda_delta": ("interval", box_friction.check_cond1_lambda_delta),
    "cond1_lambda_v": ("interval", box_friction.check_cond1_lambda_v),
    "theorem2_lambda_xi": ("interval", box_friction.check_integral_gain),
    "lemma1_passivity_map": ("interval", box_friction.check_lemma1),
    "observer_hurwitz": ("vertices", box_observer.check_observer_hurwitz),
    "observer_sliding_detectable": ("family", box_observer.check_sliding_detectable),
    "observer_sliding_hurwitz": ("family", box_observer.check_sliding_hurwitz),
    "observer_friction_well_posed": ("vertices", box_observer.check_friction_well_posed),
    "pressure_feasibility": ("interval", check_pressure_feasibility_box),
}


def _method_of(check_id: str, model: BoxModel
               ) -> tuple[str, Callable[[BoxModel], Check]] | None:
    """The box method of a check: the elastic one when the box spans an elastic key."""
    if model.kinds & box_elastic.KINDS and check_id in box_elastic.METHODS:
        return box_elastic.METHODS[check_id]
    return _METHODS.get(check_id)


@dataclass(frozen=True)
class SubBox:
    """A leaf of a split: its box, verdict and failed checks (with their witnesses)."""

    box: ParameterBox
    certified: bool
    failed: tuple[Check, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"box": self.box.to_dict(), "certified": self.certified,
                "failed": [{"id": c.id, "detail": c.detail, "witness": jsonable(c.witness)}
                           for c in self.failed]}


@dataclass(frozen=True)
class BoxCertificate:
    """A certificate valid for every parameter set of a box.

    Attributes
    ----------
    certificate : Certificate
        One check per id, each decided over the whole box (``proofs`` says how); its
        ``notes`` are the plausibility notes of the reference corner.
    box : ParameterBox
    reference : dict
        The reference corner (where the independent checks were evaluated).
    proofs : dict
        Check id -> ``independent``, ``interval``, ``family``, ``vertices``
        or ``none``.
    source : str
        Where the base parameter set came from.
    split_depth : int
        The depth asked of the split (0: none).
    leaves : tuple of SubBox
        The sub-boxes the split ended with (empty without a split).
    """

    certificate: Certificate
    box: ParameterBox
    reference: dict[str, float]
    proofs: dict[str, str]
    source: str
    split_depth: int = 0
    leaves: tuple[SubBox, ...] = field(default=())

    @property
    def certified(self) -> bool:
        return self.certificate.certified

    def certified_fraction(self) -> float:
        """Share of the box's volume covered by certified leaves (degenerate axes ignored)."""
        if not self.leaves:
            return 1.0 if self.certified else 0.0
        return sum(_volume(leaf.box, self.box) for leaf in self.leaves if leaf.certified)

    def to_dict(self) -> dict[str, Any]:
        out = self.certificate.to_dict()
        out.update({"box": self.box.to_dict(), "reference_vertex": self.reference,
                    "proofs": self.proofs, "source": self.source})
        if self.split_depth:
            out["split"] = {"depth": self.split_depth,
                            "certified_fraction": self.certified_fraction(),
                            "leaves": [leaf.to_dict() for leaf in self.leaves]}
        return out

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(jsonable(self.to_dict()), indent=indent, allow_nan=False)


def _volume(part: ParameterBox, whole: ParameterBox) -> float:
    share = 1.0
    for a in whole.axes:
        if a.hi > a.lo:
            b = part.axis(a.key)
            share *= (b.hi - b.lo) / (a.hi - a.lo)
    return share


def _label(values: Mapping[str, float]) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


class _Prover:
    """Runs the box checks of one base set, caching the point checks of every point."""

    def __init__(self, sets: VertexSets, wanted: tuple[str, ...]) -> None:
        self.sets = sets
        self.wanted = wanted
        self._points: dict[tuple[tuple[str, float], ...], dict[str, Check]] = {}

    def point_check(self, values: Mapping[str, float], check_id: str) -> Check:
        token = tuple(sorted(values.items()))
        cache = self._points.setdefault(token, {})
        if check_id not in cache:
            cache[check_id] = certify(self.sets.at(values), checks=check_id)[check_id]
        return cache[check_id]

    def certify(self, model: BoxModel, inherited: Mapping[str, Check]
                ) -> tuple[Certificate, dict[str, str]]:
        start = time.perf_counter()
        results: dict[str, Check] = {}
        proofs: dict[str, str] = {}
        timing: dict[str, float] = {}
        independent = [c for c in self.wanted if c not in inherited
                       and not (READS.get(c, frozenset({"?"})) & model.kinds)
                       and c in READS]
        if independent:
            t0 = time.perf_counter()
            cert = certify(model.reference, checks=independent)
            share = (time.perf_counter() - t0) / len(independent)
            for check in cert.checks:
                results[check.id] = _independent(check, model)
                proofs[check.id], timing[check.id] = "independent", share
        for check_id in self.wanted:
            if check_id in results:
                continue
            t0 = time.perf_counter()
            if check_id in inherited:
                results[check_id], proofs[check_id] = inherited[check_id], "inherited"
            elif _method_of(check_id, model) is not None:
                kind, method = _method_of(check_id, model)
                results[check_id], proofs[check_id] = self._proved(model, check_id,
                                                                   method), kind
            else:
                results[check_id], proofs[check_id] = _no_method(check_id), "none"
            timing[check_id] = time.perf_counter() - t0
        timing["total"] = time.perf_counter() - start
        checks = tuple(results[c] for c in CHECK_IDS if c in results)
        return Certificate(name=model.reference.name, checks=checks, timing_s=timing,
                           notes=plausibility_notes(model.reference),
                           operator=model.reference.operator_choice.to_dict()), proofs

    def _proved(self, model: BoxModel, check_id: str, method: Callable[[BoxModel], Check]
                ) -> Check:
        check = safety_net(check_id, partial(method, model))
        if check.passed or check.witness is not None:
            return check
        for values in model.vertices:
            point = self.point_check(values, check_id)
            if not point.passed:
                return replace(check, detail=f"{check.detail}; fails at the vertex "
                                             f"{_label(values)}: {point.detail}",
                               witness={"vertex": values, **(point.witness or {})})
        return replace(check, detail=f"{check.detail}; every vertex passes: not proved over "
                                     f"the box (split it: --split DEPTH)",
                       witness={"sub_box": model.box.to_dict(),
                                "vertices_passing": len(model.vertices)})


def _independent(check: Check, model: BoxModel) -> Check:
    keys = ", ".join(model.box.keys)
    return replace(check, method=f"independent of the box (reads none of {keys}): evaluated "
                                 f"once, at the reference corner; {check.method}")


def _no_method(check_id: str) -> Check:
    return Check(id=check_id, status=Status.FAIL, margin=Margin(-math.inf, -math.inf, ""),
                 method="no box method",
                 detail="not provable over a box: this check has no box method "
                        "(docs/box_certificates.md)")


def certify_box(path: str | Path | None, box: ParameterBox, *,
                overrides: Mapping[str, Any] | None = None,
                checks: str | Iterable[str] | None = None, split: int = 0) -> BoxCertificate:
    """Certify every parameter set of ``box`` at once.

    Parameters
    ----------
    path : str, Path or None
        The base parameter file (None: the embedded default).
    box : ParameterBox
        Keys and intervals (:func:`passivity_cert.box.keys.parse_box`).
    overrides : mapping or None
        Fixed ``{"section.key": value}`` replacements (``--param``).
    checks : str, iterable of str, or None
        Check ids to decide (None: all of ``CHECK_IDS``).
    split : int
        Bisect a box that is not certified down to this depth (0: no split).

    Returns
    -------
    BoxCertificate

    Raises
    ------
    ParameterError
        When a vertex does not load, a key has no box method, or the box breaks the premise of
        a key's method (e.g. the stress cap reached).
    ValueError
        For an unknown check id or a negative split depth.
    """
    wanted = CHECK_IDS if checks is None else (
        (checks,) if isinstance(checks, str) else tuple(checks))
    unknown = [c for c in wanted if c not in CHECK_IDS]
    if unknown:
        raise ValueError(f"unknown check id {unknown[0]!r}; expected one of "
                         f"{', '.join(CHECK_IDS)}")
    if split < 0:
        raise ValueError(f"split: expected a depth >= 0, got {split}")
    sets = VertexSets(path, overrides or {})
    prover = _Prover(sets, tuple(c for c in CHECK_IDS if c in wanted))
    model = BoxModel(sets, box)
    cert, proofs = prover.certify(model, {})
    leaves: tuple[SubBox, ...] = ()
    if split:
        leaves = tuple(_split(prover, model, cert, 0, split))
    return BoxCertificate(certificate=cert, box=box, reference=box.corner(), proofs=proofs,
                          source=model.reference.source, split_depth=split, leaves=leaves)


def _split(prover: _Prover, model: BoxModel, cert: Certificate, depth: int,
           max_depth: int) -> list[SubBox]:
    """The leaves below one box (module docstring), depth first, the lower half first.

    Iterative (an explicit stack, not recursion), so any depth runs without reaching Python's
    recursion limit; a key whose interval has no floating-point midpoint strictly inside is
    not bisected (its halves would repeat the box)."""
    out: list[SubBox] = []
    # (box, certificate or None, the checks its parent passed, depth)
    stack: list[tuple[Any, Certificate | None, dict[str, Check], int]] = [
        (model, cert, {}, depth)]
    while stack:
        node, node_cert, inherited, level = stack.pop()
        if node_cert is None:
            node = BoxModel(prover.sets, node)
            node_cert, _ = prover.certify(node, inherited)
        if node_cert.certified or level == max_depth:
            out.append(SubBox(node.box, node_cert.certified, node_cert.failed))
            continue
        read = frozenset().union(*(READS.get(c.id, frozenset(a.kind for a in node.box.axes))
                                   for c in node_cert.failed))
        keys = [a.key for a in node.box.axes if a.kind in read and a.lo < 0.5 * (a.lo + a.hi)
                < a.hi]
        if not keys:
            out.append(SubBox(node.box, False, node_cert.failed))
            continue
        key = max(keys, key=node.box.relative_width)
        passed = {c.id: c for c in node_cert.checks if c.passed}
        lower_half, upper_half = node.box.bisect(key)
        stack.append((upper_half, None, passed, level + 1))
        stack.append((lower_half, None, passed, level + 1))
    return out


def _readable(check: Check) -> Check:
    """The check with long lists of records in its witness (e.g. the unseen modes of the
    point check) shortened for the table (``--json`` keeps them whole)."""
    if not check.witness:
        return check
    witness = {k: (f"<{len(v)} entries; --json lists them>"
                   if isinstance(v, list | tuple) and len(v) > 6
                   and not all(isinstance(x, int | float) for x in v) else v)
               for k, v in check.witness.items()}
    return replace(check, witness=witness)


def render_box(result: BoxCertificate) -> str:
    """The readable form of ``check --box``: the box, the certificate table, the split."""
    lines = [f"box: {result.box.label()} (every check decided for every point; reference "
             f"corner {_label(result.reference)})",
             "proofs: " + ", ".join(f"{k} {v}" for k, v in result.proofs.items()), ""]
    shown = replace(result.certificate,
                    checks=tuple(_readable(c) for c in result.certificate.checks))
    text = "\n".join(lines) + render_certificate(shown, result.source)
    if not result.split_depth:
        return text
    leaves = result.leaves
    good = sum(leaf.certified for leaf in leaves)
    out = [f"split to depth {result.split_depth}: {len(leaves)} sub-box(es), {good} certified "
           f"({100 * result.certified_fraction():.1f} % of the box)"]
    for leaf in leaves:
        verdict = "CERTIFIED    " if leaf.certified else "NOT CERTIFIED"
        failed = "" if leaf.certified else f"  (failed: {', '.join(c.id for c in leaf.failed)})"
        out.append(f"  {verdict}  {leaf.box.label()}{failed}")
    return text + "\n".join(out) + "\n"
