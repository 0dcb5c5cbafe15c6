"""The along-strike mirror of a closed loop: plant, observer and law on one element of each pair.

``sim.mirror`` folds an uncontrolled run; this module folds the whole closed loop of eqs.
(original), (actdyn), (integral), (pinfnom) + (pinf) and the observer of the appendix.  On a
uniform planar grid K^or, H^or and the nominal M0, K0, H0 commute with the element mirror P; when
the wells come in mirror pairs too (a well permutation P_w with C_p P_w = P C_p and P_w C_h P_w =
C_h, no well on the mirror axis), every output of the sensors is mirror invariant (C_m P = C_m),
the observer gains L1, L2 are mirror symmetric (P L = L), and so are the friction law, sigma', A,
delta_0, the pump bounds, the per-well weights and the initial estimate, then P maps solutions
to solutions and a symmetric start stays symmetric.  The symmetric solution is that of the
folded loop on the representatives R (elements) and R_w (wells): every matrix X from a space
with permutation P_in to one with P_out becomes

    X_R[r, s] = sum of X[r, j] over the orbit j of s under P_in

(``X[R, R] + X[R, PR]`` for K; ``C_m[:, R] + C_m[:, PR]`` for the sensors; ``L[R, :]`` for
the gains), each vector its values on the representatives.  The fold is multiplicative ((X
Y)_R = X_R Y_R, so (X^-1)_R = (X_R)^-1) and commutes with the transpose between spaces whose
orbits have equal sizes (elements and wells, pairs both), which is why a well on the axis is
refused: the law uses C_p^T (eqs. pt, pinfnom) and C_t = (C_p^T C_p)^-1 C_p^T (eq. Ct).  The
sensors' outputs are never transposed by the loop (L1, L2 are given).

The folded run is the full run's symmetric solution, not an approximation: the two differ by
rounding (the full run's antisymmetric part starts at ~1e-16 relative; on the 10 x 10 paper
fault it stays below 1e-13 of the symmetric part over the 360 days) and by the step sequence
that rounding may change.  What it cannot show is an antisymmetric motion: a run that is to
show one (``initial_estimate_error`` along an antisymmetric mode, ``asymmetry``) is refused
here and runs every element.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from passivity_cert.model.mirror import mirror_partner
from passivity_cert.model.parameters import ParameterSet
from sim.loop_memory import choose_step_matrices
from sim.mirror import TOLERANCE, expand_result, relative_deviation
from sim.result import SimulationResult
from sim.timestepping.step import MODAL_MIN_N

__all__ = ["MIRROR_MIN_N", "LoopReduction", "expand_loop_result", "expand_stop", "loop_reduction",
           "mirrored_closed_loop"]

MIRROR_MIN_N = 2 * MODAL_MIN_N
"""Fewest elements of a loop that ``mirrored_closed_loop`` folds: below, the folded loop has
fewer than ``MODAL_MIN_N`` elements, so its steps leave the step ladder (the full loop's do
too) and the full loop costs seconds (10 x 10 paper fault: 6.7 CPU s full, 9.9 s folded, whose
exactly symmetric micro stick-slip took 1921 steps against 1719)."""

_ELEMENT_MATRICES = ("mass", "stiffness", "viscosity", "nominal_mass", "nominal_stiffness",
                     "nominal_viscosity")
"""The (n, n) matrices of a parameter set: symmetric, folded to symmetric (n/2, n/2) ones."""

_ELEMENT_VECTORS = ("area", "normal_stress", "initial_slip", "element_x", "element_z")
_WELL_VECTORS = ("well_pressure_min", "well_pressure_max", "well_weights")


@dataclass(frozen=True)
class LoopReduction:
    """The folded closed loop of a mirror-symmetric parameter set (module docstring).

    Attributes
    ----------
    status : "reduced", "refused" (not mirror symmetric) or "not used" (fewer than
        ``MIRROR_MIN_N`` elements, ``mirrored_closed_loop``)
    reason : why refused or not used ("" when reduced)
    params : the folded parameter set on R (None when refused)
    initial_estimate : the folded xhat(0) (3 n/2,), or None (xhat(0) = 0)
    representatives, partner : the elements R (ascending) and the mirror permutation P (n,)
    wells, well_partner : the wells R_w and their permutation P_w (q,)
    pressure_scale : max K_ii of the full loop (``build_closed_loop``'s ``pressure_scale``:
        the folded K_R has other diagonal entries)
    asymmetry : the largest relative deviation from symmetry measured
    tolerance : the accepted deviation
    method : how the symmetry was checked
    """

    status: str
    reason: str
    params: ParameterSet | None
    initial_estimate: NDArray[np.float64] | None
    representatives: NDArray[np.intp]
    partner: NDArray[np.intp]
    wells: NDArray[np.intp]
    well_partner: NDArray[np.intp]
    pressure_scale: float
    asymmetry: float
    tolerance: float
    method: str = ("max |P_out X P_in - X| / max |X| for every matrix and vector of the "
                   "parameter set, the friction law's columns and xhat(0)")

    @property
    def margin(self) -> float:
        """``tolerance - asymmetry`` (positive when reduced)."""
        return self.tolerance - self.asymmetry

    def summary(self) -> dict[str, Any]:
        """What a run's summary says of the reduction."""
        return {"status": self.status, "reason": self.reason,
                "pairs": int(self.representatives.size), "well_pairs": int(self.wells.size),
                "asymmetry": self.asymmetry, "tolerance": self.tolerance, "method": self.method}


