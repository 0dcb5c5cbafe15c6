"""The closed loop's memory, checked before its simulator is built (issue #23's bad input).

The time-stepping closed loop holds dense matrices of the elements it simulates: M, K, H, the
observer's nominal copies, the modal bases, and per step operator (plant and observer) the
step matrices W and What of each step size it keeps with the friction LCP's kept block
inverses (``sim.timestepping.step.step_operator_bytes``, from the caches' own bounds).  The
estimate is those bounds plus ``LOOP_BASE_MATRICES`` and ``LOOP_BASE_BYTES`` for the rest, and
the run's records (``RECORD_NUMBERS`` per element and recorded step).  With the step matrices as
products (``step_matrices = "krylov"``, ``sim.timestepping.products``) the n x n arrays are
the modal eigenvectors of the plant's and the nominal model's K (two when they differ, as on
the generated faults), the nominal model's diagonal mass, the LCP's kept block factors (a
quarter each for plant and observer), the buffers of the basis rows for the sets' products (at
most one each, ``sim.timestepping.products.ModalRows``) and the eigendecomposition's transient
(``KRYLOV_LOOP_MATRICES``).  ``choose_step_matrices`` takes the dense form where it fits and
the products where only they fit; a loop that fits in neither is refused with the estimate and
what fits (the mirror fold, a smaller grid) instead of being killed by the kernel halfway
through its year.
"""

from __future__ import annotations

from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operator_base import available_memory, format_bytes
from sim.lcp_operator import block_floor_bytes
from sim.timestepping.step import MODAL_W_KEPT, STEP_MATRICES, step_operator_bytes

__all__ = ["KRYLOV_LOOP_MATRICES", "LOOP_BASE_BYTES", "LOOP_BASE_MATRICES",
           "LOOP_STEP_OPERATORS", "RECORD_NUMBERS", "choose_step_matrices", "largest_loop",
           "loop_memory_estimate", "require_loop_memory"]

LOOP_STEP_OPERATORS = 2
"""Step operators of the closed loop: the plant's and the high-gain observer's."""

LOOP_BASE_MATRICES = 12
"""n x n float64 arrays of the dense closed loop besides its step operators' caches: the
system matrices of plant and nominal model, the modal bases and eigendecompositions kept, and
the transients of forming a step size's W; the modal W of
``sim.timestepping.step.MODAL_W_KEPT`` step sizes are counted apart.  Measured by tracemalloc
(the unfolded loop on the generated faults, 20 days, the parameter set excluded), besides the
caches: 7.4 held and 3.5 of transient at n = 900, 6.8 and 4.3 at n = 1600."""

LOOP_BASE_BYTES = 5e7
"""Bytes of the closed loop (dense or products) that do not grow like n^2 (modules imported
on the first step, the records of the run's first days, the controller's matrices): the same
measurements leave 16.4 MB held at n = 100 and 39.6 MB at n = 400 besides the caches
(transients 1.2 and 5.2 MB).  The records of a long run are counted apart
(``RECORD_NUMBERS``).  Earlier the dense estimate was a flat 24 arrays calibrated
at n = 5000 (20.3 measured there), below what the caches may hold at smaller n (at 6c8f149:
36.4 held and a 65.9 peak at n = 1600, 24.1 and 40.2 at n = 2500) and, at n = 100, below what
the loop held (273 arrays at its peak, 22 MB)."""

RECORD_NUMBERS = 8
"""float64 numbers a run records per simulated element and accepted step
(``sim.timestepping.recorder``): slip, u and v, and the observer loop's controller state (its
estimates and the integral and actuator states: 4 n + 8 numbers at n = 100), the modes and the
pressures, with a margin.  The result copies the recorded rows once (``build_result``) and a
folded run's result holds them again on every element (``expand_loop_result``): at n = 10,000
a year of 1800 steps records about 1 GB and needs about 2 GB at its end."""

KRYLOV_LOOP_MATRICES = 11
"""The same with the step matrices as products: measured by tracemalloc on the 40 x 40 loop
(one day, the parameter set excluded) 3.4 held and a 4.73 peak before the basis rows were
kept, plus LAPACK's eigh workspace (about 2, not traced), with a margin; the rows add at most
one (half of V for each of plant and observer): at 920ba61 the same measurement gives 5.51
held and a 6.06 peak (the solutions kept per set, ``sim.lcp_operator.SetSolutions``, grow
with n, not n^2: 0.6 of these at n = 1600, 0.1 at n = 10,000).  Below 9216 elements the block
factors may take more than a quarter of an array each, ``sim.lcp_operator.block_floor_bytes``
(O(n)), which ``loop_memory_estimate`` adds: at da9650b tracemalloc on the 40 x 40 loop (10
days) gives 8.27 held and an 8.91 peak (the floor 2.9 of them; the estimate 12.4), on the
50 x 50 loop 5.56 and 6.10 (the estimate 11.3).  The buffers the row gathers reuse
(``ModalRows``, at most V's bytes per operator, the kept rows among them) add at most one
more: on the 100 x 100 loop the peak went from 7.86 to 8.57 GB with them."""


