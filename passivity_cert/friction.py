"""Friction laws: the coefficient mu(delta) of eq. (Coulomb), one definition shared by both halves.

Each law gives, per element, the kinetic coefficient ``mu(slip)`` used while an element slips
(eq. Fr, first branch), its slope ``slope(slip)``, and the static coefficient ``mu_static(slip)``
that sets the threshold F_s = mu_static A (sigma - p) while the element is stuck (eq. Fr,
second and third branches).  Parameters may be scalars or arrays of length n (one value per
element); every method broadcasts against the slip array.

The certificate engine uses the law-level bounds (``mu_lower_bound``, ``slope_lower_bound``)
for assumptions A4 and A5; the simulator uses ``mu``/``slope``/``mu_static`` in its right-hand
side and event functions.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Coulomb",
    "FrictionLaw",
    "FrictionLawError",
    "LinearSlipWeakening",
    "SlipWeakening",
    "StaticKinetic",
]


def _as_param(value: ArrayLike) -> float | NDArray[np.float64]:
    """Store a law parameter as a float or a read-only float array."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr)
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


class FrictionLawError(ValueError):
    """A friction law that no physical interface has, or that cannot be evaluated reliably.

    ``key`` names the offending parameter of the law (e.g. ``"dmu"``); the loader reports it
    as ``friction.<key>``.
    """

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


class FrictionLaw(ABC):
    """A rate-independent friction coefficient mu(delta) >= 0 of the accumulated slip delta >= 0."""

    name: ClassVar[str]

    def check_physical(self, initial_slip: ArrayLike, *,
                       allow_strengthening: bool = False) -> None:
        """Refuse a law that is not physical on [delta_0, infinity) (``FrictionLawError``).

        Parameters
        ----------
        initial_slip : array_like
            delta_0 per element: the law is used for delta >= delta_0.
        allow_strengthening : bool
            Accept a coefficient that grows with the slip (``friction.allow_strengthening``).
        """
        lower = np.asarray(self.mu_lower_bound(), dtype=float)
        if not np.all(lower > 0):
            raise FrictionLawError("law", f"the coefficient of law {self.name!r} reaches "
                                          f"{float(np.min(lower)):g} <= 0 for some slip")

    @abstractmethod
    def mu(self, slip: ArrayLike) -> NDArray[np.float64]:
        """Kinetic coefficient while slipping, at accumulated slip ``slip`` (m)."""

    @abstractmethod
    def slope(self, slip: ArrayLike) -> NDArray[np.float64]:
        """Derivative d mu / d delta (1/m) of the kinetic coefficient."""

    def mu_static(self, slip: ArrayLike) -> NDArray[np.float64]:
        """Static coefficient: the stick threshold is F_s = mu_static A (sigma - p)."""
        return self.mu(slip)

    @abstractmethod
    def mu_lower_bound(self) -> NDArray[np.float64] | float:
        """inf over delta >= 0 of the kinetic coefficient (per element), used by A4."""

    @abstractmethod
    def slope_lower_bound(self) -> NDArray[np.float64] | float:
        """inf over delta >= 0 of d mu / d delta (<= 0 for weakening laws), used by A5."""

    def static_drop(self) -> NDArray[np.float64] | float:
        """Jump mu_static(delta) - mu(delta) at the onset of slip (0 for continuous laws)."""
        return 0.0

    def parameters(self) -> dict[str, float | list[float]]:
        """The law's parameters as plain numbers (for reports and export)."""
        out: dict[str, float | list[float]] = {}
        for key, value in vars(self).items():
            out[key] = value.tolist() if isinstance(value, np.ndarray) else value
        return out


@dataclass(frozen=True)
class Coulomb(FrictionLaw):
    """Constant coefficient: mu(delta) = mu."""

    mu0: float | NDArray[np.float64]
    name: ClassVar[str] = "coulomb"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mu0", _as_param(self.mu0))

    def mu(self, slip: ArrayLike) -> NDArray[np.float64]:
        return np.broadcast_to(self.mu0, np.shape(slip)).astype(float)

    def slope(self, slip: ArrayLike) -> NDArray[np.float64]:
        return np.zeros(np.broadcast_shapes(np.shape(slip), np.shape(self.mu0)))

    def mu_lower_bound(self) -> NDArray[np.float64] | float:
        return self.mu0

    def slope_lower_bound(self) -> NDArray[np.float64] | float:
        return 0.0


