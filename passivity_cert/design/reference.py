"""Well layouts and the largest feasible target slip: ``passivity-cert design --reference``.

The paper follows r(t) (eq. ref) to d_max = 0.5 m with four quadrant wells (Section 6).  Whether
a fault can follow it is decided by the proved ``pressure_feasibility``
(:mod:`passivity_cert.checks.feasibility`): the branch of the quasi-static equilibrium that the
loop starts on, enclosed from r = 0 to d_max, with every effective stress above the margin and
every well pressure within its bounds.  This module

* generates a well layout of a ``[fault]`` file: ``wells_x`` x ``wells_z`` blocks (the
  generator's C_p), the diffusion C_h = c I with the file's c, and well bounds scaled with each
  well's depth (the depth of its block's centre) as in ``paper_fault_patch_sensors.toml``:
  ``WELL_GRADIENT`` = -10 / +15 MPa per km (:func:`layout_document`);
* finds the largest d_max a layout reaches, by bisection on the proved check below the slip
  where the proof of the target's path stops, or within 25 % above it when the path to that
  slip is proved (:func:`largest_feasible_d_max`; the verdict
  is not monotone in d_max in general, since the well pressures scale with r3 ~ d_max: the
  reported value is proved, the one above it failed);
* searches the layouts ``CANDIDATES`` (wells_x, wells_z in 1, 2, 5, 10 within the grid) by
  number of wells for the fewest that reach the target (:func:`design_reference`);
* when none does, gives the ``PER_WELL`` layouts with the largest reaches per-well references
  r_i = w_i r(t), one weight per depth row (:mod:`passivity_cert.design.well_weights`: the
  profile with the largest predicted reach), and writes the one with the largest proved d_max
  when it beats one reference for every well.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from passivity_cert.checks.feasibility import check_pressure_feasibility
from passivity_cert.design.well_weights import best_row_weights, depth_rows
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.fault import FaultSpec, relation_matrix_blocks
from passivity_cert.model.kernel import element_centres
from passivity_cert.model.parameters import ParameterSet, parameters_from_dict
from passivity_cert.results import Check

__all__ = ["CANDIDATES", "TARGET", "WELL_GRADIENT", "LayoutResult", "ReferenceDesign",
           "design_reference", "largest_feasible_d_max", "layout_document"]

WELL_GRADIENT = (-10e3, 15e3)
"""Well pressure bounds per metre of the well's depth (Pa/m): -10 / +15 MPa per km."""
TARGET = 0.5
"""The paper's d_max (m)."""
CANDIDATES = (1, 2, 5, 10)
"""Wells along strike and down dip tried by the search (those within the grid)."""
BISECTION_STEPS = 7
PER_WELL = 3
"""Layouts (the largest uniform reaches) on which per-well references are tried."""


def _fault(document: Mapping[str, Any]) -> FaultSpec:
    table = document.get("fault")
    if not isinstance(table, Mapping):
        raise ParameterError("fault", "design --reference needs a [fault] section (the wells "
                                      "are generated as blocks of its grid)")
    return FaultSpec.from_mapping(table)


def _diffusion(document: Mapping[str, Any]) -> float:
    """c of C_h = c I (the same hydraulic diffusivity at every well)."""
    raw = np.asarray(document.get("actuation", {}).get("diffusion", np.nan), dtype=float)
    square = raw.ndim == 2 and raw.shape[0] == raw.shape[1]
    c = float(raw[0, 0]) if square else float("nan")
    if not (square and c > 0 and np.array_equal(raw, c * np.eye(raw.shape[0]))):
        raise ParameterError("actuation.diffusion", "design --reference expects C_h = c I "
                                                    "with c > 0 (one diffusivity for every "
                                                    "well of a generated layout)")
    return c


