"""The error of invalid parameter input, shared by the parameter reader and the fault generator."""

from __future__ import annotations

__all__ = ["FLOAT_RANGE", "ParameterError", "huge_integer"]

FLOAT_RANGE = "about 1.8e308"
"""The largest magnitude of a float64, as error messages state it."""


class ParameterError(ValueError):
    """Invalid parameter input. ``key`` names the offending entry (``section.key``)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key


def huge_integer(value: object) -> bool:
    """Whether ``value`` is an integer (TOML and JSON read ``1`` followed by 400 zeros as one)
    too large in magnitude to become a float64."""
    if isinstance(value, bool) or not isinstance(value, int):
        return False
    try:
        float(value)
    except OverflowError:
        return True
    return False