def _well_partner(relation: NDArray, partner: NDArray, tolerance: float) -> NDArray | None:
    """P_w with C_p[P, P_w] = C_p (columns matched to ``tolerance`` of max |C_p|), or None."""
    scale = max(float(np.max(np.abs(relation), initial=0.0)), 1e-300)
    mirrored = relation[partner]
    q = relation.shape[1]
    out = np.full(q, -1)
    for j in range(q):
        gap = np.max(np.abs(mirrored - relation[:, [j]]), axis=0) / scale
        k = int(np.argmin(gap))
        if gap[k] <= tolerance:
            out[j] = k
    if np.any(out < 0) or not np.array_equal(out[out], np.arange(q)):
        return None
    return out


def _refused(params: ParameterSet, reason: str, asymmetry: float, rep: NDArray,
             partner: NDArray, tolerance: float, status: str = "refused") -> LoopReduction:
    empty = np.zeros(0, dtype=np.intp)
    return LoopReduction(status=status, reason=reason, params=None, initial_estimate=None,
                         representatives=rep, partner=partner, wells=empty, well_partner=empty,
                         pressure_scale=float(np.max(np.diag(params.stiffness))),
                         asymmetry=asymmetry, tolerance=tolerance)


def loop_reduction(params: ParameterSet, initial_estimate: NDArray | None = None, *,
                   tolerance: float = TOLERANCE) -> LoopReduction:
    """Fold ``params`` (and xhat(0)) onto one element of each mirror pair (module docstring).

    Parameters
    ----------
    params : ParameterSet
        With element centres (the mirror comes from them, ``mirror_partner``).
    initial_estimate : (3n,) or None
        The observer's xhat(0) in shifted coordinates (None: 0).
    tolerance : float
        Largest relative deviation from the mirror symmetry accepted (``sim.mirror``).

    Returns
    -------
    LoopReduction
        ``status="refused"`` with the reason (the first quantity that breaks the symmetry,
        or the missing structure) when the loop cannot be folded.
    """
    partner = mirror_partner(params.element_x, params.element_z)
    n = params.n
    if partner is None:
        return _refused(params, "no along-strike mirror of the element centres (unknown "
                        "centres, an element without a partner, or one on the mirror axis)",
                        np.inf, np.zeros(0, dtype=np.intp), np.arange(n), tolerance)
    rep = np.flatnonzero(np.arange(n) < partner)
    relation = np.asarray(params.relation_matrix, dtype=float)
    wp = _well_partner(relation, partner, tolerance)
    if wp is None:
        return _refused(params, "the wells are not mirror pairs (C_p P_w = P C_p has no well "
                        "permutation P_w)", np.inf, rep, partner, tolerance)
    on_axis = np.flatnonzero(wp == np.arange(wp.size))
    if on_axis.size:
        return _refused(params, f"well {int(on_axis[0])} lies on the mirror axis (the fold "
                                "needs wells in pairs)", np.inf, rep, partner, tolerance)
    deviations = _deviations(params, initial_estimate, partner, wp)
    worst = max(deviations, key=deviations.get)  # type: ignore[arg-type]
    if deviations[worst] > tolerance:
        return _refused(params, f"{worst} is not mirror symmetric (relative deviation "
                        f"{deviations[worst]:.3g} > {tolerance:.3g})", deviations[worst], rep,
                        partner, tolerance)
    wells = np.flatnonzero(np.arange(wp.size) < wp)
    folded = _folded_parameters(params, rep, partner, wells, wp)
    estimate = None
    if initial_estimate is not None:
        blocks = np.asarray(initial_estimate, dtype=float).reshape(3, n)
        estimate = np.concatenate([0.5 * (b[rep] + b[partner[rep]]) for b in blocks])
    return LoopReduction(status="reduced", reason="", params=folded, initial_estimate=estimate,
                         representatives=rep, partner=partner, wells=wells, well_partner=wp,
                         pressure_scale=float(np.max(np.diag(params.stiffness))),
                         asymmetry=deviations[worst], tolerance=tolerance)


