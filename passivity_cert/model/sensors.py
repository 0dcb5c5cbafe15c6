"""Sensors that exist: rows of the output matrix C_m from the fault's elastic half-space.

An ``[[observer.sensors]]`` entry of a parameter file names one instrument; this module turns
it into rows of ``C_m`` (eq. observer: ``y_m = C_m x3``, x3 the elements' slip rates in m/s),
see ``docs/sensors.md`` for what each kind measures and which real instrument it stands for.

``surface_velocity``
    A station at ``(x, y)`` on the free surface measuring one velocity component
    (``"strike"``, ``"normal"``, ``"up"``), m/s.  Its row is the surface displacement per unit
    strike slip of each element, ``cutde.halfspace.disp_matrix`` (dimensionless, m/m): the
    velocity is that row times the slip rate.
``borehole_strain``
    A point at depth ``z`` measuring one strain-rate component (``"xx"``, ``"yy"``, ``"zz"``,
    ``"xy"``, ``"xz"``, ``"yz"``, x along strike, y fault normal, z up), 1/s.  Its row is the
    strain per unit slip, ``cutde.halfspace.strain_matrix`` (1/m).
``fault_average``
    The average slip rate of every element (the paper's ``(1/n) 1^T``), m/s.
``patch_average``
    ``{blocks = [bx, bz]}``: one averaged slip-rate sensor per block of a bx x bz partition of
    the element grid (bx bz rows), m/s.

Coordinates (m): x along strike from the fault's end (the fault is 0 <= x <= length), y normal
to the fault plane (y = 0), z depth, positive down (as ``geometry.element_z``).  The elastic
solution is cutde's triangular dislocations (Nikkhoo & Walter 2015) on the same elements,
Poisson's ratio and sign convention as :mod:`passivity_cert.model.kernel`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from passivity_cert.model.errors import FLOAT_RANGE, ParameterError, huge_integer
from passivity_cert.model.kernel import fault_triangles

__all__ = [
    "DEFAULT_NOISE",
    "KINDS",
    "FaultGeometry",
    "Sensor",
    "SensorRows",
    "block_average_rows",
    "parse_sensor",
    "parse_sensors",
    "sensor_rows",
]

VELOCITY_COMPONENTS = ("strike", "normal", "up")
STRAIN_COMPONENTS = ("xx", "yy", "zz", "xy", "xz", "yz")
KINDS = ("surface_velocity", "borehole_strain", "fault_average", "patch_average")
UNITS = {"surface_velocity": "m/s", "borehole_strain": "1/s", "fault_average": "m/s",
         "patch_average": "m/s"}
DEFAULT_NOISE = {"surface_velocity": 1e-3, "borehole_strain": 1e-10, "fault_average": 1e-3,
                 "patch_average": 1e-3}
"""Noise standard deviation per kind when ``noise_std`` is not given, in the kind's units
(``docs/sensors.md``: high-rate GNSS velocity about 1 mm/s; borehole strain rate 1e-10 1/s at
1 s; the on-fault averages are idealised, given the GNSS value)."""
_KEYS = {"surface_velocity": {"kind", "x", "y", "z", "component", "noise_std"},
         "borehole_strain": {"kind", "x", "y", "z", "component", "noise_std"},
         "fault_average": {"kind", "noise_std"},
         "patch_average": {"kind", "blocks", "noise_std"}}
# A point closer than this fraction of the smaller element side to the fault plane (inside its
# extent) is "on the fault": the dislocation field is discontinuous or singular there.
ON_FAULT_CLEARANCE = 1e-3


@dataclass(frozen=True)
class FaultGeometry:
    """The element grid the sensors see: the ``[fault]`` keys cutde needs (SI)."""

    nx: int
    nz: int
    length: float
    depth: float
    poisson: float

    @property
    def n(self) -> int:
        """Number of elements."""
        return self.nx * self.nz

    @property
    def clearance(self) -> float:
        """Least distance (m) from the fault plane of a sensor inside the fault's extent."""
        return ON_FAULT_CLEARANCE * min(self.length / self.nx, self.depth / self.nz)


