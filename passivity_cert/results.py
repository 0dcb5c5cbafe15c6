"""Immutable result objects: one ``Check`` per condition, one ``Certificate`` per parameter set."""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["Certificate", "Check", "Margin", "PlausibilityNote", "Status", "jsonable"]


class Status(enum.StrEnum):
    """Verdict of a check. Only ``PASS`` certifies; what the solver could not prove is ``FAIL``."""

    PASS = "pass"
    FAIL = "fail"


@dataclass(frozen=True)
class Margin:
    """Distance from the boundary of a condition.

    ``absolute`` is in the condition's own units (``units``); ``relative`` is the same distance
    divided by the size of the bound, so that 0.1 means "10 % away from failing".  Positive means
    satisfied, negative violated.
    """

    absolute: float
    relative: float
    units: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"absolute": jsonable(self.absolute), "relative": jsonable(self.relative),
                "units": self.units}


@dataclass(frozen=True)
class Check:
    """The verdict on one condition of the paper.

    Parameters
    ----------
    id : str
        Stable identifier, e.g. ``"A5_sector"`` or ``"observer_hurwitz"``.
    status : Status
        ``PASS`` only when the condition was verified (after the solver, with rounding bounded).
    margin : Margin
        How far from the boundary.
    method : str
        How the verdict was reached (e.g. ``"Rump Cholesky test, c = 3.1e-13"``).
    detail : str
        One human sentence with the numbers behind the verdict.
    witness : dict or None
        On failure, what breaks the condition (a state, an eigenvector, an entry).
    values : dict
        Extra numbers a user may want (tightest constants, decay rate, ...).
    """

    id: str
    status: Status
    margin: Margin
    method: str
    detail: str
    witness: dict[str, Any] | None = None
    values: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.status is Status.PASS

    @classmethod
    def not_evaluated(cls, check_id: str, needs: str, because: str, *, units: str = "",
                      witness: Mapping[str, Any] | None = None) -> Check:
        """A failure for a check that cannot be evaluated: an input it relies on is not valid.

        Parameters
        ----------
        check_id : str
            The check that was not evaluated.
        needs : str
            What it needs, e.g. ``"M > 0"``.
        because : str
            Why that does not hold, e.g. ``"A2_mass_spd failed"``.
        units : str
            Units of the check's margin.
        witness : mapping or None
            Further context (default: ``{"needs": needs}``).

        Returns
        -------
        Check
            Status ``FAIL``, margin -inf (never a pass), method ``"not evaluated"`` and the
            detail ``"not evaluated: needs <needs> (<because>)"``.
        """
        return cls(id=check_id, status=Status.FAIL, margin=Margin(-math.inf, -math.inf, units),
                   method="not evaluated", detail=f"not evaluated: needs {needs} ({because})",
                   witness=dict(witness) if witness is not None else {"needs": needs})

    @classmethod
    def not_available(cls, check_id: str, n: int, reason: str, *, units: str = "") -> Check:
        """A failure for a check whose method does not run at this size (never a pass).

        Detail ``"not available at n = <n>: <reason>"``, margin -inf, witness
        ``{"n": n, "not_available": reason}``.
        """
        return cls(id=check_id, status=Status.FAIL, margin=Margin(-math.inf, -math.inf, units),
                   method="not available at this size",
                   detail=f"not available at n = {n}: {reason}",
                   witness={"n": n, "not_available": reason})

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "status": self.status.value,
            "margin": self.margin.to_dict(),
            "method": self.method,
            "detail": self.detail,
            "witness": jsonable(self.witness),
            "values": jsonable(self.values),
        }


@dataclass(frozen=True)
class PlausibilityNote:
    """A number far outside its expected scale (:mod:`passivity_cert.plausibility`): the
    parameter-file key, its value, the scale, the text.  Never part of a verdict."""

    key: str
    value: float
    expected: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.key, "value": jsonable(self.value), "expected": self.expected,
                "message": self.message, "affects_verdict": False}


@dataclass(frozen=True)
class Certificate:
    """All checks of one parameter set; ``certified`` only when every check passes.

    ``source`` is where the parameters came from (the file, or the embedded set's name),
    ``overrides`` the entries replaced on top of it (``--param SECTION.KEY=VALUE``),
    ``notes`` the plausibility notes on its numbers, which no verdict depends on, and
    ``operator`` the operator K_s was built with, why and how accurately
    (``OperatorChoice.to_dict()`` of :mod:`passivity_cert.model.operator_base`; None when
    not known).
    """

    name: str
    checks: tuple[Check, ...]
    timing_s: dict[str, float]
    source: str | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[PlausibilityNote, ...] = ()
    operator: Mapping[str, Any] | None = None

    @property
    def certified(self) -> bool:
        return all(check.passed for check in self.checks)

    @property
    def failed(self) -> tuple[Check, ...]:
        return tuple(check for check in self.checks if not check.passed)

    def __getitem__(self, check_id: str) -> Check:
        for check in self.checks:
            if check.id == check_id:
                return check
        raise KeyError(check_id)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "source": self.source,
            "overrides": jsonable(dict(self.overrides)),
            "operator": jsonable(self.operator),
            "certified": self.certified,
            "checks": [check.to_dict() for check in self.checks],
            "timing_s": jsonable(self.timing_s),
            "notes": [note.to_dict() for note in self.notes],
        }

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)


def jsonable(value: Any, *, nonfinite: str = "string") -> Any:
    """Plain-JSON form of numpy scalars/arrays, enums, paths and nested containers.

    ``nonfinite="string"`` writes +-inf as ``"inf"``/``"-inf"`` and NaN as ``None``;
    ``nonfinite="null"`` writes every non-finite float as ``None``.
    """
    if nonfinite not in ("string", "null"):
        raise ValueError(f"nonfinite: expected 'string' or 'null', got {nonfinite!r}")
    if isinstance(value, Mapping):
        return {str(k): jsonable(v, nonfinite=nonfinite) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v, nonfinite=nonfinite) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), nonfinite=nonfinite)
    if isinstance(value, np.generic):
        return jsonable(value.item(), nonfinite=nonfinite)
    if isinstance(value, float) and not np.isfinite(value):
        if np.isnan(value) or nonfinite == "null":
            return None
        return "inf" if value > 0 else "-inf"
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, PurePath):
        return str(value)
    return value
