"""The SPEC of a parameter sweep (TOML, ``docs/sweeps.md``): base set, axes, what runs per point.

Every point is the base parameter set with one value per axis (and the ``[fixed]`` entries)
replacing its keys, exactly as ``load_parameters(base, overrides={...})`` does; the points are
the Cartesian product of the axes, first axis slowest.  A point is identified by a content
hash of everything that determines its row (the base file's parsed content, so not its
comments, its overrides and the ``[run]`` section), so a resumed sweep recognises the points
it has already finished.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from passivity_cert.certify import CHECK_IDS
from passivity_cert.model.fault import FaultSpec
from passivity_cert.model.parameters import (
    LAW_KEYS,
    SECTIONS,
    ParameterError,
    ParameterSet,
    embedded_sets,
    load_parameters,
    read_parameter_text,
)
from passivity_cert.model.toml_files import parse_toml, read_toml_text

__all__ = ["CONTROLLED", "MAX_AXIS_VALUES", "MAX_POINTS", "Axis", "ExperimentRun", "Point",
           "SweepSpec", "SweepSpecError", "embedded_specs", "load_spec", "spec_text"]

CONTROLLED = frozenset({"stabilization", "regulation", "controlled", "certify_then_simulate"})
"""Experiments that run a control law: a certified point where one of them is seismic is a
counterexample to the theory or to the implementation."""
SEISMIC_RATE = 1e-4
"""Default element slip rate (m/s) from which a run counts as seismic (the aseismic bound of
the controlled experiment)."""

MAX_AXIS_VALUES = 10_000
"""Most values of one axis (a list, a range's count, a random sample's ``samples``), checked
before any value is generated."""
MAX_POINTS = 100_000
"""Most points of a SPEC (the product of its axes' lengths), checked before the grid is
built."""

_RANGE_KEYS = {"linspace", "logspace"}
_RANDOM_KEYS = {"random", "low", "high", "mean", "std", "samples", "seed"}
_DISTRIBUTIONS = ("uniform", "loguniform", "normal")
_RUN_KEYS = {"checks", "experiments", "timeout_s", "retries", "seismic_rate"}
_EXPERIMENT_KEYS = {"name", "quick", "set", "label"}
_FAULT_KEYS = {f.name: f.default for f in fields(FaultSpec)}
_INTEGER_KEYS = frozenset(f"fault.{k}" for k, v in _FAULT_KEYS.items() if type(v) is int)
"""Keys whose values are whole numbers (element and well counts, the kernel's refinement)."""
_LAW_PARAMETERS = frozenset(k for keys in LAW_KEYS.values() for k in keys)


class SweepSpecError(ValueError):
    """An invalid SPEC; the message names the entry (``axes.friction.d_c: ...``)."""


@dataclass(frozen=True)
class Axis:
    """One swept key and its values; ``log`` when it was given on a logarithmic scale."""

    key: str
    values: tuple[Any, ...]
    log: bool = False


@dataclass(frozen=True)
class ExperimentRun:
    """An experiment run at every point: registry name, ``quick``, ``--set`` options, and the
    label of its columns (default: the name)."""

    name: str
    quick: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""

    @property
    def controlled(self) -> bool:
        return self.name in CONTROLLED

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "quick": self.quick, "set": dict(self.options),
                "label": self.label}


@dataclass(frozen=True)
class Point:
    """One parameter set of the sweep: its index, key values and content hash."""

    index: int
    values: Mapping[str, Any]
    hash: str


@dataclass(frozen=True)
class SweepSpec:
    """A validated SPEC (``docs/sweeps.md``).

    ``base`` is a path or the name of an embedded parameter set (None: the embedded default);
    ``checks`` the certificate's check ids; ``timeout_s`` the per-point limit (None: none).
    """

    name: str
    base: str | None
    base_text: str
    fixed: Mapping[str, Any]
    axes: tuple[Axis, ...]
    checks: tuple[str, ...]
    experiments: tuple[ExperimentRun, ...]
    timeout_s: float | None
    retries: int
    seismic_rate: float
    source: str

    def run_section(self) -> dict[str, Any]:
        """What runs per point, as plain data (part of every point's hash)."""
        return {"checks": list(self.checks),
                "experiments": [e.to_dict() for e in self.experiments],
                "timeout_s": self.timeout_s, "seismic_rate": self.seismic_rate}

    def points(self) -> list[Point]:
        """The Cartesian product of the axes (first axis slowest), hashed."""
        keys = [a.key for a in self.axes]
        grids = np.meshgrid(*[np.arange(len(a.values)) for a in self.axes], indexing="ij")
        flat = [g.reshape(-1) for g in grids]
        content = json.dumps(tomllib.loads(self.base_text), sort_keys=True)
        base = hashlib.sha256(content.encode()).hexdigest()
        out = []
        for index in range(flat[0].size if flat else 0):
            values = {k: self.axes[j].values[int(flat[j][index])] for j, k in enumerate(keys)}
            token = json.dumps({"base": base, "fixed": dict(self.fixed), "values": values,
                                "run": self.run_section()}, sort_keys=True)
            out.append(Point(index, values, hashlib.sha256(token.encode()).hexdigest()[:20]))
        return out


def _fail(where: str, message: str) -> SweepSpecError:
    return SweepSpecError(f"{where}: {message}")


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(where, f"expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise _fail(where, f"expected a positive number, got {value!r}")
    return float(value)


def _count(value: Any, where: str) -> int:
    """A number of values of one axis: a positive integer of at most :data:`MAX_AXIS_VALUES`."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise _fail(where, f"expected a positive integer, got {value!r}")
    if value > MAX_AXIS_VALUES:
        raise _fail(where, f"expected at most {MAX_AXIS_VALUES:,} values per axis, got "
                           f"{value:,}")
    return value


def _check_key(key: str, where: str) -> None:
    section, sep, name = key.partition(".")
    if not sep or not name or "." in name or (section not in SECTIONS and section != "fault"):
        raise _fail(where, f"expected SECTION.KEY with SECTION one of fault, "
                           f"{', '.join(SECTIONS)}")


def _known_key(key: str, where: str, base: ParameterSet, laws: set[str]) -> None:
    """``key`` is a key of the base set's sections, of the ``[fault]`` generator, or a
    parameter of the friction law(s) the points use; else the SPEC is refused before any
    point runs (a typo would make every point ``invalid``)."""
    section, _, name = key.partition(".")
    if section == "fault":
        known = tuple(_FAULT_KEYS)
    elif section == "friction":
        own = tuple(k for law in sorted(laws) for k in LAW_KEYS.get(law, ()))
        if name in _LAW_PARAMETERS and name not in own:
            raise _fail(where, f"not a parameter of the friction law "
                               f"{' or '.join(sorted(laws))} of {base.name} (expected "
                               f"{', '.join(own)})")
        known = tuple(k for k in SECTIONS[section] if k not in _LAW_PARAMETERS) + own
    else:
        known = SECTIONS[section]
    if name not in known:
        raise _fail(where, f"unknown key {name!r} of [{section}]; expected one of "
                           f"{', '.join(known)}")


def _whole(key: str, values: tuple[Any, ...], where: str) -> tuple[Any, ...]:
    """The values of an integer key (``fault.nx``...) as ints; a fractional one is refused."""
    if key not in _INTEGER_KEYS:
        return values
    out = []
    for value in values:
        if isinstance(value, bool) or not isinstance(value, int | float) or \
                not math.isfinite(value) or abs(value - round(value)) > 1e-9 * max(1, abs(value)):
            raise _fail(where, f"{key} takes whole numbers, got {value!r} (choose a range "
                               f"whose values are integers, or a list)")
        out.append(round(value))
    return tuple(out)


def _range(spec: Mapping[str, Any], where: str) -> tuple[tuple[float, ...], bool]:
    (kind,) = spec
    args = spec[kind]
    if not isinstance(args, list) or len(args) != 3:
        raise _fail(where, f"{kind}: expected [start, stop, count]")
    start, stop = (_number(a, f"{where}.{kind}") for a in args[:2])
    num = _count(args[2], f"{where}.{kind}")
    if num > 1 and start == stop:
        raise _fail(where, f"{kind}: expected start != stop for {num} values (they would all "
                           f"be {start!r}: the same point {num} times)")
    if kind == "logspace":
        if not (start > 0 and stop > 0):
            raise _fail(where, "logspace: expected positive start and stop")
        return tuple(float(v) for v in np.geomspace(start, stop, num)), True
    return tuple(float(v) for v in np.linspace(start, stop, num)), False


def _random(spec: Mapping[str, Any], where: str) -> tuple[tuple[float, ...], bool]:
    unknown = set(spec) - _RANDOM_KEYS
    if unknown:
        raise _fail(f"{where}.{sorted(unknown)[0]}", f"unknown key; expected "
                                                     f"{', '.join(sorted(_RANDOM_KEYS))}")
    kind = spec["random"]
    if kind not in _DISTRIBUTIONS:
        raise _fail(f"{where}.random", f"expected one of {', '.join(_DISTRIBUTIONS)}, "
                                       f"got {kind!r}")
    for key in ("samples", "seed"):
        if key not in spec:
            raise _fail(f"{where}.{key}", "missing required key")
    samples = _count(spec["samples"], f"{where}.samples")
    seed = spec["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(f"{where}.seed", f"expected a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(seed)
    needed = ("mean", "std") if kind == "normal" else ("low", "high")
    for key in needed:
        if key not in spec:
            raise _fail(f"{where}.{key}", f"missing required key ({kind}: "
                                          f"{' and '.join(needed)})")
    a, b = (_number(spec[k], f"{where}.{k}") for k in needed)
    if kind == "normal":
        if not b > 0:
            raise _fail(f"{where}.std", f"expected a positive number, got {b!r}")
        draws = rng.normal(a, b, samples)
    else:
        if not a < b:
            raise _fail(where, f"expected low < high, got [{a!r}, {b!r}]")
        if kind == "loguniform":
            if not a > 0:
                raise _fail(f"{where}.low", "loguniform: expected a positive low")
            draws = np.exp(rng.uniform(math.log(a), math.log(b), samples))
        else:
            draws = rng.uniform(a, b, samples)
    return tuple(float(v) for v in draws), kind == "loguniform"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _value_kind(value: Any) -> str | None:
    """What an axis value is: ``number``, ``string``, ``boolean``, or ``list of K`` (a vector or
    matrix: a non-empty list of numbers, or of lists of numbers); None for anything else (a
    table, a date, an empty or mixed list), which a table column cannot hold."""
    if isinstance(value, bool):
        return "boolean"
    if _is_number(value):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list) and value:
        inner = {_value_kind(v) for v in value}
        if len(inner) == 1 and (kind := inner.pop()) is not None and \
                (kind == "number" or kind.startswith("list")):
            return "list of " + ("numbers" if kind == "number" else
                                 kind.replace("list of ", "lists of ", 1))
    return None


def _canonical(value: Any) -> str:
    """A value's identity for duplicate detection (1 and 1.0 are the same value)."""
    def norm(v: Any) -> Any:
        if _is_number(v):
            return float(v)
        return [norm(x) for x in v] if isinstance(v, list) else v
    return json.dumps(norm(value))


def _values(key: str, values: tuple[Any, ...], where: str) -> tuple[Any, ...]:
    """An axis' values, checked: at most :data:`MAX_AXIS_VALUES`, each a number, a string, a
    boolean or a list of numbers (a vector, or nested: a matrix), all of one kind (one column
    of the table), and no value twice (the same point twice)."""
    if not values:
        raise _fail(where, "expected at least one value")
    if len(values) > MAX_AXIS_VALUES:
        raise _fail(where, f"expected at most {MAX_AXIS_VALUES:,} values per axis, got "
                           f"{len(values):,}")
    kinds = []
    for k, value in enumerate(values):
        kind = _value_kind(value)
        if kind is None:
            raise _fail(f"{where}[{k}]", f"expected a number, a string, true/false or a "
                                         f"non-empty list of numbers (a vector; nested: a "
                                         f"matrix), got {value!r}")
        if kinds and kind != kinds[0]:
            raise _fail(f"{where}[{k}]", f"expected a {kinds[0]} like the axis' first value "
                                         f"{values[0]!r}, got {value!r}: all values of an "
                                         f"axis are of one kind")
        kinds.append(kind)
    seen: dict[str, int] = {}
    for k, value in enumerate(values):
        first = seen.setdefault(_canonical(value), k)
        if first != k:
            raise _fail(f"{where}[{k}]", f"{value!r} is also value [{first}]: expected "
                                         f"distinct values (each is one point)")
    return _whole(key, values, where)


def _axis(key: str, spec: Any, where: str) -> Axis:
    _check_key(key, where)
    if isinstance(spec, list):
        return Axis(key, _values(key, tuple(spec), where))
    if not isinstance(spec, Mapping) or not spec:
        raise _fail(where, f"expected a list of values, {{linspace = [start, stop, count]}}, "
                           f"{{logspace = [...]}} or {{random = \"uniform\", ...}}, got "
                           f"{spec!r}")
    if set(spec) & _RANGE_KEYS:
        if len(spec) != 1:
            raise _fail(where, "a range is one of linspace = [...] or logspace = [...]")
        values, log = _range(spec, where)
    elif "random" in spec:
        values, log = _random(spec, where)
    else:
        raise _fail(where, f"expected linspace, logspace or random, got keys "
                           f"{', '.join(sorted(spec))}")
    return Axis(key, _values(key, values, where), log)


def _flatten(table: Any, where: str, *, top: bool = True) -> dict[str, Any]:
    """``{"friction": {"d_c": v}}`` (TOML dotted keys) and ``{"friction.d_c": v}`` alike.

    A key given both ways is refused, and so is a ``[fixed]`` or ``[axes]`` that is not a
    table; an empty table below a section (``d_c = {}``) is kept as a value (refused later as
    one), not dropped.
    """
    if not isinstance(table, Mapping):
        raise _fail(where, f"expected a table of SECTION.KEY = value entries, got {table!r}")
    out: dict[str, Any] = {}
    for key, value in table.items():
        spec_like = isinstance(value, Mapping) and bool(set(value) & (_RANGE_KEYS | {"random"}))
        if isinstance(value, Mapping) and not spec_like and "." not in key \
                and (value or top):
            items = _flatten(value, f"{where}.{key}", top=False).items()
            flat = {f"{key}.{sub}": inner for sub, inner in items}
        else:
            flat = {key: value}
        for name, inner in flat.items():
            if name in out:
                raise _fail(f"{where}.{name}", "given twice (as a quoted \"SECTION.KEY\" and "
                                               "in a table); give it once")
            out[name] = inner
    return out


def _json_value(value: Any, where: str) -> None:
    """A ``[fixed]`` value is plain TOML data (numbers, strings, booleans, lists, tables):
    no date or time, which neither a parameter nor a point's hash can hold."""
    if isinstance(value, Mapping):
        for key, inner in value.items():
            _json_value(inner, f"{where}.{key}")
    elif isinstance(value, list):
        for k, inner in enumerate(value):
            _json_value(inner, f"{where}[{k}]")
    elif not (value is None or isinstance(value, str | int | float)):
        raise _fail(where, f"expected a number, a string, true/false, a list or a table, got "
                           f"{value!r}")


def _experiments(items: Any) -> tuple[ExperimentRun, ...]:
    from experiments.registry import NAMES, get
    from experiments.runner import OPERATOR_OPTION, ExperimentError, override_options

    if not isinstance(items, list):
        raise _fail("run.experiments", "expected a list of tables {name = ..., quick = ...}")
    out: list[ExperimentRun] = []
    for k, item in enumerate(items):
        where = f"run.experiments[{k}]"
        if not isinstance(item, Mapping):
            raise _fail(where, "expected a table {name = ..., quick = ..., set = {...}}")
        unknown = set(item) - _EXPERIMENT_KEYS
        if unknown:
            raise _fail(f"{where}.{sorted(unknown)[0]}",
                        f"unknown key; expected {', '.join(sorted(_EXPERIMENT_KEYS))}")
        name = item.get("name")
        if name not in NAMES:
            raise _fail(f"{where}.name", f"expected one of {', '.join(NAMES)}, got {name!r}")
        quick = item.get("quick", False)
        if not isinstance(quick, bool):
            raise _fail(f"{where}.quick", f"expected true or false, got {quick!r}")
        options = item.get("set", {})
        if not isinstance(options, Mapping):
            raise _fail(f"{where}.set", f"expected a table of options {{KEY = value}}, got "
                                        f"{options!r}")
        if OPERATOR_OPTION in options:
            raise _fail(f"{where}.set.{OPERATOR_OPTION}",
                        "the operator of K_s belongs to the point's parameter set, which its "
                        "certificate and experiments share: set \"fault.operator\" in [fixed] "
                        "or [axes] (auto, dense, fft, hmatrix)")
        known = get(name).options(quick)
        if set(options) - set(known):
            bad = sorted(set(options) - set(known))
            raise _fail(f"{where}.set", f"unknown option {bad[0]!r}; "
                                        f"expected options of {name}: {', '.join(sorted(known))}")
        try:
            override_options(known, options)
        except ExperimentError as exc:
            raise _fail(f"{where}.set", str(exc).removeprefix("--set ")) from None
        label = item.get("label", name)
        if not isinstance(label, str) or not label or "." in label:
            raise _fail(f"{where}.label", f"expected a name without dots, got {label!r}")
        if any(e.label == label for e in out):
            raise _fail(f"{where}.label", f"{label!r} used twice; give each run a label")
        out.append(ExperimentRun(name, quick, dict(options), label))
    return tuple(out)


def _checks(value: Any) -> tuple[str, ...]:
    if value == "all":
        return CHECK_IDS
    if not isinstance(value, list) or not value:
        raise _fail("run.checks", "expected \"all\" or a non-empty list of check ids")
    unknown = [c for c in value if c not in CHECK_IDS]
    if unknown:
        raise _fail("run.checks", f"unknown check id {unknown[0]!r}; expected of "
                                  f"{', '.join(CHECK_IDS)}")
    return tuple(c for c in CHECK_IDS if c in value)


def _base(value: Any, spec_dir: Path) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise _fail("base", f"expected a parameter file or an embedded set's name, got "
                            f"{value!r}")
    if Path(value).name == value and value in embedded_sets() \
            and not (spec_dir / value).exists():
        return value
    return str((spec_dir / value).resolve())


def embedded_specs() -> tuple[str, ...]:
    """File names of the SPECs shipped with the package (``experiments/data``)."""
    data = resources.files("experiments").joinpath("data")
    return tuple(sorted(f.name for f in data.iterdir()
                        if f.name.endswith(".toml") and "sweep" in f.name))


def spec_text(path: str | Path) -> tuple[str, Path, str]:
    """(text, directory for relative paths, source label) of a SPEC file or embedded SPEC."""
    p = Path(path)
    if p.name == str(path) and not p.exists() and str(path) in embedded_specs():
        return (resources.files("experiments").joinpath("data").joinpath(str(path)).read_text(),
                Path.cwd(), f"<embedded {path}>")
    try:
        return read_toml_text(p, "spec", "a TOML SPEC"), p.resolve().parent, str(p)
    except ParameterError as exc:
        raise SweepSpecError(str(exc)) from None


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a SPEC (a file, or the name of an embedded SPEC).

    Raises
    ------
    SweepSpecError
        Naming the entry and what was expected; also when the base set does not load.
    """
    text, spec_dir, source = spec_text(path)
    try:
        raw = parse_toml(text, "spec")
    except ParameterError as exc:
        raise SweepSpecError(str(exc)) from None
    unknown = set(raw) - {"name", "base", "fixed", "axes", "run"}
    if unknown:
        raise _fail(sorted(unknown)[0], "unknown key; expected name, base, fixed, axes, run")
    name = raw.get("name", Path(str(path)).stem)
    if not isinstance(name, str):
        raise _fail("name", f"expected a string, got {name!r}")
    base = _base(raw.get("base"), spec_dir)
    fixed = _flatten(raw.get("fixed", {}), "fixed")
    for key, value in fixed.items():
        _check_key(key, f"fixed.{key}")
        _json_value(value, f"fixed.{key}")
    axes_raw = _flatten(raw.get("axes", {}), "axes")
    if not axes_raw:
        raise _fail("axes", "expected at least one axis (SECTION.KEY = values)")
    for key in axes_raw:
        if key in fixed:
            raise _fail(f"axes.{key}", "also in [fixed]: a key is either fixed or an axis")
    axes = tuple(_axis(k, v, f"axes.{k}") for k, v in axes_raw.items())
    total = math.prod(len(a.values) for a in axes)
    if total > MAX_POINTS:
        raise _fail("axes", f"expected at most {MAX_POINTS:,} points, got {total:,} ("
                            f"{' x '.join(str(len(a.values)) for a in axes)}); split the sweep")
    run = raw.get("run", {})
    if not isinstance(run, Mapping):
        raise _fail("run", f"expected a table (keys {', '.join(sorted(_RUN_KEYS))}), got "
                           f"{run!r}")
    if set(run) - _RUN_KEYS:
        bad = sorted(set(run) - _RUN_KEYS)
        raise _fail(f"run.{bad[0]}", f"unknown key; expected {', '.join(sorted(_RUN_KEYS))}")
    timeout = run.get("timeout_s")
    retries = run.get("retries", 1)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise _fail("run.retries", f"expected a non-negative integer, got {retries!r}")
    named = f" {base!r}" if base is not None else ""
    try:
        base_text, _ = read_parameter_text(base)
    except ParameterError as exc:
        raise _fail("base", f"the base parameter set{named} does not load: {exc}") from None
    try:
        base_set = load_parameters(base, fixed)
    except ParameterError as exc:
        if not fixed:
            raise _fail("base", f"the base parameter set{named} does not load: {exc}") from None
        try:                            # whose error: the base's, or one of [fixed]'s?
            load_parameters(base)
        except ParameterError as own:
            raise _fail("base", f"the base parameter set{named} does not load: {own}") \
                from None
        raise _fail("fixed", f"the base parameter set{named} with [fixed] does not load: "
                             f"{exc}") from None
    laws = {str(base_set.raw.get("friction", {}).get("law"))}
    laws |= {str(v) for a in axes if a.key == "friction.law" for v in a.values}
    for a in axes:
        _known_key(a.key, f"axes.{a.key}", base_set, laws)
    return SweepSpec(
        name=name, base=base, base_text=base_text, fixed=fixed, axes=axes,
        checks=_checks(run.get("checks", "all")),
        experiments=_experiments(run.get("experiments", [])),
        timeout_s=None if timeout is None else _number(timeout, "run.timeout_s",
                                                       positive=True),
        retries=retries,
        seismic_rate=_number(run.get("seismic_rate", SEISMIC_RATE), "run.seismic_rate",
                             positive=True),
        source=source)
