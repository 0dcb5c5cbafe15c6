"""Human-readable rendering of a certificate, and TOML output of parameter tables."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from passivity_cert.results import Certificate, Check

__all__ = ["format_number", "render_certificate", "render_notes", "to_toml"]


def format_number(value: float | None, digits: int = 4) -> str:
    """A number for people: ``digits`` significant digits (``1.5e-05``, ``0.237``, ``3.23``),
    a signed zero written ``0``, inf/nan spelled out, None as ``-``."""
    if value is None:
        return "-"
    if isinstance(value, float | np.floating) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if value == 0:
        return "0"
    return f"{value:.{digits}g}"


WITNESS_ENTRIES = 6
"""Longer arrays in a witness are summarised in the text report (the JSON keeps them whole)."""


def _witness_value(value: Any) -> str:
    """One witness entry for the text report: numbers through :func:`format_number`, nested
    modes and eigenvectors (dicts, lists) entry by entry, arrays longer than
    :data:`WITNESS_ENTRIES` by their size and largest entry."""
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}={_witness_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return _witness_value(value.item())
    if isinstance(value, np.ndarray | list | tuple):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):   # modes (dicts) or mixed entries
            if len(value) > WITNESS_ENTRIES:
                return f"<{len(value)} entries>"
        else:
            if arr.size > WITNESS_ENTRIES:
                k = int(np.argmax(np.abs(arr)))
                return f"<{arr.size} entries, largest |.| at index {k}: {arr.flat[k]:.4g}>"
        return "[" + ", ".join(_witness_value(v) for v in value) + "]"
    if isinstance(value, float | np.floating):
        return format_number(float(value))
    return str(value)


def _witness_text(check: Check) -> str:
    return ", ".join(f"{key}={_witness_value(value)}" for key, value in
                     (check.witness or {}).items())


def render_certificate(cert: Certificate, source: str | None = None) -> str:
    """The readable table of ``passivity-cert check``: one row per check, then the details.

    Parameters
    ----------
    cert : Certificate
        The result of :func:`passivity_cert.certify.certify`.
    source : str or None
        Where the parameters came from (printed in the header).
    """
    header = f"passivity certificate: {cert.name}" + (f"  ({source})" if source else "")
    if cert.operator is not None:
        header += f"\noperator: {cert.operator['statement']}"
    rows = [("check", "status", "margin", "units", "relative", "time")]
    for check in cert.checks:
        t = cert.timing_s.get(check.id)
        rows.append((check.id, check.status.value.upper(), format_number(check.margin.absolute),
                     check.margin.units, format_number(check.margin.relative),
                     "-" if t is None else f"{t:.3f} s"))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    lines = [header, ""]
    for k, row in enumerate(rows):
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True))
                     .rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    lines.append("")
    for check in cert.checks:
        lines.append(f"{check.id}: {check.detail}")
        lines.append(f"    method: {check.method}")
        if check.witness:
            lines.append(f"    witness: {_witness_text(check)}")
    passed = sum(c.passed for c in cert.checks)
    verdict = "CERTIFIED" if cert.certified else "NOT CERTIFIED"
    failed = ", ".join(c.id + (" not proved" if (c.witness or {}).get("status") == "not proved"
                               else "") for c in cert.failed)
    lines.append("")
    lines.append(f"{verdict}: {passed}/{len(cert.checks)} checks pass, each proved"
                 + (f" (failed: {failed})" if failed else "")
                 + f"; total {cert.timing_s.get('total', float('nan')):.3f} s")
    return "\n".join(lines) + "\n" + render_notes(cert)


def render_notes(cert: Certificate) -> str:
    """One ``note:`` line per plausibility note of ``cert`` (empty without notes)."""
    return "".join(f"note: {note.message} (the verdict does not depend on this note)\n"
                   for note in cert.notes)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write the non-finite number {value} to TOML")
        return repr(value)
    if isinstance(value, np.ndarray):
        return _toml_value(value.tolist())
    if isinstance(value, np.generic):
        return _toml_value(value.item())
    if isinstance(value, list | tuple):
        inner = [_toml_value(v) for v in value]
        if value and isinstance(value[0], list | tuple | np.ndarray | Mapping):
            return "[" + ",\n  ".join(inner) + "]"
        return "[" + ", ".join(inner) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise ValueError(f"cannot write a {type(value).__name__} to TOML")


def to_toml(document: Mapping[str, Any], header: str = "") -> str:
    """Write a parameter document (top-level keys, then one table per section) as TOML.

    Only what parameter files contain is supported: strings, numbers, booleans, (nested) lists
    of numbers, inline tables (``output = {blocks = [5, 5]}``), lists of inline tables (one per
    line: ``sensors = [{kind = ...},`` ...) and one level of tables.
    Floats are written with ``repr`` (round-trip exact).
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    tables = {k: v for k, v in document.items() if isinstance(v, Mapping)}
    for key, value in document.items():
        if key not in tables:
            lines.append(f"{key} = {_toml_value(value)}")
    for name, table in tables.items():
        lines.append("")
        lines.append(f"[{name}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
