"""Perturbations that let a run tell a certified observer from an uncertified one (issue 21).

The embedded fault is exactly mirror symmetric (the left-right mirror commutes with K0, H0,
M0, W0 and sigma' to 1e-15) and the paper's run starts with xhat(0) = x(0): the antisymmetric
sliding modes that the paper's single averaged sensor cannot see are never excited.  Three
seeded, documented perturbations of the controlled experiment (docs/experiments.md):

* :func:`initial_estimate` -- an initial estimate error along the most weakly observed unstable
  sliding mode of the observer error (``passivity_cert.checks.sliding_observer.sliding_modes``,
  the PBH machinery of ``observer_sliding_detectable``): antisymmetric on the paper's fault;
* :func:`asymmetric_parameters` -- a seeded antisymmetric relative heterogeneity of sigma' and
  d_c that breaks the mirror symmetry by a given relative size;
* :func:`sensor_noise` -- seeded, band-limited noise on each sensor of ``observer.output``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiments.analysis import mirror_permutation
from passivity_cert.model.parameters import ParameterSet, apply_overrides, parameters_from_dict

__all__ = ["DEFAULT_NOISE_STD", "NOISE_PERIODS_S", "EstimateError", "asymmetric_parameters",
           "asymmetry_preconditions", "initial_estimate", "noise_std", "sensor_noise"]

DEFAULT_NOISE_STD = 1e-11
"""Standard deviation (m/s) of a sensor's slip-rate noise when the parameter set gives none:
0.3 mm/yr, the rate resolution of continuous GNSS over weeks (docs/experiments.md).  A
``noise_std`` of an ``[[observer.sensors]]`` entry overrides it, sensor by sensor."""

NOISE_PERIODS_S = (3600.0, 10 * 86400.0)
"""Shortest and longest period (s) of the band-limited sensor noise (one hour to ten days)."""

NOISE_TERMS = 24
"""Sinusoids per sensor in the band-limited noise (log-spaced periods, seeded phases)."""


@dataclass(frozen=True)
class EstimateError:
    """The initial observer error x~(0) = x(0) - xhat(0) of a perturbed run.

    Attributes
    ----------
    error : ndarray
        (3n,) x~ = (x~1, x~2, x~3) in shifted coordinates: slip and displacement errors equal
        (m), slip-rate error zero.
    size_m : float
        Its largest element slip error max |x~1| (m).
    growth_rate : float
        Growth rate (1/s) of the chosen unstable sliding mode of B(W0) (no gain).
    pbh_measure : float
        The mode's scale-free PBH measure ``||C_m e3|| / (||C_m|| ||e3||)`` for the sensors
        it was chosen with.
    antisymmetric_share : float or None
        ``||anti(e3)|| / ||e3||`` under the fault's mirror (None without a mirror).
    """

    error: NDArray[np.float64]
    size_m: float
    growth_rate: float
    pbh_measure: float
    antisymmetric_share: float | None

    def estimate(self) -> NDArray[np.float64]:
        """xhat(0) for a fault starting at x(0) = 0 (shifted): ``-error``."""
        return -self.error


def initial_estimate(params: ParameterSet, size_m: float,
                     sensors: ParameterSet | None = None) -> EstimateError:
    """An initial estimate error of ``size_m`` (m) along the most weakly observed unstable mode.

    The unstable modes of the open-loop sliding error B(W0) (eq. observer linearised at the
    onset slip, ``passivity_cert.checks.sliding_observer``) are ranked by their PBH measure
    for the sensors of ``sensors`` (default ``params``); the smallest is the most weakly
    observed (on the paper's fault and its averaged sensor: the antisymmetric 0.96 1/s mode,
    measure ~1e-15).  Its slip-rate shape e3 is scaled to ``max |x~1| = size_m`` and put
    into the slip and the displacement error alike, x~1 = x~2 = size_m e3 / max|e3|, with
    zero slip-rate error: the estimate starts at rest like the fault.  (The mode's own
    slip-rate part, lambda x~1, would make half of the estimates slide backward at t = 0:
    the mode is antisymmetric, and a backward estimate leaves the domain of Theorems 2-3 at
    once.)

    Parameters
    ----------
    params : ParameterSet
        The plant the modes are computed on (the nominal model and friction of the run).
    size_m : float
        max |x~1| (m), >= 0.
    sensors : ParameterSet or None
        The parameter set whose ``observer.output`` ranks the modes (e.g. the paper's design,
        so that two designs start from the same error); default ``params``.
    """
    from passivity_cert.checks.sliding_observer import sliding_modes

    if not size_m >= 0:
        raise ValueError(f"initial_estimate_error: expected a size >= 0 (m), got {size_m!r}")
    ranked = sliding_modes(params if sensors is None else sensors)
    if not ranked.eigenvalues.size:
        raise ValueError("initial_estimate_error: B(W0) has no unstable sliding mode")
    j = int(np.argmin(ranked.velocity_measure))
    shape = ranked.shapes[:, j]
    x1 = size_m * shape / np.max(np.abs(shape))
    try:
        mirror = mirror_permutation(params)
        share = float(np.linalg.norm(0.5 * (shape - shape[mirror])) / np.linalg.norm(shape))
    except ValueError:
        share = None
    return EstimateError(np.concatenate([x1, x1, np.zeros_like(x1)]), float(size_m),
                         float(ranked.eigenvalues[j].real),
                         float(ranked.velocity_measure[j]), share)


def asymmetry_preconditions(params: ParameterSet, size: float) -> NDArray[np.int64] | None:
    """What :func:`asymmetric_parameters` needs of ``params`` and ``size``, checked without
    building the perturbed set: the mirror permutation, None for ``size = 0``.

    Raises
    ------
    ValueError
        For a size outside [0, 1), a set changed behind its document, a friction law without
        ``d_c``, or a set without mirror geometry.
    """
    if not 0.0 <= size < 1.0:
        raise ValueError(f"asymmetry: expected a relative size in [0, 1), got {size!r}")
    if size == 0.0:
        return None
    stale = _stale_field(params)
    if stale is not None:
        raise ValueError(f"asymmetry: the parameter set's {stale} differs from its document "
                         f"(params.raw), from which the perturbed set is built: change a set "
                         f"through its document (apply_overrides, parameters_from_dict, or "
                         f"--param), not dataclasses.replace")
    if not hasattr(params.friction, "d_c"):
        raise ValueError(f"asymmetry: the friction law {type(params.friction).__name__} has no "
                         f"d_c to perturb")
    return mirror_permutation(params)


def asymmetric_parameters(params: ParameterSet, size: float, seed: int) -> ParameterSet:
    """``params`` with a seeded antisymmetric relative heterogeneity of sigma' and d_c.

    ``sigma'_i -> sigma'_i (1 + size a_i)`` and ``d_c,i -> d_c,i (1 + size b_i)`` with a, b
    independent random fields (``numpy.random.default_rng(seed)``, standard normal), each made
    antisymmetric under the mirror, ``a_mirror(i) = -a_i``, and scaled to ``max |a| = 1``.  On
    a mirror-symmetric fault the relative mirror difference ``(s_i - s_m(i)) / (s_i + s_m(i))``
    is then ``size a_i``: the mirror is broken by exactly ``size`` at its worst pair.  Only the
    antisymmetric part is drawn: a symmetric heterogeneity commutes with the mirror and leaves
    the antisymmetric modes unseen by a symmetric sensor.  The stiffness and the rest of the
    set are kept; the perturbed values are written into ``friction.normal_stress`` and
    ``friction.d_c`` of the set (the model of the observer and the controller knows them).

    Parameters
    ----------
    params : ParameterSet
        A generated or explicit set with element geometry and a friction law with ``d_c``.
    size : float
        Relative size in [0, 1).
    seed : int
        Seed of the two random fields.
    """
    mirror = asymmetry_preconditions(params, size)
    if mirror is None:
        return params
    rng = np.random.default_rng(seed)
    fields = []
    for _ in range(2):
        draw = rng.standard_normal(params.n)
        anti = 0.5 * (draw - draw[mirror])
        fields.append(anti / np.max(np.abs(anti)))
    d_c = np.broadcast_to(np.asarray(params.friction.d_c, dtype=float), (params.n,))
    raw = apply_overrides(params.raw, {
        "friction.normal_stress": (params.normal_stress * (1.0 + size * fields[0])).tolist(),
        "friction.d_c": (d_c * (1.0 + size * fields[1])).tolist(),
        "name": f"{params.name}+asymmetry{size:g}/seed{seed}"})
    return parameters_from_dict(raw, params.source)


def _same(a: Any, b: Any) -> bool:
    """Exact equality of parameter values: arrays, dataclasses and sequences of them."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is not None and b is not None and np.array_equal(a, b)
    if dataclasses.is_dataclass(a) and type(a) is type(b):
        return all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def _stale_field(params: ParameterSet) -> str | None:
    """The first field of ``params`` that the set its own document gives does not have."""
    base = parameters_from_dict(params.raw, params.source)
    for f in dataclasses.fields(params):
        if f.name not in ("raw", "source") and not _same(getattr(params, f.name),
                                                         getattr(base, f.name)):
            return f.name
    return None


