"""Reading the TOML input files (parameter sets, design's candidates files, sweep SPECs) by
one rule: what cannot be read as such a file is a ``ParameterError`` naming it."""

from __future__ import annotations

import stat
import sys
import tomllib
from pathlib import Path
from typing import Any

from passivity_cert.model.errors import FLOAT_RANGE, ParameterError

__all__ = ["MAX_PARAMETER_BYTES", "parse_toml", "read_toml_text"]

MAX_PARAMETER_BYTES = 64 * 2**20
"""Largest parameter file read (bytes): the shipped sets are below 80 kB, and a larger n is
written as a ``[fault]`` generator, not as stored matrices."""


def read_toml_text(path: str | Path, key: str, expected: str) -> str:
    """The text of a TOML input file (a parameter set, a candidates file, a sweep SPEC),
    refused as a ``ParameterError`` under ``key`` when it cannot be read as one: not a
    regular file (a device or pipe would be read forever), more than
    ``MAX_PARAMETER_BYTES``, not UTF-8, or starting with a byte-order mark; ``expected``
    names what the file should be."""
    p = Path(path)
    try:
        kind = p.stat()
        if not (stat.S_ISREG(kind.st_mode) or stat.S_ISDIR(kind.st_mode)):
            raise ParameterError(key, f"cannot read {str(p)!r}: not a regular file (a "
                                      f"device, pipe or socket); expected {expected}")
        if kind.st_size > MAX_PARAMETER_BYTES:
            raise ParameterError(key, f"cannot read {str(p)!r}: {kind.st_size:,} bytes; "
                                      f"expected {expected} of at most "
                                      f"{MAX_PARAMETER_BYTES / 2**20:g} MB")
        with p.open(encoding="utf-8") as stream:      # universal newlines, as read_text
            text = stream.read(MAX_PARAMETER_BYTES + 1)
        if len(text) > MAX_PARAMETER_BYTES:           # grew since stat
            raise ParameterError(key, f"cannot read {str(p)!r}: expected {expected} of at "
                                      f"most {MAX_PARAMETER_BYTES / 2**20:g} MB")
    except OSError as exc:
        raise ParameterError(key, f"cannot read {str(p)!r}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(key, f"{str(p)!r} is not a UTF-8 text file (byte "
                                  f"{exc.start}); expected {expected}") from None
    if text.startswith("\ufeff"):
        raise ParameterError(key, f"{str(p)!r} starts with a byte-order mark (U+FEFF), "
                                  f"which TOML does not allow; expected UTF-8 without it "
                                  f"(save the file as \"UTF-8\", not \"UTF-8 with BOM\")")
    return text


def parse_toml(text: str, key: str = "file") -> dict[str, Any]:
    """The parsed TOML ``text``; a syntax error, or an integer literal of more digits than
    Python converts (``sys.get_int_max_str_digits()``, far beyond the float range), is a
    ``ParameterError`` under ``key``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(key, f"not valid TOML ({exc})") from None
    except ValueError:          # int(): "Exceeds the limit (4300 digits) ..."
        raise ParameterError(key, f"not valid TOML: an integer of more than "
                                  f"{sys.get_int_max_str_digits()} digits; expected finite "
                                  f"numbers ({FLOAT_RANGE} at most)") from None
