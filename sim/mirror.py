"""The along-strike mirror: an uncontrolled run on a mirror-symmetric fault, on half the elements.

On a uniform planar grid the half-space kernel depends on |ix - jx| only (``docs/operators.md``),
so K^or commutes with the along-strike mirror P (element ``ix + iz nx`` -> ``(nx - 1 - ix) +
iz nx``), and so does every function of it, e.g. the damping H^or = 2 zeta sqrt(m) K^(1/2) of
eq. (Fe).  With M, the friction law, sigma' and A equal on mirror pairs, P maps solutions of
eq. (original) to solutions.  A start state with P x0 = x0 (the earthquake's u(0) =
(1 + 1e-5) u*: u* solves K^or u* = F_s*, which is mirror symmetric) then stays symmetric, and
the symmetric solution is that of the *folded* system on one element of each mirror pair
(the representatives R, partners P R):

    M_R = M[R, R] + M[R, PR],  K_R = K[R, R] + K[R, PR],  H_R = H[R, R] + H[R, PR],

the same friction, sigma' and A on R.  K_R and H_R are symmetric (P K P = K) and positive
definite (the restriction of K to the symmetric subspace), and every energy term of the full
system is twice that of the folded one (u^T K u = 2 u_R^T K_R u_R for u = P u).  A product with
K_R reads 1/4 of K's entries, and the mirror pairs' simultaneous transitions are one event.

The folded run is the full run's symmetric solution, not an approximation of it; the full
run differs from it only by rounding, which breaks the symmetry at ~1e-16 relative and which the
slip-weakening instability amplifies no faster than the 1e-5 perturbation that starts the
earthquake.  ``mirror_reduction`` checks the symmetry of the system and of the start state (to
``tolerance`` relative, since sqrtm / solves leave rounding-level asymmetry) and refuses
otherwise; an element on the mirror axis (odd nx) is not folded (such grids are refused).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from passivity_cert.model.mirror import mirror_partner
from sim.result import PeakRate, SimulationResult
from sim.system import FrictionSystem

__all__ = ["Fold", "MirrorReduction", "expand_result", "mirror_partner", "mirror_reduction",
           "relative_deviation", "simulate_mirrored"]

TOLERANCE = 1e-10
"""Largest relative deviation from mirror symmetry (max |P A P - A| / max |A|) accepted."""


@dataclass(frozen=True)
class MirrorReduction:
    """The folded system of a mirror-symmetric one (module docstring).

    Attributes
    ----------
    status : "reduced" or "refused"
    reason : why refused ("" when reduced)
    representatives : (n/2,) element indices R (the smaller index of each pair)
    partner : (n,) the mirror permutation P
    system : the folded FrictionSystem on R (None when refused)
    x0 : the folded start state (slip, displacement, velocity) on R (None when refused)
    asymmetry : the largest relative deviation from symmetry measured (margin: ``tolerance``
        minus it)
    tolerance : the accepted deviation
    method : how the symmetry was checked
    """

    status: str
    reason: str
    representatives: NDArray
    partner: NDArray
    system: FrictionSystem | None
    x0: tuple[NDArray, NDArray, NDArray] | None
    asymmetry: float
    tolerance: float
    method: str = "max |P A P - A| / max |A| for M, K, H; the same for the element vectors and x0"

    @property
    def margin(self) -> float:
        """``tolerance - asymmetry`` (positive when reduced)."""
        return self.tolerance - self.asymmetry


def relative_deviation(a: NDArray, b: NDArray) -> float:
    """max |a - b| / max |a| (0 for a = 0): the deviation of ``b`` (a mirrored) from ``a``."""
    scale = float(np.max(np.abs(a), initial=0.0))
    return 0.0 if scale == 0.0 else float(np.max(np.abs(a - b))) / scale


def mirror_reduction(system: FrictionSystem, x0: tuple[ArrayLike, ArrayLike, ArrayLike],
                     partner: NDArray, *, tolerance: float = TOLERANCE) -> MirrorReduction:
    """Fold ``system`` and ``x0`` onto one element of each mirror pair (module docstring).

    The run is uncontrolled (zero pressure), so the folded system has no pressure input.
    Refused (``status="refused"`` with the reason) for a system with an external force, or
    when M, K, H, the friction parameters, sigma', A or x0 deviate from the mirror symmetry
    by more than ``tolerance`` (relative, max norm).
    """
    n = system.n
    p = np.asarray(partner, dtype=int)
    rep = np.flatnonzero(np.arange(n) < p)
    refuse = {"status": "refused", "representatives": rep, "partner": p, "system": None,
              "x0": None, "tolerance": tolerance}
    if system.external_force is not None:
        return MirrorReduction(reason="the system has an external force", asymmetry=np.inf,
                               **refuse)
    x0 = tuple(np.broadcast_to(np.asarray(part, dtype=float), (n,)) for part in x0)
    vectors = {"normal_stress": system.normal_stress, "area": system.area,
               **{f"friction.{k}": v for k, v in system.friction.parameter_columns(n).items()},
               "x0.slip": x0[0], "x0.displacement": x0[1], "x0.velocity": x0[2]}
    deviations = {key: relative_deviation(v, v[p]) for key, v in vectors.items()}
    for key in ("mass", "stiffness", "viscosity"):
        a = getattr(system, key)
        deviations[key] = relative_deviation(a, a[np.ix_(p, p)])
    worst = max(deviations, key=deviations.get)  # type: ignore[arg-type]
    if deviations[worst] > tolerance:
        return MirrorReduction(reason=f"{worst} is not mirror symmetric (relative deviation "
                                      f"{deviations[worst]:.3g} > {tolerance:.3g})",
                               asymmetry=deviations[worst], **refuse)
    pr = p[rep]

    def fold(a: NDArray) -> NDArray:
        folded = a[np.ix_(rep, rep)] + a[np.ix_(rep, pr)]
        return 0.5 * (folded + folded.T)

    law = type(system.friction)(**{k: np.array(v[rep]) for k, v in
                                   system.friction.parameter_columns(n).items()})
    reduced = FrictionSystem(mass=fold(system.mass), stiffness=fold(system.stiffness),
                             viscosity=fold(system.viscosity), friction=law,
                             normal_stress=system.normal_stress[rep], area=system.area[rep],
                             name=f"{system.name} (mirror folded)".strip())
    half = tuple(0.5 * (part[rep] + part[pr]) for part in x0)
    return MirrorReduction(status="reduced", reason="", representatives=rep, partner=p,
                           system=reduced, x0=half, asymmetry=deviations[worst],
                           tolerance=tolerance)


class Fold(Protocol):
    """A fold onto the representatives: ``MirrorReduction``, ``sim.mirror_loop.LoopReduction``."""

    representatives: NDArray
    partner: NDArray


def expand_result(res: SimulationResult, reduction: Fold) -> SimulationResult:
    """The full system's result from the folded run's: states on both elements of each pair,
    each folded event as the pair's two events, energies doubled (module docstring)."""
    rep, pr = reduction.representatives, reduction.partner[reduction.representatives]
    n = reduction.partner.size

    def rows(a: NDArray, dtype: Any = float) -> NDArray:
        out = np.empty((a.shape[0], n), dtype=dtype)
        out[:, rep] = a
        out[:, pr] = a
        return out

    events = tuple(replace(ev, element=int(index[ev.element]))
                   for ev in res.events for index in (rep, pr))
    events = tuple(sorted(events, key=lambda ev: ev.time))
    counters = dict(res.counters, events=len(events), mirror_pairs=rep.size)
    peak = res.peak_slip_rate
    if peak is not None:
        peak = PeakRate(peak.value, peak.time, int(rep[peak.element]))
    return replace(res, slip=rows(res.slip), displacement=rows(res.displacement),
                   velocity=rows(res.velocity), modes=rows(res.modes, np.int8),
                   events=events, energy={k: 2.0 * v for k, v in res.energy.items()},
                   counters=counters, peak_slip_rate=peak,
                   message=(res.message + " " if res.message else "")
                   + f"(mirror folded: {rep.size} pairs)")