@dataclass(frozen=True)
class Sensor:
    """One instrument of ``[[observer.sensors]]`` (see the module docstring).

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    key : str
        Where it was written, e.g. ``"observer.sensors[3]"`` (error messages).
    x, y, z : float or None
        Position (m; z depth, positive down) for the point sensors.
    component : str or None
        Velocity or strain-rate component for the point sensors.
    blocks : tuple of int or None
        ``(bx, bz)`` of a patch average.
    noise_std : float
        Noise standard deviation in the sensor's units (``UNITS[kind]``).
    """

    kind: str
    key: str
    x: float | None = None
    y: float | None = None
    z: float | None = None
    component: str | None = None
    blocks: tuple[int, int] | None = None
    noise_std: float = math.nan

    @property
    def unit(self) -> str:
        """Unit of the measurement (m/s or 1/s)."""
        return UNITS[self.kind]

    def to_mapping(self) -> dict[str, Any]:
        """The ``[[observer.sensors]]`` entry that reads back as this sensor."""
        out: dict[str, Any] = {"kind": self.kind}
        for name in ("x", "y", "z", "component"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        if self.blocks is not None:
            out["blocks"] = list(self.blocks)
        out["noise_std"] = self.noise_std
        return out


@dataclass(frozen=True, eq=False)
class SensorRows:
    """Rows of C_m of a sensor list with the noise of each row.

    Attributes
    ----------
    matrix : ndarray, shape (m, n)
        ``C_m`` (each row in its sensor's units per m/s of slip rate).
    noise_std : ndarray, shape (m,)
        Noise standard deviation of each row (the row's units).
    sensor_of_row : ndarray of int, shape (m,)
        Index of the sensor each row belongs to (a patch average gives several rows).
    """

    matrix: NDArray[np.float64]
    noise_std: NDArray[np.float64]
    sensor_of_row: NDArray[np.int64]


def _number(key: str, value: Any, unit: str = "m") -> float:
    if huge_integer(value):
        raise ParameterError(key, f"expected a finite number ({unit}), got an integer beyond "
                                  f"the float range ({FLOAT_RANGE})")
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not math.isfinite(value)):
        raise ParameterError(key, f"expected a finite number ({unit}), got {value!r}")
    return float(value)


def parse_sensor(entry: Any, key: str, geometry: FaultGeometry | None) -> Sensor:
    """Validate one sensor entry; errors name ``key.<field>``.

    Parameters
    ----------
    entry : mapping
        The TOML table (``kind`` and the kind's fields).
    key : str
        Its place in the file, e.g. ``"observer.sensors[3]"``.
    geometry : FaultGeometry or None
        The fault the point sensors are placed around (None: no ``[fault]`` section, only the
        on-fault averages are possible).
    """
    if not isinstance(entry, Mapping):
        raise ParameterError(key, f"expected a table with a kind (one of {', '.join(KINDS)})")
    kind = entry.get("kind")
    if kind not in KINDS:
        raise ParameterError(f"{key}.kind", f"expected one of {', '.join(KINDS)}, got {kind!r}")
    unknown = sorted(set(entry) - _KEYS[kind])
    if unknown:
        raise ParameterError(f"{key}.{unknown[0]}", f"unknown key for kind {kind!r}; expected "
                                                    f"one of {', '.join(sorted(_KEYS[kind]))}")
    noise = DEFAULT_NOISE[kind]
    if "noise_std" in entry:
        noise = _number(f"{key}.noise_std", entry["noise_std"], UNITS[kind])
        if not noise > 0:
            raise ParameterError(f"{key}.noise_std", f"expected a positive standard deviation "
                                                     f"({UNITS[kind]}), got {noise:g}")
    if kind == "fault_average":
        return Sensor(kind, key, noise_std=noise)
    if kind == "patch_average":
        blocks = entry.get("blocks")
        if not (isinstance(blocks, list) and len(blocks) == 2 and all(
                isinstance(b, int) and not isinstance(b, bool) and b > 0 for b in blocks)):
            raise ParameterError(f"{key}.blocks", f"expected [bx, bz], two positive integers, "
                                                  f"got {blocks!r}")
        return Sensor(kind, key, blocks=(blocks[0], blocks[1]), noise_std=noise)
    return _point_sensor(entry, key, kind, noise, geometry)


