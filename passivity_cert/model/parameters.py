"""Parameter sets: loading and validating the TOML description of a frictional system (SI units).

Every key is documented in ``docs/parameters.md``.  Loading only checks that the file is
well formed (keys, types, shapes, finiteness, the few positivity conditions without which the
formulas are undefined); whether the paper's assumptions hold is the certificate's job.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from passivity_cert.model.errors import FLOAT_RANGE, ParameterError, huge_integer
from passivity_cert.model.fault import FaultSpec, generate_fault
from passivity_cert.model.friction import LAWS, FrictionLaw, FrictionLawError
from passivity_cert.model.operator_base import AUTO, DENSE, OPERATOR_CHOICES, OperatorChoice
from passivity_cert.model.sensors import (
    FaultGeometry,
    Sensor,
    block_average_rows,
    parse_sensors,
    sensor_rows,
)
from passivity_cert.model.toml_files import parse_toml, read_toml_text

__all__ = ["DEFAULT_PARAMETERS", "ParameterSet", "apply_overrides",
           "embedded_sets", "load_parameters", "parameters_from_dict", "parse_assignments",
           "read_parameter_text", "request_operator"]

DEFAULT_PARAMETERS = "paper_fault.toml"

# Parameters of each friction law, in constructor order, as written in the TOML file.
LAW_KEYS: dict[str, tuple[str, ...]] = {
    "coulomb": ("mu",),
    "static_kinetic": ("mu_s", "mu_k"),
    "slip_weakening": ("mu_res", "dmu", "d_c"),
    "linear_slip_weakening": ("mu_s", "mu_d", "d_c"),
}

SECTIONS: dict[str, tuple[str, ...]] = {
    "plant": ("mass", "stiffness", "viscosity"),
    "friction": ("law", "area", "normal_stress", "initial_slip", "allow_strengthening",
                 *sorted({k for keys in LAW_KEYS.values() for k in keys})),
    "actuation": ("relation_matrix", "diffusion", "well_pressure_min", "well_pressure_max",
                  "effective_stress_margin", "saturate"),
    "control": ("lambda_delta", "lambda_v", "lambda_xi", "mu_min", "l_delta", "l_v",
                "storage_weight"),
    "reference": ("d_max", "t_op", "well_weights"),
    "observer": ("output", "output_noise", "sensors", "L1", "L2", "epsilon", "nominal_mass",
                 "nominal_stiffness", "nominal_viscosity"),
    "geometry": ("element_x", "element_z"),
}


STORED_MATRICES = OperatorChoice(DENSE, AUTO, "stored matrices: no [fault] section")
"""The operator statement of a parameter set that writes its matrices (no generator)."""


def _frozen(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    """A read-only float64 array: ``arr`` itself when it is one already (a generated n x n
    matrix is not copied: at n = 10,000 each is 800 MB), else a read-only copy."""
    if _read_only_float(arr):
        return arr
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


def _read_only_float(value: Any) -> bool:
    """Whether ``value`` is a read-only float64 ndarray (one nothing can change any more)."""
    return (isinstance(value, np.ndarray) and value.dtype == np.float64
            and not value.flags.writeable)


@dataclass(frozen=True, eq=False)
class ParameterSet:
    """A validated parameter set in SI units (per unit fault area for the fault model).

    Attributes follow the paper: ``mass`` M, ``stiffness`` K^or, ``viscosity`` H^or (eq. original),
    ``relation_matrix`` C_p and ``diffusion`` C_h (eq. actdyn), ``output`` C_m (Section 6).
    ``normal_stress`` is the effective normal stress sigma' at zero control pressure.
    ``mu_min``, ``l_delta``, ``l_v`` are the designer's declared constants (None: use the tightest
    computed values).  ``nominal_*`` are the observer's model of the plant (default: the plant).
    ``well_pressure_min`` / ``well_pressure_max`` (q,) bound the well pressure p_inf (Pa, change
    from the ambient pore pressure; None: unbounded) and ``effective_stress_margin`` (Pa) is the
    least effective normal stress sigma' - C_p p the fault must keep (it stays closed).
    ``saturate`` says the pumps deliver their bound when the law commands a well pressure
    beyond it (the remedy for the high-gain observer's peaking, docs/experiments.md); False
    (the default) applies the paper's law unsaturated.
    ``sensors`` are the ``[[observer.sensors]]`` instruments C_m was built from (empty when
    ``output`` was written as a matrix or a named layout) and ``output_noise`` (m,) the noise
    standard deviation of each row of C_m in its units (None without sensors).
    ``well_weights`` (q,) give each well its own reference r_i(t) = w_i r(t) (C_t x = w r,
    eqs. Ct, ref), with the element mean of C_p w equal to 1 so that r(t) stays the fault's
    mean slip; None: the paper's one reference for every well (w = 1).
    ``operator_choice`` is the operator K_s was built with, why and how accurately
    (``fault.operator`` resolved; :data:`STORED_MATRICES` without a [fault] section; "dense
    (explicit plant.stiffness)" when the file gives K^or itself); ``operator`` is its kind.
    The matrices here are dense whatever the kind (:mod:`passivity_cert.model.operators`).
    """

    name: str
    mass: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    viscosity: NDArray[np.float64]
    friction: FrictionLaw
    area: NDArray[np.float64]
    normal_stress: NDArray[np.float64]
    initial_slip: NDArray[np.float64]
    relation_matrix: NDArray[np.float64]
    diffusion: NDArray[np.float64]
    lambda_delta: float
    lambda_v: float
    lambda_xi: float
    d_max: float
    t_op: float
    output: NDArray[np.float64]
    epsilon: float
    nominal_mass: NDArray[np.float64]
    nominal_stiffness: NDArray[np.float64]
    nominal_viscosity: NDArray[np.float64]
    L1: NDArray[np.float64] | None = None
    L2: NDArray[np.float64] | None = None
    well_pressure_min: NDArray[np.float64] | None = None
    well_pressure_max: NDArray[np.float64] | None = None
    effective_stress_margin: float = 0.0
    saturate: bool = False
    mu_min: float | None = None
    l_delta: float | None = None
    l_v: float | None = None
    storage_weight: float = 1.0
    element_x: NDArray[np.float64] | None = None
    element_z: NDArray[np.float64] | None = None
    sensors: tuple[Sensor, ...] = ()
    output_noise: NDArray[np.float64] | None = None
    well_weights: NDArray[np.float64] | None = None
    operator_choice: OperatorChoice = STORED_MATRICES
    source: str = "<dict>"
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def operator(self) -> str:
        """The kind K_s was built with: ``"dense"``, ``"fft"`` or ``"hmatrix"``."""
        return self.operator_choice.kind

    @property
    def n(self) -> int:
        """Number of elements (degrees of freedom)."""
        return self.mass.shape[0]

    @property
    def q(self) -> int:
        """Number of control inputs (wells)."""
        return self.relation_matrix.shape[1]

    @property
    def m(self) -> int:
        """Number of measured outputs."""
        return self.output.shape[0]

    @property
    def element_reference(self) -> NDArray[np.float64]:
        """(n,) g = C_p w: element i follows g_i r(t) (r3 = g rdot in eqs. pt, pinfnom,
        integral); all ones without ``well_weights``."""
        if self.well_weights is None:
            return np.ones(self.n)
        return self.relation_matrix @ self.well_weights

    @property
    def equilibrium_friction(self) -> NDArray[np.float64]:
        """F_s* = mu_static(delta_0) A sigma': the friction at the verge of slip (eq. Fr2)."""
        return self.friction.mu_static(self.initial_slip) * self.area * self.normal_stress


def load_parameters(path: str | Path | None = None,
                    overrides: Mapping[str, Any] | None = None, *,
                    operator: str | None = None) -> ParameterSet:
    """Load and validate a parameter set from a TOML file.

    Parameters
    ----------
    path : str, Path or None
        The TOML file; ``None`` loads the embedded default (the paper's fault).  A bare file
        name that is not a file here but one of the embedded sets (:func:`embedded_sets`) loads
        that set.
    overrides : mapping or None
        ``{"section.key": value}`` replacing entries of the file before validation (e.g.
        ``{"observer.epsilon": 0.1}``); see :func:`apply_overrides`.
    operator : str or None
        How K_s is built (``--set operator`` of the experiments): ``fault.operator`` of a
        ``[fault]`` section (:func:`request_operator`).

    Returns
    -------
    ParameterSet

    Raises
    ------
    ParameterError
        With the offending key and what was expected.
    """
    text, source = read_parameter_text(path)
    raw = parse_toml(text)
    described = [f"{k} = {v!r}" for k, v in (overrides or {}).items()]
    if overrides:
        raw = apply_overrides(raw, overrides)
    if operator is not None:
        raw = request_operator(raw, operator)
        described.append(f"operator = {operator!r}")
    if described:
        source += " with " + ", ".join(described)
    return parameters_from_dict(raw, source=source)


def request_operator(raw: Mapping[str, Any], operator: Any) -> dict[str, Any]:
    """A copy of the parsed TOML ``raw`` whose K_s is built with ``operator``.

    With a ``[fault]`` section it sets ``fault.operator`` (validated there: a stored kernel
    file accepts only ``"auto"`` and ``"dense"``); without one, the matrices are written in
    the file and only ``"auto"`` and ``"dense"`` (which leave them as they are) are accepted.

    Raises
    ------
    ParameterError
        ``operator``: not one of :data:`~passivity_cert.model.operator_base.OPERATOR_CHOICES`,
        another kind than a ``fault.operator`` already given, or a structured kind for a set
        without ``[fault]``.
    """
    choices = ", ".join(map(repr, OPERATOR_CHOICES))
    if operator not in OPERATOR_CHOICES:
        raise ParameterError("operator", f"expected one of {choices} (how K_s is built, "
                                         f"docs/operators.md), got {operator!r}")
    if "fault" not in raw:
        if operator not in (AUTO, DENSE):
            raise ParameterError("operator", f"expected {AUTO!r} or {DENSE!r} for a parameter "
                                             f"set without a [fault] section (its matrices "
                                             f"are stored in the file, K_s is not built), got "
                                             f"{operator!r}")
        return dict(raw)
    given = raw["fault"].get("operator", operator) if isinstance(raw["fault"], Mapping) \
        else operator
    if given != operator:
        raise ParameterError("operator", f"{operator!r} contradicts fault.operator = "
                                         f"{given!r}; give one of them")
    return apply_overrides(raw, {"fault.operator": operator})


CANDIDATES_SUFFIX = "_candidates.toml"
"""Shipped files with this ending are sensor candidate sets (``docs/sensors.md`` section 5),
not parameter sets."""


def embedded_sets() -> tuple[str, ...]:
    """File names of the parameter sets shipped with the package (``passivity_cert/data``)."""
    data = resources.files("passivity_cert.data")
    return tuple(sorted(f.name for f in data.iterdir() if f.name.endswith(".toml")
                        and not f.name.endswith(CANDIDATES_SUFFIX)))


def read_parameter_text(path: str | Path | None) -> tuple[str, str]:
    """(text, source label) of a parameter file; ``None`` or a bare embedded set's name that
    is not a file here (:func:`embedded_sets`) reads the shipped set."""
    if path is None or (Path(path).name == str(path) and not Path(path).exists()
                        and str(path) in embedded_sets()):
        name = DEFAULT_PARAMETERS if path is None else str(path)
        return (resources.files("passivity_cert.data").joinpath(name).read_text(),
                f"<embedded {name}>")
    return read_toml_text(path, "file", "a TOML parameter set"), str(Path(path))



_TOML_SPECIAL_FLOATS = frozenset(f"{sign}{word}" for sign in ("", "+", "-")
                                  for word in ("nan", "inf"))


def parse_assignments(items: Sequence[str], flag: str) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` from a command line into a dict; VALUE is read as JSON when it
    parses (numbers, true/false, lists), else kept as a string; TOML's ``nan`` and ``inf``
    (signed or not) are the floats they write in a file.  ``flag`` names the option in the
    error (``ParameterError``)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ParameterError(flag, f"expected KEY=VALUE, got {item!r}")
        if text in _TOML_SPECIAL_FLOATS:
            out[key] = float(text)
            continue
        try:
            out[key] = json.loads(text)
        except json.JSONDecodeError:
            out[key] = text
        except ValueError:      # int(): "Exceeds the limit (4300 digits) ..."
            raise ParameterError(key, f"expected finite numbers, found an integer of more "
                                      f"than {sys.get_int_max_str_digits()} digits (beyond "
                                      f"the float range, {FLOAT_RANGE})") from None
    return out


def apply_overrides(raw: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the parsed TOML ``raw`` with ``{"section.key": value}`` entries replaced.

    The result is validated like any file (an unknown key or a bad value is a
    ``ParameterError`` naming it); here only the ``section.key`` form is checked.  The one
    top-level key, ``name``, is replaced as given and validated like the file's: a string
    (``--param name=5`` reads 5 as a number and is refused like ``name = 5`` in a file;
    ``--param 'name="5"'`` names the set "5").
    """
    out = {key: dict(value) if isinstance(value, Mapping) else value
           for key, value in raw.items()}
    for dotted, value in overrides.items():
        if dotted == "name":            # the one top-level key: the set's name, a string
            out["name"] = value
            continue
        section, sep, key = str(dotted).partition(".")
        if not sep or not key or "." in key:
            raise ParameterError(str(dotted), "expected SECTION.KEY=VALUE, e.g. "
                                              "observer.epsilon=0.1")
        if section not in SECTIONS and section != "fault":
            raise ParameterError(str(dotted), f"unknown section {section!r}; expected one of "
                                              f"fault, {', '.join(SECTIONS)}")
        table = out.setdefault(section, {})
        if not isinstance(table, dict):
            raise ParameterError(section, "expected a table")
        table[key] = value
    return out


def parameters_from_dict(raw: Mapping[str, Any], source: str = "<dict>") -> ParameterSet:
    """Validate a parameter set given as nested mappings (the parsed TOML structure)."""
    raw, operator = _expand_generators(raw)
    unknown = set(raw) - set(SECTIONS) - {"name", "fault"}
    if unknown:
        key = sorted(unknown)[0]
        raise ParameterError(key, f"unknown section or key; expected one of name, fault, "
                                  f"{', '.join(SECTIONS)}")
    name = raw.get("name", Path(source).stem)
    if not isinstance(name, str):
        kind = "null" if name is None else type(name).__name__
        quote = (f" (quote it: \"{name}\")" if isinstance(name, int | float)
                 and not isinstance(name, bool) else "")
        raise ParameterError("name", f"expected a string, got {kind}{quote}")
    sec = {s: _section(raw, s) for s in SECTIONS}

    mass = _matrix(sec, "plant", "mass")
    n = mass.shape[0]
    stiffness = _matrix(sec, "plant", "stiffness", (n, n))
    viscosity = _matrix(sec, "plant", "viscosity", (n, n))

    friction = _friction_law(sec["friction"], n)
    area = _vector(sec, "friction", "area", n, default=1.0)
    if not np.all(area > 0):
        raise ParameterError("friction.area", f"expected positive element areas, got "
                                              f"{area[~(area > 0)][0]:g}")
    normal_stress = _vector(sec, "friction", "normal_stress", n)
    if not np.all(normal_stress >= 0):
        raise ParameterError("friction.normal_stress",
                             f"expected non-negative effective normal stresses (Pa), got "
                             f"{normal_stress[normal_stress < 0][0]:g}")
    initial_slip = _vector(sec, "friction", "initial_slip", n, default=0.0)
    if not np.all(initial_slip >= 0):
        raise ParameterError("friction.initial_slip", "expected non-negative accumulated slips "
                                                      "(m): delta = integral of |v| >= 0")
    allow_strengthening = sec["friction"].get("allow_strengthening", False)
    if not isinstance(allow_strengthening, bool):
        raise ParameterError("friction.allow_strengthening",
                             f"expected true or false, got {allow_strengthening!r}")
    try:
        friction.check_physical(initial_slip, allow_strengthening=allow_strengthening)
    except FrictionLawError as exc:
        raise ParameterError(f"friction.{exc.key}", str(exc)) from None

    relation_matrix = _matrix(sec, "actuation", "relation_matrix", (n, None))
    q = relation_matrix.shape[1]
    diffusion = _matrix(sec, "actuation", "diffusion", (q, q))

    bounds = {key: _vector(sec, "actuation", key, q, optional=True)
              for key in ("well_pressure_min", "well_pressure_max")}
    if (bounds["well_pressure_min"] is not None and bounds["well_pressure_max"] is not None
            and not np.all(bounds["well_pressure_min"] < bounds["well_pressure_max"])):
        raise ParameterError("actuation.well_pressure_min",
                             "expected well_pressure_min < well_pressure_max for every well")
    saturate = sec["actuation"].get("saturate", False)
    if not isinstance(saturate, bool):
        raise ParameterError("actuation.saturate", f"expected true or false, got {saturate!r}")
    if saturate and (bounds["well_pressure_min"] is None or bounds["well_pressure_max"] is None):
        raise ParameterError("actuation.saturate", "the pumps saturate at their bounds: give "
                                                   "well_pressure_min and well_pressure_max")
    margin = _scalar(sec, "actuation", "effective_stress_margin", default=0.0)
    well_weights = _well_weights(sec, relation_matrix)
    if not margin >= 0:
        raise ParameterError("actuation.effective_stress_margin",
                             f"expected a non-negative stress (Pa), got {margin:g}")

    geometry = {key: _vector(sec, "geometry", key, n, optional=True)
                for key in ("element_x", "element_z")}
    sensors: tuple[Sensor, ...] = ()
    output_noise = None
    if "sensors" in sec["observer"]:
        if "output" in sec["observer"]:
            raise ParameterError("observer.output", "C_m is given twice, by observer.output "
                                                    "(a matrix or a named layout) and by "
                                                    "[[observer.sensors]]: give one of them")
        fault = _fault_geometry(raw)
        sensors = parse_sensors(sec["observer"]["sensors"], "observer.sensors", fault)
        built = sensor_rows(sensors, fault, geometry["element_x"], geometry["element_z"], n=n)
        if built.matrix.shape[1] != n:
            raise ParameterError("observer.sensors", f"the sensors see {built.matrix.shape[1]} "
                                                     f"elements of [fault], the plant has {n}")
        output, output_noise = _frozen(built.matrix), _frozen(built.noise_std)
        if "output_noise" in sec["observer"]:
            raise ParameterError("observer.output_noise", "the noise is given twice: by "
                                 "observer.output_noise and by the noise_std of each "
                                 "[[observer.sensors]] entry: give one of them")
    else:
        output = _output_matrix(sec, n, relation_matrix)
        output_noise = _output_noise(sec, output.shape[0])
    m = output.shape[0]
    gains = {key: _gain_matrix(sec, key, n, m) for key in ("L1", "L2")}
    nominal = {key: _matrix(sec, "observer", f"nominal_{key}", (n, n), optional=True)
               for key in ("mass", "stiffness", "viscosity")}

    return ParameterSet(
        name=name,
        mass=mass, stiffness=stiffness, viscosity=viscosity,
        friction=friction, area=area, normal_stress=normal_stress, initial_slip=initial_slip,
        relation_matrix=relation_matrix, diffusion=diffusion,
        lambda_delta=_scalar(sec, "control", "lambda_delta"),
        lambda_v=_scalar(sec, "control", "lambda_v"),
        lambda_xi=_scalar(sec, "control", "lambda_xi"),
        mu_min=_scalar(sec, "control", "mu_min", optional=True),
        l_delta=_scalar(sec, "control", "l_delta", optional=True),
        l_v=_scalar(sec, "control", "l_v", optional=True),
        storage_weight=_scalar(sec, "control", "storage_weight", default=1.0, positive=True),
        d_max=_scalar(sec, "reference", "d_max"),
        t_op=_scalar(sec, "reference", "t_op", positive=True),
        output=output,
        L1=gains["L1"], L2=gains["L2"],
        well_pressure_min=bounds["well_pressure_min"],
        well_pressure_max=bounds["well_pressure_max"], effective_stress_margin=margin,
        saturate=saturate,
        epsilon=_scalar(sec, "observer", "epsilon", positive=True),
        nominal_mass=mass if nominal["mass"] is None else nominal["mass"],
        nominal_stiffness=stiffness if nominal["stiffness"] is None else nominal["stiffness"],
        nominal_viscosity=viscosity if nominal["viscosity"] is None else nominal["viscosity"],
        element_x=geometry["element_x"], element_z=geometry["element_z"],
        sensors=sensors, output_noise=output_noise, well_weights=well_weights,
        operator_choice=operator,
        source=source,
        raw=raw,
    )


# Named sensor layouts accepted for ``[observer] output`` (a string instead of a matrix).
SENSOR_LAYOUTS = ("mean", "per_well")


def _output_matrix(sec: Mapping[str, Mapping[str, Any]], n: int,
                   relation_matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """C_m: a matrix, or a named layout: ``"mean"`` (one sensor averaging the slip rate of
    every element, Section 6), ``"per_well"`` (one averaged slip-rate sensor per well, row j
    the mean over the elements well j acts on, from C_p) or ``{blocks = [bx, bz]}`` (one
    averaged sensor per block of a bx x bz partition of the element grid, from the geometry
    ``element_x``, ``element_z``)."""
    value = sec["observer"].get("output")
    if isinstance(value, Mapping):
        return _block_sensors(sec, value, n)
    if not isinstance(value, str):
        return _matrix(sec, "observer", "output", (None, n))
    if value == "mean":
        return _frozen(np.full((1, n), 1.0 / n))
    if value == "per_well":
        counts = np.sum(relation_matrix != 0, axis=0)
        if not np.all(counts > 0):
            raise ParameterError("observer.output", "per_well: a well of actuation."
                                                    "relation_matrix acts on no element")
        return _frozen((relation_matrix != 0).T / counts[:, None])
    raise ParameterError("observer.output", f"expected a matrix, one of "
                                            f"{', '.join(map(repr, SENSOR_LAYOUTS))} or "
                                            f"{{blocks = [bx, bz]}}, got {value!r}")


def _output_noise(sec: Mapping[str, Mapping[str, Any]], m: int) -> NDArray[np.float64] | None:
    """``observer.output_noise``: (m,) noise standard deviation of each row of C_m, in its
    units (> 0, finite; NaN: the experiments' default); a number applies to every row."""
    if "output_noise" not in sec["observer"]:
        return None
    key = "observer.output_noise"
    arr = _numeric_array(sec["observer"]["output_noise"], key, allow_nan=True)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise ParameterError(key, f"expected {m} numbers (one per row of observer.output) or "
                                  f"one number, got shape {arr.shape}")
    if not np.all(np.isnan(arr) | (arr > 0)):
        raise ParameterError(key, "expected positive standard deviations (nan: the "
                                  "experiments' default for that row)")
    return _frozen(arr)


def _block_sensors(sec: Mapping[str, Mapping[str, Any]], value: Mapping[str, Any], n: int
                   ) -> NDArray[np.float64]:
    """One averaged slip-rate sensor per block of a bx x bz partition of the element grid
    (blocks split as evenly as possible, ``floor(i bx / nx)``, like the wells)."""
    key = "observer.output"
    blocks = value.get("blocks")
    if set(value) != {"blocks"} or not (isinstance(blocks, list) and len(blocks) == 2 and all(
            isinstance(b, int) and not isinstance(b, bool) and b > 0 for b in blocks)):
        raise ParameterError(key, f"expected {{blocks = [bx, bz]}} with two positive integers, "
                                  f"got {dict(value)!r}")
    coords = [_vector(sec, "geometry", k, n, optional=True) for k in ("element_x", "element_z")]
    if any(c is None for c in coords):
        raise ParameterError(key, "blocks: needs the element grid (geometry.element_x, "
                                  "element_z, or a [fault] section)")
    return _frozen(block_average_rows(coords[0], coords[1], blocks, key))


def _fault_geometry(raw: Mapping[str, Any]) -> FaultGeometry | None:
    """The elements the point sensors see: the ``[fault]`` grid, sizes and Poisson's ratio
    (None without a ``[fault]`` section)."""
    if "fault" not in raw:
        return None
    spec = FaultSpec.from_mapping(raw["fault"])
    return FaultGeometry(spec.nx, spec.nz, spec.length, spec.depth, spec.poisson)


def _gain_matrix(sec: Mapping[str, Mapping[str, Any]], key: str, n: int, m: int
                 ) -> NDArray[np.float64] | None:
    """An n x m observer gain; a number or one row of m numbers is broadcast to every element."""
    if key not in sec["observer"]:
        return None
    full = f"observer.{key}"
    arr = _numeric_array(sec["observer"][key], full)
    if arr.ndim == 0 or (arr.ndim == 1 and arr.shape == (m,)):
        return _frozen(np.broadcast_to(arr, (n, m)))
    if arr.ndim == 2 and arr.shape == (1, m):
        return _frozen(np.broadcast_to(arr, (n, m)))
    if arr.ndim != 2 or arr.shape != (n, m):
        raise ParameterError(full, f"expected a {n}x{m} matrix, one row of {m} numbers or a "
                                   f"number (broadcast to every element), got shape "
                                   f"{arr.shape}")
    return _frozen(arr)


def _expand_generators(raw: Mapping[str, Any]) -> tuple[dict[str, Any], OperatorChoice]:
    """Replace a ``[fault]`` generator section by the sections it generates, and say which
    operator built K^or.

    Keys written explicitly in the file override generated ones, key by key; a generated key
    whose alternative the file writes (:data:`_WRITTEN_INSTEAD`) is left out, so that the
    expanded mapping (``ParameterSet.raw``) parses again to the same set.  A
    ``plant.stiffness`` written in the file (and not equal to the generated one, which a
    parameter set rebuilt from its own expanded ``raw`` carries) makes the statement "dense
    (explicit plant.stiffness)".
    """
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in raw.items()}
    if "fault" not in out:
        return out, STORED_MATRICES
    if not isinstance(out["fault"], Mapping):
        raise ParameterError("fault", "expected a table of fault-generator keys")
    fault = generate_fault(FaultSpec.from_mapping(out["fault"]))
    operator = fault.operator
    plant = out.get("plant", {})
    if isinstance(plant, Mapping) and "stiffness" in plant and not _same_matrix(
            plant["stiffness"], fault.stiffness):
        also = "" if operator.kind == DENSE else (f"; [fault] builds the rest with "
                                                  f"{operator.kind}")
        operator = replace(operator, kind=DENSE, reason=f"explicit plant.stiffness{also}")
    for section, values in fault.sections().items():
        written = out.get(section, {})
        if not isinstance(written, Mapping):
            continue            # not a table: _section names it
        merged = {key: value for key, value in values.items()
                  if _WRITTEN_INSTEAD.get((section, key)) not in written}
        merged.update(written)
        out[section] = merged
    return out, operator


def _same_matrix(value: Any, matrix: NDArray[np.float64]) -> bool:
    """Whether a written value is exactly ``matrix`` (False for anything not numeric)."""
    try:
        return bool(np.array_equal(np.asarray(value, dtype=float), matrix))
    except (TypeError, ValueError, OverflowError):
        return False


_WRITTEN_INSTEAD = {("observer", "output"): "sensors"}
"""Generated key -> the written key that replaces it: ``[[observer.sensors]]`` build C_m, so
the generator's ``observer.output`` (the fault-average sensor) is not added next to them."""


def _section(raw: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    sec = raw.get(name, {})
    if not isinstance(sec, Mapping):
        raise ParameterError(name, f"expected a table [{name}], got {type(sec).__name__}")
    unknown = set(sec) - set(SECTIONS[name])
    if unknown:
        key = sorted(unknown)[0]
        raise ParameterError(f"{name}.{key}",
                             f"unknown key; expected one of {', '.join(SECTIONS[name])}")
    return sec


def _numeric_array(value: Any, key: str, allow_nan: bool = False) -> NDArray[np.float64]:
    if value is None or (isinstance(value, list) and _has(value, type(None))):
        raise ParameterError(key, "expected numbers, got null (leave the key out to unset it)")
    if isinstance(value, bool) or (isinstance(value, list) and _has(value, bool)):
        raise ParameterError(key, "expected numbers, got a boolean")
    if isinstance(value, str) or (isinstance(value, list) and _has(value, str)):
        raise ParameterError(key, "expected numbers, got a string (write 0.1, not \"0.1\")")
    huge = _find_huge(value)
    if huge is not None:
        where = f" at index {huge}" if huge else ""
        raise ParameterError(key, f"expected finite numbers, found an integer beyond the float "
                                  f"range ({FLOAT_RANGE}){where}")
    try:
        arr = value if _read_only_float(value) else np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(key, "expected numbers (a number, an array, or an array of "
                                  "equal-length rows)") from None
    bad = ~(np.isfinite(arr) | (allow_nan & np.isnan(arr)))
    if np.any(bad):
        where = f" at index {np.argwhere(bad)[0].tolist()}" if arr.ndim else ""
        raise ParameterError(key, f"expected finite numbers, found NaN or inf{where}")
    if arr is value and not np.any(np.signbit(arr) & (arr == 0)):
        return arr          # read-only, no signed zero: kept as is (no copy of an n x n matrix)
    return arr + 0.0        # a signed zero (-0.0) is 0: reports never print "-0"


def _find_huge(value: Any) -> list[int] | None:
    """The index of the first integer of a (nested) list too large for a float ([] for
    ``value`` itself), None if there is none."""
    if isinstance(value, list):
        for i, item in enumerate(value):
            inner = _find_huge(item)
            if inner is not None:
                return [i, *inner]
        return None
    return [] if huge_integer(value) else None


def _has(value: Any, kind: type) -> bool:
    """Whether a (nested) list holds an item of ``kind``."""
    if isinstance(value, list):
        return any(_has(v, kind) for v in value)
    return isinstance(value, kind)


def _require(sec: Mapping[str, Mapping[str, Any]], section: str, key: str) -> Any:
    if key not in sec[section]:
        raise ParameterError(f"{section}.{key}", "missing required key")
    return sec[section][key]


def _matrix(sec: Mapping[str, Mapping[str, Any]], section: str, key: str,
            shape: tuple[int | None, int | None] | None = None,
            optional: bool = False) -> NDArray[np.float64] | None:
    full = f"{section}.{key}"
    if optional and key not in sec[section]:
        return None
    arr = _numeric_array(_require(sec, section, key), full)
    want = "x".join("?" if d is None else str(d) for d in (shape or (None, None)))
    if arr.ndim != 2 or arr.size == 0:
        raise ParameterError(full, f"expected a {want} matrix written as an array of rows, "
                                   f"got shape {arr.shape}")
    if shape is None and arr.shape[0] != arr.shape[1]:
        raise ParameterError(full, f"expected a square matrix, got {arr.shape[0]}x{arr.shape[1]}")
    if shape is not None and any(d is not None and d != a for d, a in zip(shape, arr.shape,
                                                                         strict=True)):
        raise ParameterError(full, f"expected a {want} matrix, got {arr.shape[0]}x{arr.shape[1]}")
    return _frozen(arr)


def _vector(sec: Mapping[str, Mapping[str, Any]], section: str, key: str, n: int,
            default: float | None = None, optional: bool = False) -> NDArray[np.float64] | None:
    full = f"{section}.{key}"
    if key not in sec[section]:
        if optional:
            return None
        if default is not None:
            return _frozen(np.full(n, default))
    arr = _numeric_array(_require(sec, section, key), full)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ParameterError(full, f"expected a number or a vector of length {n}, "
                                   f"got shape {arr.shape}")
    return _frozen(arr)


def _well_weights(sec: Mapping[str, Mapping[str, Any]], relation_matrix: NDArray[np.float64]
                  ) -> NDArray[np.float64] | None:
    """``reference.well_weights``: positive, one per well, element mean of C_p w equal to 1."""
    w = _vector(sec, "reference", "well_weights", relation_matrix.shape[1], optional=True)
    if w is None:
        return None
    if not np.all(np.isfinite(w) & (w > 0)):
        raise ParameterError("reference.well_weights", "expected a positive weight per well")
    mean = float(np.mean(relation_matrix @ w))
    if abs(mean - 1.0) > 1e-12:
        raise ParameterError("reference.well_weights",
                             f"expected weights whose element mean mean(C_p w) is 1 (r(t) stays "
                             f"the fault's mean slip), got {mean!r}: divide them by it")
    return w


def _scalar(sec: Mapping[str, Mapping[str, Any]], section: str, key: str,
            optional: bool = False, default: float | None = None,
            positive: bool = False) -> float | None:
    full = f"{section}.{key}"
    if key not in sec[section]:
        if optional:
            return None
        if default is not None:
            return default
    arr = _numeric_array(_require(sec, section, key), full)
    if arr.ndim != 0:
        raise ParameterError(full, f"expected a single number, got shape {arr.shape}")
    value = float(arr)
    if positive and not value > 0:
        raise ParameterError(full, f"expected a positive number, got {value:g}")
    return value


def _friction_law(sec: Mapping[str, Any], n: int) -> FrictionLaw:
    law = sec.get("law")
    if law is None:
        raise ParameterError("friction.law", f"missing required key; one of {', '.join(LAWS)}")
    if not isinstance(law, str):
        raise ParameterError("friction.law", f"expected the law's name as a string, one of "
                                             f"{', '.join(LAWS)}, got {law!r}")
    if law not in LAW_KEYS:
        raise ParameterError("friction.law", f"unknown law {law!r}; expected one of "
                                             f"{', '.join(LAWS)}")
    wrap = {"friction": sec}
    values = []
    for key in LAW_KEYS[law]:
        arr = _numeric_array(_require(wrap, "friction", key), f"friction.{key}")
        if arr.ndim not in (0, 1) or (arr.ndim == 1 and arr.shape != (n,)):
            raise ParameterError(f"friction.{key}", f"expected a number or a vector of length "
                                                    f"{n}, got shape {arr.shape}")
        if key == "d_c" and not np.all(arr > 0):
            raise ParameterError("friction.d_c", "expected a positive characteristic slip (m)")
        if key.startswith("mu") and not np.all(arr >= 0):
            raise ParameterError(f"friction.{key}", "expected a non-negative coefficient")
        values.append(float(arr) if arr.ndim == 0 else arr)
    extra = set(sec) - set(LAW_KEYS[law]) - {"law", "area", "normal_stress", "initial_slip",
                                             "allow_strengthening"}
    if extra:
        key = sorted(extra)[0]
        raise ParameterError(f"friction.{key}", f"not a parameter of law {law!r} (expected "
                                                f"{', '.join(LAW_KEYS[law])})")
    return LAWS[law](*values)