def layout_document(document: Mapping[str, Any], wells_x: int, wells_z: int, *,
                    d_max: float | None = None) -> dict[str, Any]:
    """The parameter document with a ``wells_x`` x ``wells_z`` well layout (module docstring).

    Parameters
    ----------
    document : mapping
        The parameter file as written (with a ``[fault]`` section and C_h = c I).
    wells_x, wells_z : int
        Wells along strike and down dip (each at most the grid's nx, nz).
    d_max : float or None
        Replace ``reference.d_max`` (m).

    The file's per-well references (``reference.well_weights``) are kept for its own layout
    and dropped for another (one reference for every well).
    """
    spec = _fault(document)
    c = _diffusion(document)
    out = copy.deepcopy(dict(document))
    out["fault"] = {**out["fault"], "wells_x": int(wells_x), "wells_z": int(wells_z)}
    spec = _fault(out)
    _, z = element_centres(spec.nx, spec.nz, spec.length, spec.depth)
    cp = relation_matrix_blocks(spec.nx, spec.nz, spec.wells_x, spec.wells_z)
    depth = (cp.T @ z) / cp.sum(axis=0)
    q = cp.shape[1]
    out["actuation"] = {**out.get("actuation", {}), "diffusion": (c * np.eye(q)).tolist(),
                        "well_pressure_min": (WELL_GRADIENT[0] * depth).tolist(),
                        "well_pressure_max": (WELL_GRADIENT[1] * depth).tolist()}
    reference = dict(out.get("reference", {}))
    if (int(wells_x), int(wells_z)) != (_fault(document).wells_x, _fault(document).wells_z):
        reference.pop("well_weights", None)     # one weight per well of the file's own layout
    if d_max is not None:
        reference["d_max"] = float(d_max)
    out["reference"] = reference
    return out


def _layout_set(document: Mapping[str, Any], wells_x: int, wells_z: int,
                d_max: float) -> ParameterSet:
    return parameters_from_dict(layout_document(document, wells_x, wells_z, d_max=d_max),
                                "<layout>")


def _check(document: Mapping[str, Any], wells_x: int, wells_z: int, d_max: float) -> Check:
    return check_pressure_feasibility(_layout_set(document, wells_x, wells_z, d_max))


def _reach(check: Check) -> float:
    """The slip up to which a failed check's path is proved (m)."""
    return float((check.witness or {}).get("reference_slip_m", 0.0))


@dataclass(frozen=True)
class LayoutResult:
    """One layout: its check at the target, and (when measured) the largest proved d_max with
    its check and the smallest failed one."""

    wells_x: int
    wells_z: int
    at_target: Check
    largest: float | None = None
    largest_check: Check | None = None
    failed_above: float | None = None

    @property
    def wells(self) -> int:
        return self.wells_x * self.wells_z

    def line(self, target: float) -> str:
        """One line of the report."""
        head = f"{self.wells_x} x {self.wells_z} ({self.wells} wells): "
        if self.at_target.passed:
            return (head + f"d_max = {target:g} m proved, margin "
                           f"{self.at_target.margin.absolute:.4g} Pa")
        text = head + f"d_max = {target:g} m not feasible: {self.at_target.detail}"
        if self.largest is not None and self.largest_check is not None:
            text += (f"; largest proved d_max {self.largest:.4g} m (margin "
                     f"{self.largest_check.margin.absolute:.4g} Pa), "
                     f"{self.failed_above:.4g} m fails")
        return text


def largest_feasible_d_max(document: Mapping[str, Any], wells_x: int, wells_z: int,
                           at_target: Check, target: float, steps: int = BISECTION_STEPS
                           ) -> LayoutResult:
    """Bisection on d_max in (0, reach] with the proved check; ``reach`` is where the proof
    of the target's path stopped (module docstring)."""
    if at_target.passed:
        return LayoutResult(wells_x, wells_z, at_target, target, at_target, None)
    lo, lo_check, hi = 0.0, None, min(max(_reach(at_target), 0.0), target)
    if hi <= 0.0:
        return LayoutResult(wells_x, wells_z, at_target, None, None, target)
    top = _check(document, wells_x, wells_z, hi)
    if top.passed:       # the limit lies above the reach: bracket it within 25 % of it
        lo, lo_check, hi = hi, top, min(target, 1.25 * hi)
        above = _check(document, wells_x, wells_z, hi)
        if above.passed:
            return LayoutResult(wells_x, wells_z, at_target, hi, above, target)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        check = _check(document, wells_x, wells_z, mid)
        if check.passed:
            lo, lo_check = mid, check
        else:
            hi = mid
    if lo_check is None:
        return LayoutResult(wells_x, wells_z, at_target, None, None, hi)
    return LayoutResult(wells_x, wells_z, at_target, lo, lo_check, hi)