def _point_sensor(entry: Mapping[str, Any], key: str, kind: str, noise: float,
                  geometry: FaultGeometry | None) -> Sensor:
    if geometry is None:
        raise ParameterError(f"{key}.kind", f"{kind} needs the fault's elements and rock (a "
                                            f"[fault] section)")
    for name in ("x", "y") + (("z",) if kind == "borehole_strain" else ()):
        if name not in entry:
            raise ParameterError(f"{key}.{name}", "missing required key (m)")
    x, y = _number(f"{key}.x", entry["x"]), _number(f"{key}.y", entry["y"])
    z = _number(f"{key}.z", entry.get("z", 0.0))
    components = VELOCITY_COMPONENTS if kind == "surface_velocity" else STRAIN_COMPONENTS
    component = entry.get("component")
    if component not in components:
        raise ParameterError(f"{key}.component", f"expected one of {', '.join(components)}, "
                                                 f"got {component!r}")
    g = geometry
    inside_x = -g.clearance <= x <= g.length + g.clearance
    if kind == "surface_velocity":
        if z != 0:
            raise ParameterError(f"{key}.z", f"a surface station is on the free surface: "
                                             f"expected z = 0 (or no z), got {z:g} m")
        if inside_x and abs(y) < g.clearance:
            raise ParameterError(f"{key}.y", f"the station ({x:g}, {y:g}) is on the fault's "
                                             f"trace (0 <= x <= {g.length:g} m, y = 0), where "
                                             f"the surface displacement jumps; expected |y| >= "
                                             f"{g.clearance:g} m")
    else:
        if not z > 0:
            raise ParameterError(f"{key}.z", f"expected a depth z > 0 (m, positive down) for a "
                                             f"borehole point, got {z:g}")
        if inside_x and -g.clearance <= z <= g.depth + g.clearance and abs(y) < g.clearance:
            raise ParameterError(f"{key}.y", f"the point ({x:g}, {y:g}, {z:g}) is on a fault "
                                             f"element, where the strain is singular; expected "
                                             f"|y| >= {g.clearance:g} m")
    return Sensor(kind, key, x=x, y=y, z=z if kind == "borehole_strain" else None,
                  component=component, noise_std=noise)


def parse_sensors(entries: Any, key: str, geometry: FaultGeometry | None) -> tuple[Sensor, ...]:
    """Validate a list of sensor entries (``key[i]`` names entry i in errors)."""
    if not isinstance(entries, list) or not entries:
        raise ParameterError(key, "expected a non-empty array of tables ([[observer.sensors]] "
                                  "entries)")
    return tuple(parse_sensor(e, f"{key}[{i}]", geometry) for i, e in enumerate(entries))


