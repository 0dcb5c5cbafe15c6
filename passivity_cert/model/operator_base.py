"""What every operator of the fault's K_s shares: the kinds, the accuracy statement, the
statement of the choice made (:class:`OperatorChoice`), the memory guard
(:mod:`passivity_cert.model.operators` builds and chooses the operators)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from passivity_cert.model.errors import ParameterError

__all__ = ["AUTO", "DENSE", "EXACT", "FFT", "HMATRIX", "OPERATOR_CHOICES", "UNIT_ROUNDOFF",
           "Accuracy", "OperatorChoice", "available_memory", "format_bytes", "require_memory_bytes"]

DENSE, FFT, HMATRIX, AUTO = "dense", "fft", "hmatrix", "auto"
OPERATOR_CHOICES = (AUTO, DENSE, FFT, HMATRIX)
UNIT_ROUNDOFF = 2.0**-53


@dataclass(frozen=True)
class Accuracy:
    """How an operator's products relate to the exact collocation matrix.

    Attributes
    ----------
    method : str
        ``"exact"`` (dense, or block Toeplitz: the same numbers, products up to rounding) or
        ``"aca"`` (adaptive cross approximation of the far field).
    tolerance : float
        0 for exact operators; the ACA target: each admissible block stops when its last
        rank-one term has Frobenius norm below ``tolerance`` times the block's share of an
        estimate of ||K_s||_F (so the far-field error is about ``tolerance`` ||K_s||_F).
    probe_error : float or None
        A-posteriori estimate: max over random probe rows i and vectors x of
        |(K x)_i - (K_H x)_i| / (|K_i| |x|) against exact cutde rows (``None`` if not measured;
        0 for exact operators).  An estimate on samples, not a bound.
    statement : str
        The accuracy in words, for summaries and certificates.
    """

    method: str
    tolerance: float
    probe_error: float | None
    statement: str


EXACT = Accuracy("exact", 0.0, 0.0, "exact entries; products to floating-point rounding")


@dataclass(frozen=True)
class OperatorChoice:
    """The operator K_s of a parameter set was built with, why, and how accurate it is.

    Every summary and certificate states it (:attr:`statement`, :meth:`to_dict`;
    ``docs/operators.md``).

    Attributes
    ----------
    kind : str
        ``"dense"``, ``"fft"`` or ``"hmatrix"``: how K^or = G f K_s (eq. Fe) was built.
    requested : str
        What was asked (``fault.operator`` or ``--set operator``): a kind or ``"auto"``.
    reason : str
        Why this kind, e.g. ``"auto: n = 100 <= 2500"`` or ``"explicit plant.stiffness"``.
    accuracy : Accuracy
        The built operator's accuracy (:data:`EXACT` for dense and block Toeplitz).
    """

    kind: str
    requested: str
    reason: str
    accuracy: Accuracy = EXACT

    @property
    def exact(self) -> bool:
        """Whether K_s has the exact entries of the collocation matrix (not an ACA)."""
        return self.accuracy.method == EXACT.method

    @property
    def statement(self) -> str:
        """``kind (reason)``, then the accuracy statement when the operator is not exact."""
        text = f"{self.kind} ({self.reason})"
        return text if self.exact else f"{text}; {self.accuracy.statement}"

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: kind, requested, reason, exact, accuracy, statement."""
        return {"kind": self.kind, "requested": self.requested, "reason": self.reason,
                "exact": self.exact,
                "accuracy": {"method": self.accuracy.method,
                             "tolerance": self.accuracy.tolerance,
                             "probe_error": self.accuracy.probe_error,
                             "statement": self.accuracy.statement},
                "statement": self.statement}


def available_memory(meminfo: str | Path = "/proc/meminfo") -> int | None:
    """MemAvailable (else MemTotal) of ``/proc/meminfo`` in bytes; ``None`` if unreadable."""
    try:
        text = Path(meminfo).read_text()
    except OSError:
        return None
    values = {}
    for line in text.splitlines():
        name, _, rest = line.partition(":")
        parts = rest.split()
        if parts and parts[0].isdigit():
            values[name.strip()] = int(parts[0]) * 1024
    return values.get("MemAvailable", values.get("MemTotal"))


def format_bytes(nbytes: float) -> str:
    """``nbytes`` in GB with three significant digits."""
    return f"{nbytes / 1e9:.3g} GB"


def require_memory_bytes(nbytes: int, what: str, key: str,
                         available: int | None = None) -> None:
    """Raise ``ParameterError(key)`` if ``nbytes`` exceed the memory available."""
    free = available_memory() if available is None else available
    if free is not None and nbytes > free:
        raise ParameterError(key, f"{what} needs about {format_bytes(nbytes)}, more than the "
                                  f"{format_bytes(free)} available (MemAvailable)")