def _deviations(params: ParameterSet, initial_estimate: NDArray | None, partner: NDArray,
                wp: NDArray) -> dict[str, float]:
    """The relative deviation from the mirror symmetry of everything the loop reads."""
    n = params.n
    out: dict[str, float] = {}
    for key in _ELEMENT_MATRICES:
        a = np.asarray(getattr(params, key), dtype=float)
        out[key] = relative_deviation(a, a[np.ix_(partner, partner)])
    # element_x is the mirrored coordinate itself (the partner comes from it)
    vectors = {key: getattr(params, key) for key in _ELEMENT_VECTORS if key != "element_x"}
    vectors.update({f"friction.{k}": v for k, v in params.friction.parameter_columns(n).items()})
    for key, v in vectors.items():
        if v is not None:
            v = np.asarray(v, dtype=float)
            out[key] = relative_deviation(v, v[partner])
    for key in _WELL_VECTORS:
        v = getattr(params, key)
        if v is not None:
            v = np.asarray(v, dtype=float)
            out[key] = relative_deviation(v, v[wp])
    relation = np.asarray(params.relation_matrix, dtype=float)
    out["relation_matrix"] = relative_deviation(relation, relation[np.ix_(partner, wp)])
    diffusion = np.asarray(params.diffusion, dtype=float)
    out["diffusion"] = relative_deviation(diffusion, diffusion[np.ix_(wp, wp)])
    output = np.asarray(params.output, dtype=float)
    out["output"] = relative_deviation(output, output[:, partner])
    for key in ("L1", "L2"):
        gain = getattr(params, key)
        if gain is not None:
            gain = np.asarray(gain, dtype=float)
            out[f"observer.{key}"] = relative_deviation(gain, gain[partner])
    if initial_estimate is not None:
        blocks = np.asarray(initial_estimate, dtype=float).reshape(3, n)
        for name, b in zip(("xhat1", "xhat2", "xhat3"), blocks, strict=True):
            out[f"initial_estimate.{name}"] = relative_deviation(b, b[partner])
    return out


def _folded_parameters(params: ParameterSet, rep: NDArray, partner: NDArray, wells: NDArray,
                       wp: NDArray) -> ParameterSet:
    """The parameter set of the folded loop (module docstring)."""
    pr, pw = partner[rep], wp[wells]

    def element_matrix(a: NDArray) -> NDArray:
        folded = a[np.ix_(rep, rep)] + a[np.ix_(rep, pr)]
        return 0.5 * (folded + folded.T)

    def restrict(v: Any, index: NDArray) -> Any:
        return None if v is None else np.array(np.asarray(v, dtype=float)[index])

    relation = np.asarray(params.relation_matrix, dtype=float)
    diffusion = np.asarray(params.diffusion, dtype=float)
    output = np.asarray(params.output, dtype=float)
    changes: dict[str, Any] = {key: element_matrix(np.asarray(getattr(params, key), dtype=float))
                               for key in _ELEMENT_MATRICES}
    changes.update({key: restrict(getattr(params, key), rep) for key in _ELEMENT_VECTORS})
    changes.update({key: restrict(getattr(params, key), wells) for key in _WELL_VECTORS})
    changes.update({key: restrict(getattr(params, key), rep) for key in ("L1", "L2")})
    law = params.friction
    changes["friction"] = type(law)(**{k: np.array(v[rep]) for k, v in
                                       law.parameter_columns(params.n).items()})
    changes["relation_matrix"] = (relation[np.ix_(rep, wells)] + relation[np.ix_(rep, pw)])
    changes["diffusion"] = diffusion[np.ix_(wells, wells)] + diffusion[np.ix_(wells, pw)]
    changes["output"] = output[:, rep] + output[:, pr]
    changes["sensors"] = ()
    changes["name"] = f"{params.name} (mirror folded)"
    changes["raw"] = {}
    return replace(params, **changes)


def _expander(reduction: LoopReduction, spaces: tuple[tuple[str, int], ...]
              ) -> Callable[[NDArray], NDArray]:
    """Rows of folded controller states -> rows of the full loop's (``state_spaces``)."""
    rep, pr = reduction.representatives, reduction.partner[reduction.representatives]
    wells, pw = reduction.wells, reduction.well_partner[reduction.wells]
    index = {"element": (rep, pr, reduction.partner.size),
             "well": (wells, pw, reduction.well_partner.size)}

    def expand(z: NDArray) -> NDArray:
        z = np.asarray(z)
        parts, start = [], 0
        for space, size in spaces:
            first, second, full = index[space]
            block = np.empty((*z.shape[:-1], full), dtype=z.dtype)
            block[..., first] = z[..., start:start + size]
            block[..., second] = z[..., start:start + size]
            parts.append(block)
            start += size
        return np.concatenate(parts, axis=-1)

    return expand


