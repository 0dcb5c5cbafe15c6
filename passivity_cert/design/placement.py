"""Sensor placement: the fewest sensors of a candidate set for which the observer certifies.

The observer certifies on the paper's fault only with a **passive** injection (docs/observer.md
section 8): ``G1 = -(K0^or)^{-1} C_m^T gamma``, ``G2 = M0^{-1} C_m^T delta`` adds the stiffness
``gamma C_m^T C_m`` to the estimate, the error's stiffness at slip factor s is
``K0^or + s W0 + gamma C_m^T C_m`` and the estimate's friction problem stays well posed.  By
Finsler's lemma such a gamma exists iff the onset stiffness ``S = K0^or + W0`` is positive
definite on ``ker C_m``.  The placement margin of a sensor set is therefore

    phi(C) = lambda_min(Z^T S Z),   Z an orthonormal basis of ker C   (Pa/m),

and the selection works on it:

* **monotone**: adding a sensor shrinks ker C, so phi never decreases (Courant-Fischer: the
  minimum of the Rayleigh quotient over a smaller subspace); more precisely every eigenvalue
  of the restriction increases (Cauchy interlacing), so the deficit
  ``F(C) = sum_i min(mu_i(C) - tau, 0)`` (mu_i the eigenvalues of ``Z^T S Z``, tau the target
  margin) is monotone too, ``F <= 0``, and ``F = 0`` iff ``phi >= tau``;
* **lower bound** on the count: a subspace on which S is positive definite has dimension at
  most ``n_+(S)``, so ``phi > 0`` needs ``rank C >= n_-(S) + n_0(S)`` sensors (6 on the paper's
  fault, its six unstable sliding modes);
* **greedy** on F (one sensor at a time, the one that reduces the deficit most) until
  ``phi >= tau``; the certificate is then tried on the greedy prefixes from the first with
  ``phi > 0`` on, and the first that certifies is the layout.  F is monotone but
  not submodular, so greedy has no general approximation ratio (Summers, Cortesi & Lygeros
  2016, IEEE TCNS 3(1) 91-101, show that minimum-eigenvalue metrics are not submodular; Bian et
  al. 2017, ICML, bound greedy by the submodularity ratio): the count it returns is an upper
  bound, the inertia bound a lower bound, and the gap between them is reported.  When they meet
  the layout has the fewest sensors possible.  (The convex relaxation of Joshi & Boyd 2009,
  IEEE TSP 57(2) 451-462, would give a tighter bound at the cost of an n x n SDP per count.)
* **proof**: phi is only the selection rule.  The chosen layout gets its gains from
  :func:`~passivity_cert.design.sliding_gains.design_sliding_observer` (rows weighted by their
  noise, ``C_m / sigma``, so that the injection ``gamma C^T C`` weighs each sensor by its
  inverse noise variance) and the whole certificate (:func:`passivity_cert.certify.certify`,
  every check) is run on the parameter set as written: "certified" is that certificate.

The paper's fault is mirror symmetric along strike; a set of mirror-symmetric rows has phi < 0
whatever its size (it cannot see the antisymmetric unstable modes, docs/sensors.md section 3),
so the greedy choice is asymmetric where it matters.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from passivity_cert.checks.sliding_observer import onset_weakening
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.parameters import ParameterSet, parameters_from_dict
from passivity_cert.model.sensors import (
    STRAIN_COMPONENTS,
    VELOCITY_COMPONENTS,
    FaultGeometry,
    Sensor,
    parse_sensor,
    sensor_rows,
)
from passivity_cert.results import Certificate, Margin, Status

__all__ = [
    "DEFAULT_MAX_SENSORS",
    "Placement",
    "PlacementStep",
    "expand_candidates",
    "fault_geometry",
    "finsler_margin",
    "greedy_placement",
    "load_candidates",
    "onset_stiffness",
    "place_sensors",
]

DEFAULT_MAX_SENSORS = 12
# Target placement margin tau, as a fraction of the largest eigenvalue of S (Pa/m).
DEFAULT_TARGET_FRACTION = 0.01
# A candidate row with less than this share of its norm outside the chosen rows' span adds
# nothing (it is numerically in their span).
NEW_DIRECTION_TOLERANCE = 1e-6
# Doubles per batched eigenvalue call (chunk x d x d): at most 64 candidates, about 320 MB.
BATCH_DOUBLES = 4e7
CHUNK = 64
_CANDIDATE_KEYS = ("sensors", "surface_grid", "borehole_grid", "well_boreholes")
OUTPUT_CHECKS = ("observer_hurwitz", "observer_sliding_detectable", "observer_sliding_hurwitz",
                 "observer_friction_well_posed")
"""The checks that read C_m; the others do not change with the sensors."""


def onset_stiffness(params: ParameterSet) -> NDArray[np.float64]:
    """``S = K0^or + W0`` (Pa/m), symmetrised: the error's stiffness at the onset of slip."""
    S = np.asarray(params.nominal_stiffness, dtype=float) + np.diag(onset_weakening(params).value)
    return 0.5 * (S + S.T)