def loop_memory_estimate(simulated: int, step_matrices: str = "dense", steps: int = 0,
                         elements: int | None = None) -> int:
    """Bytes of the closed loop's simulator on ``simulated`` elements (a priori estimate),
    with the records of ``steps`` accepted steps (``RECORD_NUMBERS``: twice, and once more
    on the fault's ``elements`` when the loop is folded onto fewer).

    Both count ``LOOP_BASE_BYTES``.  Dense: ``LOOP_BASE_MATRICES`` and the modal W kept,
    plus the bound of each step operator's caches
    (``sim.timestepping.step.step_operator_bytes``); with products ``KRYLOV_LOOP_MATRICES``
    plus the block factors' floor of plant and observer above their quarter of an array
    (``sim.lcp_operator.block_floor_bytes``).
    """
    n2 = simulated * simulated
    folded = 0 if elements is None or elements == simulated else elements
    records = 8 * RECORD_NUMBERS * steps * (2 * simulated + folded)
    if step_matrices == "dense":
        arrays = LOOP_BASE_MATRICES + MODAL_W_KEPT
        operators = step_operator_bytes(simulated)
    else:
        arrays = KRYLOV_LOOP_MATRICES
        operators = max(0, block_floor_bytes(simulated) - 2 * n2)
    return int(arrays * 8 * n2 + LOOP_BASE_BYTES + records + LOOP_STEP_OPERATORS * operators)


def largest_loop(available: int, step_matrices: str = "dense", steps: int = 0) -> int:
    """The largest element count n whose loop on every element, and every smaller one's, fits
    in ``available`` bytes by ``loop_memory_estimate`` with ``steps`` recorded (which is not
    monotone in n: a step operator keeps fewer step sizes as n grows)."""
    n = 0
    while loop_memory_estimate(n + 1, step_matrices, steps) <= available:
        n += 1
    return n


def choose_step_matrices(requested: str, elements: int, simulated: int, why: str,
                         available: int | None = None, steps: int = 0) -> tuple[str, str]:
    """How the loop's step operators hold W: ``(choice, reason)``.

    Parameters
    ----------
    requested : str
        ``"auto"`` takes ``"dense"`` where its estimate fits in the memory available and
        ``"krylov"`` where only that fits; ``"dense"`` and ``"krylov"`` are checked as asked.
    elements, simulated, why, available, steps
        As ``require_loop_memory``.

    Raises
    ------
    ParameterError
        ``step_matrices`` for an unknown choice or products that do not fit; else as
        ``require_loop_memory`` (the dense form does not fit, nor the products when auto).
    """
    if requested not in ("auto", *STEP_MATRICES):
        raise ParameterError("step_matrices", f"expected auto, dense or krylov, got "
                                              f"{requested!r}")
    free = available_memory() if available is None else available
    dense = loop_memory_estimate(simulated, "dense", steps, elements)
    krylov = loop_memory_estimate(simulated, "krylov", steps, elements)
    if requested == "krylov":
        if free is not None and krylov > free:
            raise ParameterError("step_matrices", (
                f"the closed loop on {simulated} elements with its step matrices as products "
                f"needs about {format_bytes(krylov)}, more than the {format_bytes(free)} "
                f"available (MemAvailable); expected a grid of at most about "
                f"{largest_loop(free, 'krylov', steps)} elements"))
        return "krylov", "asked for"
    if requested == "auto" and free is not None and dense > free >= krylov:
        return "krylov", (f"dense step matrices need about {format_bytes(dense)}, more than "
                          f"the {format_bytes(free)} available; the products need about "
                          f"{format_bytes(krylov)}")
    require_loop_memory(elements, simulated, why, free, steps)
    return "dense", "asked for" if requested == "dense" else (
        "fits" if free is None else f"about {format_bytes(dense)} of the "
                                    f"{format_bytes(free)} available")


def require_loop_memory(elements: int, simulated: int, why: str,
                        available: int | None = None, steps: int = 0) -> None:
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
    steps : int
        Accepted steps the run records at least (its horizon over h_max).

    Raises
    ------
    ParameterError
        ``mirror`` for a loop on every element that would fit folded, naming the estimate,
        the memory available, why it is not folded and what fits; ``fault.nx`` otherwise.
    """
    free = available_memory() if available is None else available
    need = loop_memory_estimate(simulated, "dense", steps, elements)
    if free is None or need <= free:
        return
    largest = largest_loop(free, "dense", steps)
    records = f" and the records of at least {steps} steps" if steps else ""
    message = (f"the closed loop on {simulated} simulated elements ({elements} on the fault) "
               f"needs about {format_bytes(need)} for its simulator{records}, more than the "
               f"{format_bytes(free)} available (MemAvailable); ")
    half = loop_memory_estimate(elements // 2, "dense", steps, elements)
    if simulated == elements and elements % 2 == 0 and half <= free:
        raise ParameterError("mirror", message + (
            f"it runs on every element ({why}); a mirror-symmetric run (mirror = true, no "
            f"asymmetry, an initial estimate error along a symmetric mode, symmetric sensors) "
            f"folds onto {elements // 2} elements and needs about {format_bytes(half)}; on "
            f"every element a grid of at most about {largest} elements fits"))
    products = format_bytes(loop_memory_estimate(simulated, "krylov", steps, elements))
    raise ParameterError("fault.nx", message + f"expected a grid of at most about {largest} "
                                               f"elements (dense step matrices; with "
                                               f"step_matrices = krylov about {products})")