def _element_expander(reduction: LoopReduction) -> Callable[[NDArray], NDArray]:
    return _expander(reduction, (("element", reduction.representatives.size),))


def _reduced(reduction: LoopReduction | None) -> bool:
    return reduction is not None and reduction.status == "reduced"


def mirrored_closed_loop(params: ParameterSet, law: str = "actuated", *, observer: bool = False,
                         initial_estimate: NDArray | None = None,
                         sensor_noise: Callable[[float], NDArray] | None = None,
                         mirror: bool = True, step_matrices: str = "auto", steps: int = 0
                         ) -> tuple[Any, LoopReduction | None]:
    """``sim.controllers.build_closed_loop`` of the folded loop when ``mirror`` and the loop
    is mirror symmetric (``loop_reduction``), else of ``params`` itself.

    Returns the ``ClosedLoop`` to integrate and the reduction (None when ``mirror`` is
    false; a refused or unused one says why every element runs: below ``MIRROR_MIN_N``
    elements the loop is not folded).  Its results and terminal monitors are those of the
    full loop through ``expand_loop_result`` and ``expand_stop``.  ``step_matrices``
    (auto, dense, krylov) is resolved by ``sim.loop_memory.choose_step_matrices``: the
    loop's ``step_matrices`` and ``step_matrices_reason`` say which and why.  A loop whose
    simulator, with the records of ``steps`` accepted steps (the run's horizon over its
    h_max, at least), would not fit in memory is refused first (ParameterError).
    """
    from sim.controllers import build_closed_loop

    reduction = None
    if mirror and params.n < MIRROR_MIN_N:
        reduction = _refused(params, f"{params.n} elements < {MIRROR_MIN_N}: the full loop "
                                     f"costs seconds", 0.0, np.zeros(0, dtype=np.intp),
                             np.arange(params.n), TOLERANCE, status="not used")
    elif mirror:
        reduction = loop_reduction(params, initial_estimate)
    if not _reduced(reduction):
        choice, why = choose_step_matrices(
            step_matrices, params.n, params.n, "mirror = false" if reduction is None
            else f"fold {reduction.status}: {reduction.reason}", steps=steps)
        loop = build_closed_loop(params, law, observer=observer,
                                 initial_estimate=initial_estimate,
                                 sensor_noise=sensor_noise, step_matrices=choice)
    else:
        choice, why = choose_step_matrices(step_matrices, params.n, reduction.params.n, "",
                                           steps=steps)
        loop = build_closed_loop(reduction.params, law, observer=observer,
                                 initial_estimate=reduction.initial_estimate,
                                 sensor_noise=sensor_noise,
                                 pressure_scale=reduction.pressure_scale,
                                 step_matrices=choice)
    return replace(loop, step_matrices_reason=why), reduction


def expand_loop_result(res: SimulationResult, reduction: LoopReduction | None,
                       controller: Any) -> SimulationResult:
    """The full loop's result from the folded run's: the plant as ``sim.mirror.expand_result``
    (states on both elements of each pair, events per element, energies doubled), the
    controller states block by block (``controller.state_spaces()``), the fault pressure on both
    wells of each pair.  ``res`` itself when the loop was not folded."""
    if not _reduced(reduction):
        return res
    out = expand_result(res, reduction)
    changes: dict[str, Any] = {}
    if res.controller_state is not None:
        changes["controller_state"] = _expander(reduction, controller.state_spaces())(
            res.controller_state)
    if res.pressure is not None:
        changes["pressure"] = _expander(reduction, (("well", reduction.wells.size),))(
            res.pressure)
    return replace(out, **changes)


def expand_stop(stop: Callable[..., str | None] | None, reduction: LoopReduction | None,
                controller: Any) -> Callable[..., str | None] | None:
    """A terminal monitor of the full loop (``stop(t, slip, u, v, z)``) applied to the folded
    run's states, expanded first (so that its message names the full loop's elements);
    ``stop`` itself when the loop was not folded."""
    if stop is None or not _reduced(reduction):
        return stop
    element = _element_expander(reduction)
    state = _expander(reduction, controller.state_spaces())

    def folded_stop(t: float, slip: NDArray, u: NDArray, v: NDArray, z: NDArray) -> str | None:
        return stop(t, element(slip), element(u), element(v), state(z))

    return folded_stop