def _kernel_basis(rows: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Orthonormal basis of the null space of ``rows`` (n x 0 ... n x n)."""
    if rows.shape[0] == 0:
        return np.eye(n)
    return scipy.linalg.null_space(rows / np.linalg.norm(rows, axis=1, keepdims=True))


def finsler_margin(S: NDArray[np.float64], rows: NDArray[np.float64]) -> float:
    """``phi = lambda_min(Z^T S Z)`` on ``ker rows`` (Pa/m; +inf when the kernel is {0}).

    Positive iff some gamma makes ``S + gamma rows^T rows`` positive definite (Finsler).
    """
    Z = _kernel_basis(rows, S.shape[0])
    if Z.shape[1] == 0:
        return math.inf
    return float(np.linalg.eigvalsh(Z.T @ S @ Z)[0])


def _deficits(SZ: NDArray[np.float64], U: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    """``F`` after adding each candidate: ``SZ`` the restriction of S to the current kernel (d x
    d), ``U`` (d x N) the candidates' components in it (unit columns).  The restriction to
    ``u^perp`` is ``(H SZ H)[1:, 1:]`` with the Householder reflection ``H u = e_1``."""
    d, N = U.shape
    chunk = max(1, min(CHUNK, int(BATCH_DOUBLES // (d * d))))
    out = np.empty(N)
    for start in range(0, N, chunk):
        u = U[:, start:start + chunk].T                          # (k, d)
        v = u.copy()
        v[:, 0] -= np.where(u[:, 0] >= 0, -1.0, 1.0)             # h ~ u + sign(u0) e1
        h = v / np.linalg.norm(v, axis=1, keepdims=True)
        Sh = h @ SZ
        hSh = np.einsum("ij,ij->i", h, Sh)
        A = (SZ[None] - 2 * h[:, :, None] * Sh[:, None, :] - 2 * Sh[:, :, None] * h[:, None, :]
             + 4 * hSh[:, None, None] * h[:, :, None] * h[:, None, :])
        mu = np.linalg.eigvalsh(A[:, 1:, 1:])
        out[start:start + chunk] = np.minimum(mu - tau, 0.0).sum(axis=1)
    return out


@dataclass(frozen=True)
class PlacementStep:
    """One sensor added by the greedy selection: the count, the candidate row added, the
    margin phi (Pa/m) and the deficit F (Pa/m) after it."""

    count: int
    added: int
    margin: float
    deficit: float


def greedy_placement(S: NDArray[np.float64], rows: NDArray[np.float64], tau: float,
                     max_sensors: int, *, progress: Callable[[PlacementStep], None] | None = None
                     ) -> tuple[list[int], list[PlacementStep]]:
    """Greedy on the deficit F (module docstring) until ``phi >= tau`` or ``max_sensors``.

    Parameters
    ----------
    S : ndarray (n, n)
        Symmetric onset stiffness (Pa/m).
    rows : ndarray (N, n)
        Candidate rows (any scaling: F depends on the span only).
    tau : float
        Target margin (Pa/m), > 0.
    max_sensors : int
        Most sensors chosen.
    progress : callable or None
        Called with every step.

    Returns
    -------
    chosen : list of int
        Candidate indices, in the order chosen.
    steps : list of PlacementStep
        One per sensor added (margin against the count).
    """
    n = S.shape[0]
    norms = np.linalg.norm(rows, axis=1, keepdims=True)
    unit = rows / np.where(norms > 0, norms, 1.0)     # a zero row adds no direction
    chosen: list[int] = []
    steps: list[PlacementStep] = []
    Z = np.eye(n)
    while len(chosen) < max_sensors:
        SZ = Z.T @ S @ Z
        mu = np.linalg.eigvalsh(SZ)
        if np.minimum(mu - tau, 0.0).sum() == 0.0:
            break
        U = Z.T @ unit.T                                         # (d, N)
        share = np.linalg.norm(U, axis=0)
        live = np.flatnonzero(share > NEW_DIRECTION_TOLERANCE)
        live = live[~np.isin(live, chosen)]
        if live.size == 0:
            break
        F = _deficits(SZ, U[:, live] / share[live], tau)
        best = int(live[int(np.argmax(F))])
        chosen.append(best)
        Z = _kernel_basis(unit[chosen], n)
        step = PlacementStep(len(chosen), best, finsler_margin(S, unit[chosen]),
                             float(np.max(F)))
        steps.append(step)
        if progress is not None:
            progress(step)
    return chosen, steps


# ---------------------------------------------------------------------------------------------
# candidate files


def _grid_sensors(spec: Mapping[str, Any], key: str, geometry: FaultGeometry
                  ) -> list[dict[str, Any]]:
    """Surface stations on a square grid within ``radius`` of the trace."""
    spacing, radius = (_positive(spec, name, key) for name in ("spacing", "radius"))
    components = _components(spec, key, VELOCITY_COMPONENTS, "strike")
    xs = np.arange(-radius, geometry.length + radius + 0.5 * spacing, spacing)
    ys = np.arange(-radius, radius + 0.5 * spacing, spacing)
    out = []
    for y in ys:
        for x in xs:
            dx = max(0.0, -x, x - geometry.length)
            if math.hypot(dx, y) > radius or (dx == 0 and abs(y) < geometry.clearance):
                continue
            out += [{"kind": "surface_velocity", "x": float(x), "y": float(y), "component": c,
                     **_noise(spec)} for c in components]
    return out


def _well_sensors(spec: Mapping[str, Any], key: str, params: ParameterSet
                  ) -> list[dict[str, Any]]:
    """Borehole points along each well (a vertical line at its block's centroid along strike,
    ``offsets`` m from the fault plane on both sides, every ``spacing`` m down to the block's
    centroid depth)."""
    spacing = _positive(spec, "spacing", key)
    offsets = spec.get("offsets")
    if not (isinstance(offsets, list) and offsets and all(
            isinstance(o, int | float) and not isinstance(o, bool) and o > 0 for o in offsets)):
        raise ParameterError(f"{key}.offsets", f"expected a list of positive distances (m) "
                                               f"from the fault plane, got {offsets!r}")
    components = _components(spec, key, STRAIN_COMPONENTS, "xy")
    if params.element_x is None or params.element_z is None:
        raise ParameterError(f"{key}", "needs the element grid (a [fault] section)")
    out = []
    for j in range(params.q):
        block = params.relation_matrix[:, j] != 0
        xw = float(np.mean(params.element_x[block]))
        bottom = float(np.mean(params.element_z[block]))
        for z in np.arange(0.5 * spacing, bottom + 1e-9, spacing):
            for off in offsets:
                for side in (1.0, -1.0):
                    out += [{"kind": "borehole_strain", "x": xw, "y": side * float(off),
                             "z": float(z), "component": c, **_noise(spec)}
                            for c in components]
    return out


def _borehole_grid(spec: Mapping[str, Any], key: str) -> list[dict[str, Any]]:
    """Borehole points at every (x, y, z) of the lists ``x``, ``y``, ``z`` (m)."""
    axes = []
    for name in ("x", "y", "z"):
        values = spec.get(name)
        if not (isinstance(values, list) and values and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in values)):
            raise ParameterError(f"{key}.{name}", f"expected a list of coordinates (m), got "
                                                  f"{values!r}")
        axes.append([float(v) for v in values])
    components = _components(spec, key, STRAIN_COMPONENTS, "xy")
    return [{"kind": "borehole_strain", "x": x, "y": y, "z": z, "component": c, **_noise(spec)}
            for x in axes[0] for y in axes[1] for z in axes[2] for c in components]


def _components(spec: Mapping[str, Any], key: str, allowed: tuple[str, ...], default: str
                ) -> list[str]:
    components = spec.get("components", [default])
    if not (isinstance(components, list) and components
            and all(c in allowed for c in components)):
        raise ParameterError(f"{key}.components", f"expected a list of {', '.join(allowed)}, "
                                                  f"got {components!r}")
    return components


def _positive(spec: Mapping[str, Any], name: str, key: str) -> float:
    value = spec.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ParameterError(f"{key}.{name}", f"expected a positive distance (m), got {value!r}")
    return float(value)


def _noise(spec: Mapping[str, Any]) -> dict[str, Any]:
    return {"noise_std": spec["noise_std"]} if "noise_std" in spec else {}


def expand_candidates(document: Mapping[str, Any], params: ParameterSet,
                      geometry: FaultGeometry) -> tuple[Sensor, ...]:
    """The candidate sensors of a parsed candidates file (``docs/sensors.md`` section 5).

    ``[[sensors]]`` entries are taken as written; ``[[surface_grid]]`` (``spacing``,
    ``radius``, ``components``), ``[[borehole_grid]]`` (lists ``x``, ``y``, ``z``,
    ``components``) and ``[[well_boreholes]]`` (``offsets``, ``spacing``, ``components``)
    generate them, each with an optional ``noise_std``.  Errors
    name the entry (``surface_grid[0].spacing``).
    """
    unknown = sorted(set(document) - set(_CANDIDATE_KEYS))
    if unknown:
        raise ParameterError(unknown[0], f"unknown key; a candidates file has "
                                         f"{', '.join(_CANDIDATE_KEYS)}")
    entries: list[tuple[str, Any]] = []
    for name in _CANDIDATE_KEYS:
        tables = document.get(name, [])
        if not isinstance(tables, list):
            raise ParameterError(name, "expected an array of tables ([[" + name + "]])")
        for i, spec in enumerate(tables):
            key = f"{name}[{i}]"
            if name == "sensors":
                entries.append((key, spec))
                continue
            if not isinstance(spec, Mapping):
                raise ParameterError(key, "expected a table")
            made = (_grid_sensors(spec, key, geometry) if name == "surface_grid"
                    else _borehole_grid(spec, key) if name == "borehole_grid"
                    else _well_sensors(spec, key, params))
            entries += [(f"{key}#{k}", e) for k, e in enumerate(made)]
    if not entries:
        raise ParameterError("sensors", "the candidates file lists no sensor")
    return tuple(parse_sensor(e, key, geometry) for key, e in entries)


def load_candidates(path: str | Path, params: ParameterSet,
                    geometry: FaultGeometry) -> tuple[Sensor, ...]:
    """Read and expand a candidates file (TOML; a bare name ending in ``_candidates.toml``
    that is not a file here reads the one shipped in ``passivity_cert/data``); a bad file
    raises :class:`ParameterError`."""
    from importlib import resources

    from passivity_cert.model.parameters import CANDIDATES_SUFFIX
    from passivity_cert.model.toml_files import parse_toml, read_toml_text

    where = Path(path)
    if (str(path) == where.name and not where.exists()
            and where.name.endswith(CANDIDATES_SUFFIX)):
        shipped = resources.files("passivity_cert.data").joinpath(where.name)
        if shipped.is_file():
            where = Path(str(shipped))
    document = parse_toml(read_toml_text(where, "--sensors", "a TOML candidates file"),
                          "--sensors")
    return expand_candidates(document, params, geometry)


# ---------------------------------------------------------------------------------------------
# the whole synthesis


@dataclass(frozen=True)
class Placement:
    """A sensor layout chosen from candidates, its gains and its certificate.

    Attributes
    ----------
    status : Status
        PASS when the whole certificate of the written parameter set passes.
    margin : Margin
        The placement margin phi of the chosen layout (Pa/m; relative: phi / tau).
    method : str
        How the layout was chosen and proved.
    witness : dict or None
        On failure: the best margin reached, the layout and the failing checks.
    sensors : tuple of Sensor
        The chosen sensors.
    candidates : tuple of Sensor
    steps : tuple of PlacementStep
        Margin against the number of sensors (forward greedy).
    lower_bound : int
        ``n_-(S) + n_0(S)``: no layout with fewer sensors has phi > 0.
    document : dict
        The parameter document written (``[observer] sensors``, ``L1``, ``L2``).
    certificate : Certificate or None
        The whole certificate of the document (None when no layout reached it; the witness
        lists what failed for each layout tried).  A layout whose sensor checks
        (``OUTPUT_CHECKS``) pass while a check independent of C_m fails ends the search:
        more sensors cannot change that check.
    timing_s : dict
    """

    status: Status
    margin: Margin
    method: str
    witness: dict[str, Any] | None
    sensors: tuple[Sensor, ...]
    candidates: tuple[Sensor, ...]
    steps: tuple[PlacementStep, ...]
    lower_bound: int
    document: dict[str, Any]
    certificate: Certificate | None
    timing_s: dict[str, float]

    @property
    def passed(self) -> bool:
        return self.status is Status.PASS


def fault_geometry(params: ParameterSet) -> FaultGeometry:
    """The elements the candidates see (the ``[fault]`` section of ``params``)."""
    from passivity_cert.model.fault import FaultSpec

    if "fault" not in params.raw:
        raise ParameterError("fault", "sensor placement needs a [fault] section (the elements "
                                      "the candidates see)")
    spec = FaultSpec.from_mapping(params.raw["fault"])
    return FaultGeometry(spec.nx, spec.nz, spec.length, spec.depth, spec.poisson)


def _document(source: Mapping[str, Any], sensors: Sequence[Sensor], L1: NDArray[np.float64],
              L2: NDArray[np.float64]) -> dict[str, Any]:
    """``source`` (the file as written) with the observer's output replaced by ``sensors``."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in source.items()}
    observer = {k: v for k, v in out.get("observer", {}).items() if k not in ("output",
                                                                               "sensors")}
    observer["sensors"] = [s.to_mapping() for s in sensors]
    observer["L1"], observer["L2"] = L1.tolist(), L2.tolist()
    out["observer"] = observer
    return out


def _gains(params: ParameterSet, say: Callable[[str], None]) -> Any:
    """The sliding design for the physical rows: designed on the noise-weighted rows
    ``C_m / sigma``, gains returned for ``C_m`` (column j divided by sigma_j)."""
    from passivity_cert.design.sliding_gains import design_sliding_observer

    sigma = np.asarray(params.output_noise, dtype=float)
    weighted = replace(params, output=params.output / sigma[:, None])
    design = design_sliding_observer(weighted, progress=say)
    return replace(design, L1=design.L1 / sigma[None, :], L2=design.L2 / sigma[None, :])


def place_sensors(params: ParameterSet, source: Mapping[str, Any],
                  candidates: Sequence[Sensor], *, max_sensors: int = DEFAULT_MAX_SENSORS,
                  target: float | None = None, log: TextIO | None = None) -> Placement:
    """Choose, design and certify a sensor layout (module docstring).

    Parameters
    ----------
    params : ParameterSet
        The plant, friction, nominal model and epsilon (its own output is ignored).
    source : mapping
        The parameter file as written (before the ``[fault]`` expansion): the written file
        is ``source`` with ``[observer] sensors``, ``L1``, ``L2`` replaced.
    candidates : sequence of Sensor
    max_sensors : int
        Most sensors chosen.
    target : float or None
        Target placement margin tau (Pa/m); None: ``DEFAULT_TARGET_FRACTION`` of the largest
        eigenvalue of S.
    log : text stream or None
        Progress (margin against the number of sensors, the designs tried; the CLI passes
        stderr); None: silent.
    """
    from passivity_cert.certify import certify

    t0 = time.perf_counter()

    def say(text: str) -> None:
        if log is not None:
            log.write(f"{text} [{time.perf_counter() - t0:.1f} s]\n")
            log.flush()

    def relay(text: str) -> None:           # the design's lines carry their own time
        if log is not None:
            log.write(text + "\n")
            log.flush()

    geometry = fault_geometry(params)

    def rows_of(sensors: Sequence[Sensor]) -> Any:
        return sensor_rows(sensors, geometry, params.element_x, params.element_z)

    built = rows_of(candidates)
    S = onset_stiffness(params)
    eig = np.linalg.eigvalsh(S)
    lower = int(np.sum(eig <= 0))
    tau = float(DEFAULT_TARGET_FRACTION * eig[-1]) if target is None else float(target)
    if not (math.isfinite(tau) and tau > 0):
        raise ParameterError("--target-margin", f"expected a positive margin (Pa/m), got {tau}")
    if max_sensors < 1:
        raise ParameterError("--max-sensors", f"expected a positive count, got {max_sensors}")
    say(f"placement: {len(candidates)} candidates ({built.matrix.shape[0]} rows); K0 + W0 has "
        f"{lower} non-positive eigenvalues, so at least {lower} sensors; target margin "
        f"{tau:.4g} Pa/m")
    owner = built.sensor_of_row

    def progress(step: PlacementStep) -> None:
        s = candidates[owner[step.added]]
        say(f"  {step.count:3d} sensors: margin {step.margin:+.4g} Pa/m, added {s.key} "
            f"{_describe(s)}")

    order, steps = greedy_placement(S, built.matrix, tau, max_sensors, progress=progress)
    timing = {"selection": time.perf_counter() - t0}
    method = (f"greedy on the Finsler deficit of K0^or + W0 on ker C_m (target {tau:.4g} "
              f"Pa/m; lower bound {lower} sensors by inertia); gains from "
              f"design_sliding_observer on C_m / sigma; proof: the whole certificate of the "
              f"written parameter set, tried on the greedy prefixes with a positive margin")

    def layout(k: int) -> tuple[Sensor, ...]:
        return tuple(candidates[i] for i in dict.fromkeys(int(owner[j]) for j in order[:k]))

    tried: list[dict[str, Any]] = []
    best: tuple[Sensor, ...] = layout(len(order))
    for step in steps:
        if not step.margin > 0:
            continue
        chosen = layout(step.count)
        rows = rows_of(chosen)
        trial = replace(params, output=rows.matrix, output_noise=rows.noise_std,
                        sensors=chosen)
        say(f"{len(chosen)} sensors (margin {step.margin:+.4g} Pa/m): designing the gains")
        design = _gains(trial, relay)
        document = _document(source, chosen, design.L1, design.L2)
        if not design.certified:
            tried.append({"sensors": len(chosen), "margin": step.margin,
                          "failed_checks": [c.id for c in design.checks if not c.passed]})
            continue
        say(f"{len(chosen)} sensors: {design.method}; the whole certificate of the written "
            f"parameter set ...")
        cert = certify(parameters_from_dict(document, source=params.source))
        timing["total"] = time.perf_counter() - t0
        margin = Margin(step.margin, step.margin / tau, "Pa/m")
        if cert.certified:
            return Placement(Status.PASS, margin, method, None, chosen, tuple(candidates),
                             tuple(steps), lower, document, cert, timing)
        failed = [c.id for c in cert.checks if not c.passed]
        tried.append({"sensors": len(chosen), "margin": step.margin, "failed_checks": failed})
        if not set(failed) & set(OUTPUT_CHECKS):        # more sensors cannot change these
            witness = {"best_margin": step.margin, "layout": [s.to_mapping() for s in chosen],
                       "tried": tried,
                       "reason": (f"every check that depends on the sensors passes, but "
                                  f"{', '.join(failed)} (independent of C_m) fails for this "
                                  f"parameter set")}
            return Placement(Status.FAIL, margin, method, witness, chosen, tuple(candidates),
                             tuple(steps), lower, document, cert, timing)
    zero = np.zeros((params.n, rows_of(best).matrix.shape[0]))
    phi = steps[-1].margin if steps else float(eig[0])
    timing["total"] = time.perf_counter() - t0
    witness = {"best_margin": phi, "layout": [s.to_mapping() for s in best], "tried": tried,
               "reason": ("no greedy prefix certifies" if tried else
                          "no subset of the candidates found carries a passive injection "
                          "(K0^or + W0 not positive definite on ker C_m)")}
    return Placement(Status.FAIL, Margin(phi, phi / tau, "Pa/m"), method, witness, best,
                     tuple(candidates), tuple(steps), lower, _document(source, best, zero, zero),
                     None, timing)


def _describe(s: Sensor) -> str:
    if s.kind == "surface_velocity":
        return f"station ({s.x:g}, {s.y:g}) {s.component}"
    if s.kind == "borehole_strain":
        return f"borehole ({s.x:g}, {s.y:g}, {s.z:g}) e_{s.component}"
    return s.kind if s.blocks is None else f"{s.kind} {list(s.blocks)}"
