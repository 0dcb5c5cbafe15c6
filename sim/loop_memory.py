"""The closed loop's memory, checked before its simulator is built (issue #23's bad input).

The time-stepping closed loop holds dense matrices of the elements it simulates: M, K, H, the
observer's nominal copies, the step matrices W per step size and the friction LCP's cache of
block inverses.  Measured on the folded 100 x 100 loop (`benchmarks/scaling.md`: 9318 MiB peak
after a parameter set of 5450 MiB, 5000 simulated elements) they take 20.3 x 8 n^2 bytes;
``LOOP_MATRICES`` adds a fifth as margin.  A loop that would not fit in the memory available
is refused with the estimate and what fits (the mirror fold, a smaller grid) instead of being
killed by the kernel halfway through its year.
"""

from __future__ import annotations

import math

from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operator_base import available_memory, format_bytes

__all__ = ["LOOP_MATRICES", "loop_memory_estimate", "require_loop_memory"]

LOOP_MATRICES = 24
"""Dense n x n float64 matrices of the closed loop's simulator per simulated element count n
(20.3 measured at n = 5000, with a margin)."""


def loop_memory_estimate(simulated: int) -> int:
    """Bytes of the closed loop's simulator on ``simulated`` elements (a priori estimate)."""
    return LOOP_MATRICES * 8 * simulated * simulated


def require_loop_memory(elements: int, simulated: int, why: str,
                        available: int | None = None) -> None:
    """Refuse, before building it, a closed loop whose simulator would not fit in memory.

    Parameters
    ----------
    elements : int
        The fault's elements.
    simulated : int
        The elements the loop simulates: ``elements``, or half of them when folded.
    why : str
        Why the loop runs on every element ("" when folded): the mirror fold's refusal.
    available : int or None
        Bytes available; ``None`` reads ``/proc/meminfo`` (no check if unreadable).

    Raises
    ------
    ParameterError
        ``mirror`` for a loop on every element that would fit folded, naming the estimate,
        the memory available, why it is not folded and what fits; ``fault.nx`` otherwise.
    """
    free = available_memory() if available is None else available
    need = loop_memory_estimate(simulated)
    if free is None or need <= free:
        return
    largest = math.isqrt(free // (8 * LOOP_MATRICES))
    message = (f"the closed loop on {simulated} simulated elements ({elements} on the fault) "
               f"needs about {format_bytes(need)} for its simulator, more than the "
               f"{format_bytes(free)} available (MemAvailable); ")
    half = loop_memory_estimate(elements // 2)
    if simulated == elements and elements % 2 == 0 and half <= free:
        raise ParameterError("mirror", message + (
            f"it runs on every element ({why}); a mirror-symmetric run (mirror = true, no "
            f"asymmetry, an initial estimate error along a symmetric mode, symmetric sensors) "
            f"folds onto {elements // 2} elements and needs about {format_bytes(half)}; on "
            f"every element a grid of at most about {largest} elements fits"))
    raise ParameterError("fault.nx", message + f"expected a grid of at most about {largest} "
                                               f"elements")