def simulate_mirrored(system: FrictionSystem, t_span: tuple[float, float],
                      x0: tuple[ArrayLike, ArrayLike, ArrayLike], partner: NDArray | None,
                      **options: Any) -> tuple[SimulationResult, MirrorReduction | None]:
    """The event-driven run of ``system`` from ``x0`` (no controller), folded when the mirror
    ``partner`` applies (``mirror_reduction``), else on the full system.

    Returns the full system's result and the reduction (None without a partner; a refused one
    says why the full system was run).
    """
    from sim.events import integrate

    reduction = None if partner is None else mirror_reduction(system, x0, partner)
    if reduction is None or reduction.status != "reduced":
        return integrate(system, t_span, x0, **options), reduction
    assert reduction.system is not None and reduction.x0 is not None
    res = integrate(reduction.system, t_span, reduction.x0, **options)
    return expand_result(res, reduction), reduction


def folded_plant(fault: Any, friction: Any, initial_slip: float = 0.0,
                 perturbation: float = 1e-5) -> MirrorReduction:
    """The reduction of a :class:`passivity_cert.model.folded.FoldedFault` (built folded, no
    n x n array) with the friction law ``friction`` (scalar or per-element parameters of the
    full fault) and the start of the earthquake: delta = ``initial_slip``, u(0) =
    (1 + ``perturbation``) u* with -K_R u*_R = F_s*_R (every element at its threshold), v = 0.
    """
    rep = fault.representatives
    r = rep.size
    law = type(friction)(**{k: np.array(v[rep]) for k, v in
                            friction.parameter_columns(fault.n).items()})
    system = FrictionSystem(mass=fault.mass * np.eye(r), stiffness=fault.stiffness,
                            viscosity=fault.viscosity, friction=law,
                            normal_stress=fault.normal_stress, name="folded fault")
    delta = np.full(r, float(initial_slip))
    threshold = law.mu_static(delta) * system.area * system.normal_stress
    u_star = -np.linalg.solve(system.stiffness, threshold)
    return MirrorReduction(status="reduced", reason="", representatives=rep,
                           partner=fault.partner, system=system,
                           x0=(delta, (1.0 + perturbation) * u_star, np.zeros(r)),
                           asymmetry=0.0, tolerance=TOLERANCE,
                           method="folded by construction from the generating blocks "
                                  "(passivity_cert.model.folded)")
