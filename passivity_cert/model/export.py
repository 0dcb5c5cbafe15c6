"""Write a parameter set, fully expanded, to a NumPy ``.npz`` archive in SI units; read it back.

The archive holds one array per parameter, named like the parameter-file keys: ``mass``,
``stiffness``, ``viscosity``, ``area``, ``normal_stress``, ``initial_slip``,
``relation_matrix``, ``diffusion``, ``output``, ``L1``, ``L2`` (when given), the nominal
matrices ``nominal_mass``, ``nominal_stiffness``, ``nominal_viscosity``, the friction law's
parameters under their file keys (``mu_res``, ``dmu``, ``d_c`` for ``slip_weakening``) and its
name ``friction_law``, the scalars ``lambda_delta``, ``lambda_v``, ``lambda_xi``, ``epsilon``,
``d_max``, ``t_op``, ``storage_weight``, ``effective_stress_margin``, ``saturate`` (and
``mu_min``, ``l_delta``, ``l_v`` when declared), the pump bounds ``well_pressure_min``,
``well_pressure_max``, the sensors' noise ``output_noise`` and the per-well reference weights
``well_weights`` when given, the element centres
``element_x``, ``element_z`` (m, z positive down) for a generated fault, and ``name``.
``[[observer.sensors]]`` are written as their rows ``output`` with their noise
``output_noise``: the archive read back has the same C_m and noise, and so the same
certificate.  ``passivity-cert export`` calls :func:`export_npz`.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from passivity_cert.model.parameters import (
    LAW_KEYS,
    SECTIONS,
    ParameterError,
    ParameterSet,
    parameters_from_dict,
)

__all__ = ["export_arrays", "export_npz", "parameters_from_npz"]

# parameter-file section of every exported array (the inverse is used to read an archive back)
_SECTION_OF = {key: section for section, keys in SECTIONS.items() for key in keys}
_OPTIONAL = ("L1", "L2", "mu_min", "l_delta", "l_v", "element_x", "element_z",
             "well_pressure_min", "well_pressure_max", "output_noise", "well_weights")
_ALWAYS = ("mass", "stiffness", "viscosity", "area", "normal_stress", "initial_slip",
           "relation_matrix", "diffusion", "output", "nominal_mass", "nominal_stiffness",
           "nominal_viscosity", "lambda_delta", "lambda_v", "lambda_xi", "epsilon", "d_max",
           "t_op", "storage_weight", "effective_stress_margin")


def export_arrays(params: ParameterSet) -> dict[str, np.ndarray]:
    """The arrays :func:`export_npz` writes, as a name -> array mapping (SI units)."""
    out: dict[str, np.ndarray] = {"name": np.array(params.name),
                                  "friction_law": np.array(params.friction.name)}
    for key in _ALWAYS:
        out[key] = np.asarray(getattr(params, key), dtype=float)
    for key in _OPTIONAL:
        value = getattr(params, key)
        if value is not None:
            out[key] = np.asarray(value, dtype=float)
    out["saturate"] = np.array(params.saturate)
    law = params.friction
    for key, attr in zip(LAW_KEYS[law.name], fields(law), strict=True):
        out[key] = np.asarray(getattr(law, attr.name), dtype=float)
    return out


def export_npz(params: ParameterSet, path: str | Path) -> Path:
    """Write ``params`` expanded, in SI, to the ``.npz`` archive ``path``.

    Parameters
    ----------
    params : ParameterSet
        The validated parameter set (e.g. from :func:`passivity_cert.load_parameters`).
    path : str or Path
        Output file; written as given (no suffix is appended).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OSError
        If the file cannot be written.
    """
    target = Path(path)
    with target.open("wb") as fh:
        np.savez(fh, **export_arrays(params))
    return target


def parameters_from_npz(path: str | Path) -> ParameterSet:
    """Read an archive written by :func:`export_npz` back into a validated parameter set.

    Raises
    ------
    ParameterError
        If the file cannot be read or lacks a required array.
    """
    try:
        data = np.load(Path(path), allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("a single .npy array, not an archive")
        with data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as exc:
        raise ParameterError("file", f"cannot read {str(path)!r} as an .npz archive: {exc}"
                             ) from None
    if "friction_law" not in arrays:
        raise ParameterError("friction_law", "missing from the archive")
    raw: dict[str, Any] = {"name": str(arrays.pop("name", Path(path).stem))}
    raw.setdefault("friction", {})["law"] = str(arrays.pop("friction_law"))
    for key, value in arrays.items():
        section = _SECTION_OF.get(key)
        if section is None:
            raise ParameterError(key, "unknown array in the archive")
        raw.setdefault(section, {})[key] = value.tolist()
    return parameters_from_dict(raw, source=str(path))