@dataclass(frozen=True)
class ReferenceDesign:
    """The result of :func:`design_reference`: the file's own layout measured, the layouts
    tried in order, and the chosen one (fewest wells reaching the target) or None."""

    target: float
    own: LayoutResult
    tried: tuple[LayoutResult, ...]
    chosen: LayoutResult | None
    document: dict[str, Any]
    operator: str
    """How K_s was built (``OperatorChoice.statement``; the same for every layout)."""
    row_weights: tuple[float, ...] | None = None
    """Per-well reference weights of the written layout, one per depth row (shallowest
    first), or None: one reference for every well."""

    @property
    def reached(self) -> bool:
        return self.chosen is not None

    @property
    def written(self) -> tuple[int, int, float]:
        """(wells_x, wells_z, d_max) of the written document."""
        fault, ref = self.document["fault"], self.document["reference"]
        return int(fault["wells_x"]), int(fault["wells_z"]), float(ref["d_max"])

    def header(self) -> str:
        """The comment block of the written file."""
        wx, wz, d_max = self.written
        why = (f"the fewest wells of the layouts tried that reach d_max = {self.target:g} m"
               if self.reached else
               f"no layout tried reaches d_max = {self.target:g} m; this one has the largest "
               f"proved d_max")
        weights = ("" if self.row_weights is None else
                   "\nper-well references r_i = w_i r(t), weights by depth row (shallowest "
                   "first): " + ", ".join(f"{v:.4g}" for v in self.row_weights) + ",")
        return (f"Well layout from `passivity-cert design --reference`: {wx} x {wz} wells "
                f"({why}),{weights}\nwell bounds {WELL_GRADIENT[0] / 1e3:g} / "
                f"+{WELL_GRADIENT[1] / 1e3:g} MPa per km of each well's depth, d_max = "
                f"{d_max:.6g} m.\npressure_feasibility is proved on it (`passivity-cert "
                f"check` on this file).")

    def summary(self, path: str) -> str:
        """The closing lines of the command."""
        wx, wz, d_max = self.written
        own = self.own
        lines = [f"operator: {self.operator}",
                 f"this file's layout ({own.wells_x} x {own.wells_z}): largest proved d_max "
                 + (f"{own.largest:.4g} m (margin {own.largest_check.margin.absolute:.4g} Pa)"
                    if own.largest is not None and own.largest_check is not None else
                    "none (not proved at any d_max tried)")]
        if self.reached:
            lines.append(f"{wx} x {wz} = {wx * wz} wells reach d_max = {self.target:g} m: "
                         f"wrote {path}")
        else:
            tried = ", ".join(f"{r.wells_x}x{r.wells_z}" for r in self.tried)
            with_weights = ("" if self.row_weights is None else
                            " and per-well references (weights by depth row "
                            + ", ".join(f"{v:.4g}" for v in self.row_weights) + ")")
            lines.append(f"no layout of {tried} reaches d_max = {self.target:g} m; wrote "
                         f"{path} with {wx} x {wz} wells{with_weights} at the largest proved "
                         f"d_max = {d_max:.4g} m")
        return "\n".join(lines)


def _layouts(spec: FaultSpec) -> list[tuple[int, int]]:
    pairs = [(wx, wz) for wx, wz in itertools.product(CANDIDATES, CANDIDATES)
             if wx <= spec.nx and wz <= spec.nz]
    return sorted(pairs, key=lambda p: (p[0] * p[1], p[0]))


