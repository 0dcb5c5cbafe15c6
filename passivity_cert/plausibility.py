"""Plausibility notes on a parameter set: hints at unit mistakes, never part of a verdict.

A parameter set can be valid and certified and still describe a fault that is not the one
meant, because a number was written in the wrong unit (a slip in mm written as m, a stress in
MPa written as Pa).  :func:`plausibility_notes` compares a few numbers with the scales of the
run and of the crust and returns a note for each one far outside them;
:func:`passivity_cert.certify.certify` puts them in the certificate (``Certificate.notes``, the
``notes`` list of its JSON) and ``passivity-cert check`` prints them after the verdict, which
they never change.
"""

from __future__ import annotations

import numpy as np

from passivity_cert.model.parameters import ParameterSet
from passivity_cert.report import format_number
from passivity_cert.results import PlausibilityNote

__all__ = ["CRUST_EFFECTIVE_STRESS_PA", "SLIP_SCALE_FACTOR", "PlausibilityNote",
           "plausibility_notes"]

SLIP_SCALE_FACTOR = 10.0
"""A characteristic slip d_c more than this many times the reference's d_max (the slip of the
whole operation, eq. ref) is noted: over the run the friction then hardly weakens."""

CRUST_EFFECTIVE_STRESS_PA = (1e4, 1e9)
"""Range of the effective normal stress sigma' on a fault in the crust (Pa): 0.01 MPa (a few
metres of rock) to 1 GPa (far below the seismogenic depths)."""


def plausibility_notes(params: ParameterSet) -> tuple[PlausibilityNote, ...]:
    """Notes on numbers of ``params`` that look like unit mistakes (module docstring).

    * ``friction.d_c`` above :data:`SLIP_SCALE_FACTOR` x ``|reference.d_max|`` (not noted at
      ``d_max = 0``, a valid reference r = 0 that holds the fault where it is: no slip to
      compare with);
    * on a fault (a parameter set with an element grid), the effective normal stress sigma'
      outside :data:`CRUST_EFFECTIVE_STRESS_PA`.

    Parameters
    ----------
    params : ParameterSet

    Returns
    -------
    tuple of PlausibilityNote
        Empty when nothing looks off.
    """
    notes: list[PlausibilityNote] = []
    d_c = getattr(params.friction, "d_c", None)
    slip = abs(params.d_max)        # d_max = 0 (r = 0: hold the fault) has no slip scale
    ref = "reference.d_max" if params.d_max > 0 else "|reference.d_max|"
    if d_c is not None and slip > 0:
        top = float(np.max(d_c))
        if top > SLIP_SCALE_FACTOR * slip:
            notes.append(PlausibilityNote(
                "friction.d_c", top, f"<= {SLIP_SCALE_FACTOR:g} x {ref}",
                f"friction.d_c = {format_number(top)} m is {format_number(top / slip, 3)}"
                f" times {ref} = {format_number(slip)} m, the slip of the "
                f"whole operation: the friction hardly weakens over it (a slip in mm written "
                f"as m?)"))
    if params.element_z is not None:
        low, high = CRUST_EFFECTIVE_STRESS_PA
        sigma = np.asarray(params.normal_stress, dtype=float)
        for value, outside in ((float(sigma.min()), float(sigma.min()) < low),
                               (float(sigma.max()), float(sigma.max()) > high)):
            if outside:
                notes.append(PlausibilityNote(
                    "friction.normal_stress", value, f"{low:g} to {high:g} Pa",
                    f"the effective normal stress sigma' reaches {format_number(value)} Pa, "
                    f"outside the crust's {format_number(low)} to {format_number(high)} Pa "
                    f"(0.01 to 1000 MPa; a stress in MPa or kPa written as Pa?)"))
    return tuple(notes)