@dataclass(frozen=True)
class StaticKinetic(FrictionLaw):
    """Static coefficient mu_s at stick, kinetic mu_k < mu_s while slipping."""

    mu_s: float | NDArray[np.float64]
    mu_k: float | NDArray[np.float64]
    name: ClassVar[str] = "static_kinetic"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mu_s", _as_param(self.mu_s))
        object.__setattr__(self, "mu_k", _as_param(self.mu_k))

    def mu(self, slip: ArrayLike) -> NDArray[np.float64]:
        return np.broadcast_to(self.mu_k, np.shape(slip)).astype(float)

    def slope(self, slip: ArrayLike) -> NDArray[np.float64]:
        return np.zeros(np.broadcast_shapes(np.shape(slip), np.shape(self.mu_k)))

    def mu_static(self, slip: ArrayLike) -> NDArray[np.float64]:
        return np.broadcast_to(self.mu_s, np.shape(slip)).astype(float)

    def mu_lower_bound(self) -> NDArray[np.float64] | float:
        return np.minimum(self.mu_k, self.mu_s)

    def slope_lower_bound(self) -> NDArray[np.float64] | float:
        return 0.0

    def static_drop(self) -> NDArray[np.float64] | float:
        return np.asarray(self.mu_s) - np.asarray(self.mu_k)


@dataclass(frozen=True)
class SlipWeakening(FrictionLaw):
    """Exponential slip weakening of Section 6: mu(delta) = mu_res - dmu exp(-delta / d_c).

    With ``dmu < 0`` the coefficient falls from ``mu_res - dmu`` at delta = 0 to ``mu_res``
    (the paper's sign convention: Delta mu = mu_res - mu_max < 0).
    """

    mu_res: float | NDArray[np.float64]
    dmu: float | NDArray[np.float64]
    d_c: float | NDArray[np.float64]
    name: ClassVar[str] = "slip_weakening"

    def __post_init__(self) -> None:
        for key in ("mu_res", "dmu", "d_c"):
            object.__setattr__(self, key, _as_param(getattr(self, key)))

    def mu(self, slip: ArrayLike) -> NDArray[np.float64]:
        return self.mu_res - self.dmu * np.exp(-np.asarray(slip, dtype=float) / self.d_c)

    def slope(self, slip: ArrayLike) -> NDArray[np.float64]:
        return (self.dmu / self.d_c) * np.exp(-np.asarray(slip, dtype=float) / self.d_c)

    def mu_lower_bound(self) -> NDArray[np.float64] | float:
        return np.minimum(self.mu_res, np.asarray(self.mu_res) - np.asarray(self.dmu))

    def slope_lower_bound(self) -> NDArray[np.float64] | float:
        return np.minimum(np.asarray(self.dmu) / np.asarray(self.d_c), 0.0)


@dataclass(frozen=True)
class LinearSlipWeakening(FrictionLaw):
    """Linear slip weakening: mu falls linearly from mu_s to mu_d over the slip D_c, then stays."""

    mu_s: float | NDArray[np.float64]
    mu_d: float | NDArray[np.float64]
    d_c: float | NDArray[np.float64]
    name: ClassVar[str] = "linear_slip_weakening"

    def __post_init__(self) -> None:
        for key in ("mu_s", "mu_d", "d_c"):
            object.__setattr__(self, key, _as_param(getattr(self, key)))

    def mu(self, slip: ArrayLike) -> NDArray[np.float64]:
        frac = np.minimum(np.asarray(slip, dtype=float) / self.d_c, 1.0)
        return self.mu_s - (np.asarray(self.mu_s) - self.mu_d) * frac

    def slope(self, slip: ArrayLike) -> NDArray[np.float64]:
        slope = -(np.asarray(self.mu_s) - self.mu_d) / self.d_c
        return np.where(np.asarray(slip, dtype=float) < self.d_c, slope, 0.0)

    def mu_lower_bound(self) -> NDArray[np.float64] | float:
        return np.minimum(self.mu_s, self.mu_d)

    def slope_lower_bound(self) -> NDArray[np.float64] | float:
        return np.minimum(-(np.asarray(self.mu_s) - np.asarray(self.mu_d)) / self.d_c, 0.0)


LAWS: dict[str, type[FrictionLaw]] = {
    cls.name: cls for cls in (Coulomb, StaticKinetic, SlipWeakening, LinearSlipWeakening)
}