def block_average_rows(element_x: NDArray[np.float64], element_z: NDArray[np.float64],
                       blocks: Sequence[int], key: str) -> NDArray[np.float64]:
    """One averaged slip-rate row per block of a bx x bz partition of the element grid.

    Blocks split the grid as evenly as possible (``floor(i bx / nx)``, like the wells); row
    ``bx_index + bx bz_index``.  ``key`` names the field in a :class:`ParameterError`.
    """
    n = element_x.size
    index = []
    for c, b in zip((element_x, element_z), blocks, strict=True):
        levels, inverse = np.unique(np.round(c, 9), return_inverse=True)
        if b > levels.size:
            raise ParameterError(key, f"blocks: {b} blocks along an axis of {levels.size} "
                                      f"elements")
        index.append(inverse * b // levels.size)
    group = index[0] + blocks[0] * index[1]
    C = np.zeros((blocks[0] * blocks[1], n))
    C[group, np.arange(n)] = 1.0
    return C / C.sum(axis=1, keepdims=True)


def _elastic_rows(sensors: Sequence[Sensor], geometry: FaultGeometry) -> NDArray[np.float64]:
    """Rows of the point sensors (in order), one cutde call per kind."""
    import cutde.halfspace

    g = geometry
    tris = fault_triangles(g.nx, g.nz, g.length, g.depth)
    per_element = tris.shape[0] // g.n
    out = np.empty((len(sensors), g.n))
    for kind, field, names in (("surface_velocity", cutde.halfspace.disp_matrix,
                                VELOCITY_COMPONENTS),
                               ("borehole_strain", cutde.halfspace.strain_matrix,
                                STRAIN_COMPONENTS)):
        idx = [i for i, s in enumerate(sensors) if s.kind == kind]
        if not idx:
            continue
        # cutde's half-space is z <= 0: depth d is z = -d
        obs = np.array([[sensors[i].x, sensors[i].y, -(sensors[i].z or 0.0)] for i in idx])
        values = field(np.ascontiguousarray(obs), tris, g.poisson)
        comp = np.array([names.index(sensors[i].component) for i in idx])
        # values[obs, component, triangle, slip]: strike slip (0) of the element's triangles
        strike = values[np.arange(len(idx)), comp, :, 0].reshape(len(idx), g.n, per_element)
        out[idx] = strike.sum(axis=2)
    return out


def _far_field(sensor: Sensor) -> str:
    """``key.x``, ``key.y`` or ``key.z`` of a point sensor: its largest coordinate."""
    coords = {name: abs(getattr(sensor, name) or 0.0) for name in ("x", "y", "z")}
    return f"{sensor.key}.{max(coords, key=coords.__getitem__)}"


def _where(sensor: Sensor) -> str:
    """``(x, y)`` or ``(x, y, z)`` of a point sensor, as messages write it."""
    coords = [sensor.x, sensor.y] + ([sensor.z] if sensor.z is not None else [])
    return "(" + ", ".join(f"{c:g}" for c in coords) + ")"


def sensor_rows(sensors: Sequence[Sensor], geometry: FaultGeometry | None,
                element_x: NDArray[np.float64] | None = None,
                element_z: NDArray[np.float64] | None = None, n: int | None = None
                ) -> SensorRows:
    """C_m of a sensor list (module docstring), rows in sensor order.

    Parameters
    ----------
    sensors : sequence of Sensor
    geometry : FaultGeometry or None
        Needed by the point sensors.
    element_x, element_z : ndarray or None
        The element grid (``[geometry]``), needed by patch averages.
    n : int or None
        Number of elements when there is no geometry (fault averages only).
    """
    n = geometry.n if geometry is not None else (element_x.size if element_x is not None else n)
    if n is None:
        raise ValueError("sensor_rows needs the geometry or the number of elements")
    point = [s for s in sensors if s.kind in ("surface_velocity", "borehole_strain")]
    elastic = iter(_elastic_rows(point, geometry) if point else ())
    rows: list[NDArray[np.float64]] = []
    noise: list[float] = []
    owner: list[int] = []
    for i, s in enumerate(sensors):
        if s.kind == "fault_average":
            block = np.full((1, n), 1.0 / n)
        elif s.kind == "patch_average":
            if element_x is None or element_z is None:
                raise ParameterError(f"{s.key}.blocks", "needs the element grid (geometry."
                                                        "element_x, element_z, or a [fault] "
                                                        "section)")
            block = block_average_rows(element_x, element_z, s.blocks, f"{s.key}.blocks")
        else:
            block = next(elastic)[None, :]
            if not np.all(np.isfinite(block)):
                raise ParameterError(_far_field(s), f"the {s.kind} at {_where(s)} m gives a "
                                                    f"row of C_m that is not finite (NaN or "
                                                    f"inf: the elastic kernel overflows so "
                                                    f"far out); expected a position nearer "
                                                    f"the fault")
        rows.append(block)
        noise += [s.noise_std] * block.shape[0]
        owner += [i] * block.shape[0]
    return SensorRows(np.vstack(rows), np.array(noise), np.array(owner, dtype=np.int64))
