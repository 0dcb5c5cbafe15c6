"""The memory of :func:`shared_verifications`: questions a certificate asks more than once.

:func:`passivity_cert.certify.certify` asks some questions several times: the observer's
damping test in three checks, Rump's tests of M0 and K0^or for both observer matrices (and
K0^or is A3's K^or).  Inside :func:`shared_verifications`,

* :func:`remembered_answer` answers a positive-definiteness question on matrices that nothing
  can change any more (read-only arrays, as a parameter set's) from an earlier one: the same
  options, the matrices found by a fingerprint (shape, diagonal, first and last rows) and
  then compared entry for entry, so that no hash collision can mistake one for another;
  a question on a writable matrix is answered afresh (no n x n bytes hashed for it);
* :func:`shared_answer` answers a question named by immutable objects (a parameter set:
  frozen, its arrays read-only) once.

The memory lives only as long as the outermost block.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["remembered_answer", "shared_answer", "shared_verifications"]

_SHARED: ContextVar[dict[tuple[Any, ...], Any] | None] = ContextVar("shared_verifications",
                                                                     default=None)
_Answer = TypeVar("_Answer")
# Rows compared at a time when a fingerprint matches (no n x n temporary).
_ROWS = 256


@contextmanager
def shared_verifications() -> Iterator[None]:
    """Within the block questions asked before are answered from memory (module docstring);
    nested blocks share the outermost one's memory."""
    if _SHARED.get() is not None:
        yield
        return
    token = _SHARED.set({})
    try:
        yield
    finally:
        _SHARED.reset(token)


def shared_answer(key: tuple[Any, ...], compute: Callable[[], _Answer]) -> _Answer:
    """``compute()``, once per ``key`` inside :func:`shared_verifications` (outside it: every
    time).  ``key`` names the question by immutable objects, which the memory holds while it
    lives, so that no other object takes their identity."""
    memory = _SHARED.get()
    if memory is None:
        return compute()
    if key not in memory:
        memory[key] = compute()
    return memory[key]


def _immutable(a: Any) -> bool:
    """Whether nothing can change ``a``'s entries: a read-only ndarray whose bases are all
    read-only ndarrays, the last owning its data."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        if a.base is None:
            return True
        a = a.base
    return False


def _fingerprint(a: NDArray[Any]) -> bytes:
    """Shape, dtype, diagonal, first and last rows: equal for equal matrices (cheap)."""
    digest = hashlib.sha256(repr((a.shape, a.dtype.str)).encode())
    if a.ndim == 2 and a.size:
        for part in (np.diagonal(a), a[0], a[-1]):
            digest.update(np.ascontiguousarray(part).view(np.uint8))
    return digest.digest()


def _equal(a: NDArray[Any], b: NDArray[Any]) -> bool:
    """Entry for entry (NaN unequal), a row block at a time."""
    return a is b or (a.shape == b.shape and a.dtype == b.dtype and all(
        np.array_equal(a[i:i + _ROWS], b[i:i + _ROWS]) for i in range(0, len(a), _ROWS)))


def remembered_answer(arrays: tuple[NDArray[Any] | None, ...], options: tuple[Any, ...],
                      flag: bool, compute: Callable[[], dict[bool, _Answer]]) -> _Answer:
    """``compute()[flag]``, from memory inside :func:`shared_verifications` when ``arrays``
    (None: absent) are immutable and were asked about with these ``options`` before.

    ``compute`` answers for ``flag`` and possibly for the other flag too (a refined test
    answers the unrefined question on the way); every answer it gives is remembered.
    """
    memory = _SHARED.get()
    if memory is None or not all(a is None or _immutable(a) for a in arrays):
        return compute()[flag]
    key = ("verification", options,
           tuple(None if a is None else _fingerprint(a) for a in arrays))
    entries: list[tuple[tuple[NDArray[Any] | None, ...], dict[bool, Any]]]
    entries = memory.setdefault(key, [])
    answers = next((known_answers for known, known_answers in entries
                    if all((a is None) == (b is None) and (a is None or _equal(a, b))
                           for a, b in zip(known, arrays, strict=True))), None)
    if answers is None:
        answers = {}
        entries.append((arrays, answers))
    if flag not in answers:
        for given, answer in compute().items():
            answers.setdefault(given, answer)
    return answers[flag]