def design_reference(document: Mapping[str, Any], *, target: float = TARGET,
                     progress: Callable[[str], None] | None = None) -> ReferenceDesign:
    """Measure the file's layout and search the fewest wells that reach ``target``.

    Parameters
    ----------
    document : mapping
        The parameter file as written (``[fault]`` generator, C_h = c I).
    target : float
        The d_max to reach (m), the paper's 0.5 m by default.
    progress : callable or None
        Receives one line per layout measured.

    Returns
    -------
    ReferenceDesign
        ``document`` is the chosen layout at the target, or, when no layout reaches it, the
        layout with the largest proved d_max at that d_max (a file that certifies
        feasibility either way).
    """
    say = progress or (lambda line: None)
    spec = _fault(document)
    own_x, own_z = spec.wells_x, spec.wells_z
    own_set = _layout_set(document, own_x, own_z, target)
    operator = own_set.operator_choice.statement
    own = largest_feasible_d_max(document, own_x, own_z, check_pressure_feasibility(own_set),
                                 target)
    say("this file's layout: " + own.line(target))
    tried: list[LayoutResult] = []
    chosen = None
    for wx, wz in _layouts(spec):
        result = own if (wx, wz) == (own_x, own_z) else LayoutResult(
            wx, wz, _check(document, wx, wz, target))
        tried.append(result)
        say(result.line(target))
        if result.at_target.passed:
            chosen = result
            break
    if chosen is not None:
        return ReferenceDesign(target, own, tuple(tried), chosen,
                               layout_document(document, chosen.wells_x, chosen.wells_z,
                                               d_max=target), operator)
    best = max(tried, key=lambda r: _reach(r.at_target))
    if (best.wells_x, best.wells_z) != (own_x, own_z):
        best = largest_feasible_d_max(document, best.wells_x, best.wells_z, best.at_target,
                                      target)
        tried = [best if (r.wells_x, r.wells_z) == (best.wells_x, best.wells_z) else r
                 for r in tried]
        say("largest reach: " + best.line(target))
    if best.largest is None:
        best = own
    per_well = [found for found in (_per_well(document, r, target, say) for r in
                                    sorted(tried, key=lambda r: -_reach(r.at_target))[:PER_WELL])
                if found is not None and found[1].largest is not None]
    if per_well:
        weighted_doc, result, rows = max(per_well, key=lambda found: found[1].largest)
        if result.at_target.passed or best.largest is None or result.largest > best.largest:
            return ReferenceDesign(
                target, own, tuple(tried), result if result.at_target.passed else None,
                layout_document(weighted_doc, result.wells_x, result.wells_z,
                                d_max=result.largest), operator, rows)
    d_max = best.largest if best.largest is not None else target
    return ReferenceDesign(target, own, tuple(tried), None,
                           layout_document(document, best.wells_x, best.wells_z, d_max=d_max),
                           operator)


def _per_well(document: Mapping[str, Any], best: LayoutResult, target: float,
              say: Callable[[str], None]
              ) -> tuple[dict[str, Any], LayoutResult, tuple[float, ...]] | None:
    """``best``'s layout with the per-well weights of the largest predicted reach, and the
    largest d_max proved with them (None for a layout with one depth row)."""
    base = dataclasses.replace(_layout_set(document, best.wells_x, best.wells_z, target),
                               well_weights=None)
    if depth_rows(base).max() == 0:
        return None
    found = best_row_weights(base, d_max=1.2 * target)
    weighted_doc = layout_document(document, best.wells_x, best.wells_z)
    weighted_doc["reference"] = {**weighted_doc["reference"],
                                 "well_weights": found.weights.tolist()}
    result = largest_feasible_d_max(weighted_doc, best.wells_x, best.wells_z,
                                    _check(weighted_doc, best.wells_x, best.wells_z, target),
                                    target)
    rows = tuple(found.rows(base))
    say(f"per-well references on {best.wells_x} x {best.wells_z}, weights by depth row "
        + ", ".join(f"{v:.4g}" for v in rows) + f" (predicted reach {found.predicted:.4g} m, "
        f"{found.evaluations} evaluations): " + result.line(target))
    return weighted_doc, result, rows
