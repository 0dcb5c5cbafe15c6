"""Floating-point overflow inside a check's own arithmetic, reported as a failure.

Extreme but finite inputs (``L1 = 1e308``, ``epsilon = 1e-300``, ``d_c = 1e-320``, ...) make an
intermediate matrix of a check overflow to inf or NaN.  Nothing is proved from such a matrix:
the check fails (not proved) naming the quantity that overflowed, never raises.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from passivity_cert.results import Check, Margin, Status

__all__ = ["OVERFLOW_METHOD", "Overflow", "all_finite", "finite_or_raise", "first_nonfinite",
           "overflow_failure"]

OVERFLOW_METHOD = "overflow check (floating point)"


def all_finite(*arrays: Any) -> bool:
    """Whether every entry of every array (None skipped) is finite."""
    return all(a is None or bool(np.all(np.isfinite(a))) for a in arrays)


class Overflow(Exception):
    """A quantity formed at the parameter value ``s`` (e.g. ``matrix(s)`` of a segment proof)
    has an inf or NaN entry; ``what`` names it."""

    def __init__(self, s: float, what: str) -> None:
        super().__init__(what)
        self.s, self.what = s, what


def finite_or_raise(s: float, what: str, *arrays: Any) -> None:
    """Raise :class:`Overflow` when an entry of ``arrays`` (None skipped) is not finite."""
    if not all_finite(*arrays):
        raise Overflow(s, what)


def first_nonfinite(quantities: Iterable[tuple[str, Callable[[], Any]]]) -> str | None:
    """The name of the first quantity whose value (a thunk returning an array, an
    ``EnclosedMatrix``, or a tuple of them) has an inf or NaN entry; None when all are finite."""
    for name, compute in quantities:
        value = compute()
        parts = value if isinstance(value, tuple) else (value,)
        arrays = []
        for part in parts:
            if hasattr(part, "value") and hasattr(part, "radius"):
                arrays += [part.value, part.radius]
            else:
                arrays.append(part)
        with np.errstate(all="ignore"):
            if not all_finite(*arrays):
                return name
    return None


def overflow_failure(check_id: str, quantity: str, units: str, *,
                     values: dict[str, Any] | None = None,
                     witness: dict[str, Any] | None = None) -> Check:
    """The failed (not proved) check whose ``quantity`` overflowed to inf or NaN."""
    return Check(id=check_id, status=Status.FAIL, margin=Margin(-math.inf, -math.inf, units),
                 method=OVERFLOW_METHOD,
                 detail=(f"not proved: the computation overflowed: {quantity} is not finite "
                         f"in floating point (an inf or NaN entry: inputs too extreme); "
                         f"nothing certified"),
                 witness={"overflow": quantity, **(witness or {})},
                 values=dict(values or {}))