def noise_std(params: ParameterSet) -> NDArray[np.float64]:
    """(m,) noise standard deviation per sensor, in the units of its row of C_m.

    ``ParameterSet.output_noise`` (the ``noise_std`` of each ``[[observer.sensors]]`` entry)
    where the parameter set gives it, else :data:`DEFAULT_NOISE_STD` (m/s).
    """
    std = np.full(params.m, DEFAULT_NOISE_STD)
    given = getattr(params, "output_noise", None)
    if given is not None:
        given = np.asarray(given, dtype=float)
        std = np.where(np.isfinite(given) & (given > 0), given, std)
    return std


def sensor_noise(std: NDArray[np.float64], seed: int
                 ) -> Callable[[float], NDArray[np.float64]]:
    """Seeded band-limited noise ``t -> (m,)`` of standard deviation ``std`` per sensor.

    A sum of :data:`NOISE_TERMS` cosines per sensor with log-spaced periods in
    :data:`NOISE_PERIODS_S` and seeded phases, amplitude ``std sqrt(2 / NOISE_TERMS)``
    (variance ``std^2`` over long times).  A deterministic, smooth function of t: a rejected
    and repeated step sees the same noise, and the step control need not resolve jumps.
    """
    std = np.asarray(std, dtype=float)
    rng = np.random.default_rng(seed)
    omega = 2 * np.pi / np.geomspace(*NOISE_PERIODS_S, NOISE_TERMS)
    phase = rng.uniform(0.0, 2 * np.pi, size=(std.size, NOISE_TERMS))
    amplitude = std * np.sqrt(2.0 / NOISE_TERMS)

    def noise(t: float) -> NDArray[np.float64]:
        return amplitude * np.sum(np.cos(omega[None, :] * t + phase), axis=1)

    return noise
