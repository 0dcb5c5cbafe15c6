"""The shared experiment runner: options, cache, output directory, summary.json, human summary.

Every experiment module defines an :class:`Experiment`; :func:`run` executes it the same way for
the command line (``python -m experiments NAME``), for ``paper_figs`` and for the tests.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from experiments import cache
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operator_base import DENSE, FFT, HMATRIX
from passivity_cert.model.parameters import ParameterSet, load_parameters
from passivity_cert.outpaths import nonempty_path, output_directory
from passivity_cert.report import format_number
from passivity_cert.results import jsonable as _jsonable

__all__ = ["OPERATOR_OPTION", "OPTION_RULES", "Experiment", "ExperimentError", "RunContext",
           "RunOutput", "add_progress_option", "default_out", "integrate", "jsonable",
           "override_options", "run", "show_progress"]

Results = dict[str, Any]

jsonable = partial(_jsonable, nonfinite="null")
"""Plain-JSON form for summaries: numpy values, paths, containers; NaN/inf -> None."""
"""Named simulation results (``sim.result.SimulationResult``) of one experiment."""


class ExperimentError(ValueError):
    """Invalid experiment input (unknown name, bad option, bad parameter file)."""


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` the ``--progress`` / ``--no-progress`` pair of the long-running commands
    (``python -m experiments NAME``, ``python -m paper_figs``); unset, it is ``None`` and
    :func:`show_progress` decides.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="show progress on stderr (the simulator's progress bar, what is "
                             "simulated or reused from the cache); default: on when stderr is "
                             "a terminal")


def show_progress(flag: bool | None, stream: TextIO | None = None) -> bool:
    """Whether to show progress: ``flag`` when given (``--progress`` / ``--no-progress``), else
    whether ``stream`` (default stderr, where progress goes) is a terminal.

    Parameters
    ----------
    flag : bool or None
        The command line's choice, None when neither option was given.
    stream : text stream or None
        Where progress is written; default ``sys.stderr``.

    Returns
    -------
    bool
    """
    if flag is not None:
        return flag
    return bool((sys.stderr if stream is None else stream).isatty())


@dataclass(frozen=True)
class RunContext:
    """How to run a simulation: progress bar, and the checkpoint file of its cache entry.

    A time-stepping run writes ``checkpoint`` often enough to lose at most max(1 % of the wall
    time so far, 5 s) of work (``sim.timestepping.checkpoint.CheckpointPolicy``) and resumes
    from it when it exists (an interrupted long run continues where it stopped); the runner
    deletes it once the result is stored.
    """

    progress: bool = False
    checkpoint: Path | None = None

    def timestepping_options(self) -> dict[str, Any]:
        """Keyword arguments for ``sim.timestepping.integrate``."""
        opts: dict[str, Any] = {"progress": self.progress}
        if self.checkpoint is not None:
            from sim.timestepping.checkpoint import CheckpointPolicy

            opts["checkpoint"] = CheckpointPolicy(self.checkpoint)
            if self.checkpoint.exists():
                opts["resume"] = self.checkpoint
        return opts


@dataclass(frozen=True)
class Experiment:
    """One experiment of Section 6 / the theorems, as the runner executes it.

    Attributes
    ----------
    name, description : str
        Command-line name and one-line description.
    options : callable
        ``options(quick) -> dict`` of JSON-able settings (time span, tolerances...); part of the
        cache key.
    simulate : callable
        ``simulate(params, options, context) -> (results, extras)``: the expensive part, cached
        (``context`` is a :class:`RunContext`).
        ``results`` maps names to simulation results, ``extras`` is a JSON-able dict.
    summarize : callable
        ``summarize(params, results, extras, options) -> dict`` of verdict fields (cheap).
    figures : callable
        ``figures(params, results, summary, out_dir) -> list[Path]``.
    main_result : str
        The result whose trajectory fills the common summary fields.
    default_parameters : Path or None
        Parameter file used when none is given (None: the embedded paper fault).
    finished : tuple of str
        The simulation statuses that count as a finished simulation (``"stopped"`` too for an
        experiment whose terminal monitor ending a run is an outcome it predicts).
    operators : tuple of str
        The operator kinds of K_s the experiment can run on (``--set operator``): every kind,
        or only ``"dense"`` for one that simulates parameter sets of its own (stored kernels).
    check_parameters : callable or None
        ``check_parameters(params, options)``: the option checks that need the parameter set
        and cost little (raising :class:`ExperimentError`), run before anything is created.
    """

    name: str
    description: str
    options: Callable[[bool], dict[str, Any]]
    simulate: Callable[[ParameterSet, dict[str, Any], RunContext],
                       tuple[Results, dict[str, Any]]]
    summarize: Callable[[ParameterSet, Results, dict[str, Any], dict[str, Any]], dict[str, Any]]
    figures: Callable[[ParameterSet, Results, dict[str, Any], Path], list[Path]]
    main_result: str
    default_parameters: Path | None = None
    finished: tuple[str, ...] = ("success",)
    operators: tuple[str, ...] = (DENSE, FFT, HMATRIX)
    check_parameters: Callable[[ParameterSet, dict[str, Any]], None] | None = None


@dataclass(frozen=True)
class RunOutput:
    """What one run produced: the summary (as written to summary.json), results, figure paths."""

    summary: dict[str, Any]
    results: Results
    figures: tuple[Path, ...]
    out_dir: Path
    cached: bool
    params: ParameterSet | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def confirmed(self) -> bool:
        """True when the simulations succeeded and every verdict is ``confirmed``."""
        return bool(self.summary.get("all_confirmed"))


def integrate(system: Any, t_span: tuple[float, float], x0: Any, *, method: str,
              controller: Any = None, **opts: Any) -> Any:
    """Run the simulator's integrator named ``method`` (the contracts of the ``sim`` package).

    ``"events"``: ``sim.events.integrate`` (exact stick/slip events); ``"timestepping"``:
    ``sim.timestepping.integrate`` (Moreau-Jean with exact LCP); ``"auto"``: ``sim.simulate``
    (switches between the two): ``opts`` are then the time-stepping segments' options, the
    event-driven segments take ``rtol`` from them, ``policy`` is the ``sim.AutoPolicy``,
    ``progress`` is one bar over the run, and
    there is no checkpoint (a run under the auto policy does not resume).
    """
    if method == "events":
        from sim.events import integrate as integrator
    elif method == "timestepping":
        from sim.timestepping import integrate as integrator
    elif method == "auto":
        from sim import simulate

        segments = {k: v for k, v in opts.items() if k not in ("progress", "checkpoint",
                                                                "resume", "policy")}
        return simulate(system, t_span, x0, controller=controller, method="auto",
                        rtol=segments.get("rtol"), policy=opts.get("policy"),
                        timestepping_options=segments,
                        progress=bool(opts.get("progress", False)))
    else:
        raise ExperimentError(f"method: expected events, timestepping or auto, got {method!r}")
    return integrator(system, t_span, x0, controller=controller, **opts)


OPERATOR_OPTION = "operator"
"""The ``--set`` key of every experiment that chooses how the parameter set's K_s is built
(``fault.operator``, docs/operators.md); not an option of the experiment's own table."""


def _load_params(experiment: Experiment, params: ParameterSet | str | Path | None,
                 overrides: Mapping[str, Any] | None, operator: Any = None) -> ParameterSet:
    if isinstance(params, ParameterSet):
        if overrides or operator is not None:
            what = "param_overrides" if overrides else f"--set {OPERATOR_OPTION}"
            raise ExperimentError(f"{what}: expected a parameter file, not a loaded "
                                  f"ParameterSet, to apply them to")
        p = params
    else:
        path = params if params is not None else experiment.default_parameters
        try:
            p = load_parameters(path, overrides, operator=operator)
        except ParameterError as exc:
            if exc.key != OPERATOR_OPTION:
                raise
            raise ExperimentError(f"--set {exc}") from None
    if p.operator not in experiment.operators:
        raise ExperimentError(f"--set {OPERATOR_OPTION}: {experiment.name} runs only on "
                              f"{', '.join(map(repr, experiment.operators))} parameter sets "
                              f"(it simulates parameter sets of its own), got "
                              f"{p.operator_choice.statement}")
    return p


def default_out(experiment: Experiment, quick: bool,
                params: ParameterSet | str | Path | None = None) -> Path:
    """The default output directory: ``results/NAME``, ``results/NAME-STEM`` for a parameter
    file named ``STEM.toml`` (so that runs on different files do not overwrite each other),
    with ``-quick`` appended for the quick variant.

    Parameters
    ----------
    experiment : Experiment
    quick : bool
    params : ParameterSet, path or None
        The parameter file given (a path or an embedded set's name); None or a loaded
        ParameterSet: the experiment's own default, no STEM.
    """
    name = experiment.name
    if isinstance(params, str | Path):
        name += f"-{Path(params).stem}"
    return Path("results") / (name + ("-quick" if quick else ""))


def _cached_results(entry: Path, names: list[str] | None) -> tuple[Results, dict] | None:
    from sim.result import SimulationResult

    manifest = entry / "manifest.json"
    if not manifest.exists():
        return None
    meta = json.loads(manifest.read_text())
    results = {name: SimulationResult.load(entry / f"{name}.npz") for name in meta["results"]}
    if names is not None and set(names) - set(results):
        return None
    return results, meta.get("extras", {})


def _store(entry: Path, results: Results, extras: dict[str, Any]) -> None:
    tmp = entry.with_name(entry.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, res in results.items():
        res.save(tmp / f"{name}.npz")
    (tmp / "manifest.json").write_text(json.dumps(
        {"results": list(results), "extras": jsonable(extras)}, indent=1))
    shutil.rmtree(entry, ignore_errors=True)
    tmp.rename(entry)


def _write_result(res: Any, entry: Path | None, out_dir: Path, name: str) -> None:
    """``name.npz`` / ``name.json`` of a result into ``out_dir``: copied from the cache entry
    when it holds them (the same bytes, without compressing a large trajectory twice), else
    written by ``SimulationResult.save``."""
    stored = [] if entry is None else [entry / f"{name}{suffix}" for suffix in (".npz", ".json")]
    if not stored or not all(path.exists() for path in stored):
        res.save(out_dir / f"{name}.npz")
        return
    for path in stored:
        shutil.copyfile(path, out_dir / path.name)


POSITIVE_OPTIONS = frozenset({"t_end", "t_end_days", "duration_s", "rtol", "atol", "h0",
                              "h_max_s"})
"""Options of any experiment that are time spans, tolerances or step sizes: a value given for
one must be a positive finite number (``rtol`` below 1; ``atol`` may be a mapping where its
default is one, :data:`ATOL_KEYS`)."""

ATOL_KEYS = ("slip", "displacement", "velocity", "controller")
"""The keys of a mapping ``atol`` (``sim.timestepping.integrate``), each a positive number."""

METHODS = ("events", "timestepping", "auto")
"""The integrators of :func:`integrate` (``--set method``)."""

STEP_MATRICES = ("auto", "dense", "krylov")
"""``--set step_matrices`` (``sim.loop_memory.choose_step_matrices``)."""

Rule = Callable[[Any, Any], str | None]
"""``rule(value, default)``: None when ``value`` is valid for an option whose default is
``default``, else what was expected (``"a positive number (like 60.0)"``)."""


def _show(value: Any) -> str:
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_finite(value: Any) -> bool:
    return _is_number(value) and math.isfinite(value)


def _positive(value: Any, default: Any) -> str | None:
    if _is_finite(value) and value > 0:
        return None
    return f"a positive number (like {json.dumps(default)})"


def _rtol(value: Any, default: Any) -> str | None:
    if _is_finite(value) and 0 < value < 1:
        return None
    return f"a positive number below 1 (like {json.dumps(default)})"


def _atol(value: Any, default: Any) -> str | None:
    if not isinstance(default, Mapping):
        return _positive(value, default)
    if _is_finite(value) and value > 0:
        return None
    if not isinstance(value, Mapping):
        return (f"a positive number or a mapping of {', '.join(ATOL_KEYS)} to positive "
                f"numbers (like {json.dumps(default)})")
    for key, entry in value.items():
        if key not in ATOL_KEYS:
            return f"keys among {', '.join(ATOL_KEYS)} (unknown: {_show(key)})"
        if not (_is_finite(entry) and entry > 0):
            return (f"a positive number for {json.dumps(key)} (like "
                    f"{_show(default.get(key, default))})")
    return None


def _non_negative(unit: str) -> Rule:
    def rule(value: Any, default: Any) -> str | None:
        if _is_finite(value) and value >= 0:
            return None
        return f"a number >= 0{unit} (like {json.dumps(default)})"
    return rule


def _fraction(closed_low: bool, closed_high: bool, what: str) -> Rule:
    low, high = "[" if closed_low else "(", "]" if closed_high else ")"

    def rule(value: Any, default: Any) -> str | None:
        if _is_finite(value) and (value >= 0 if closed_low else value > 0) and (
                value <= 1 if closed_high else value < 1):
            return None
        return f"{what} in {low}0, 1{high} (like {json.dumps(default)})"
    return rule


def _seed(value: Any, default: Any) -> str | None:
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return None
    return f"a seed, an integer >= 0 (like {json.dumps(default)})"


def _flag(value: Any, default: Any) -> str | None:
    return None if isinstance(value, bool) else "true or false"


def _choice(values: tuple[str, ...]) -> Rule:
    def rule(value: Any, default: Any) -> str | None:
        if isinstance(value, str) and value in values:
            return None
        return f"one of {', '.join(json.dumps(v) for v in values)}"
    return rule


def _label(value: Any, default: Any) -> str | None:
    if value == default:
        return None
    return (f"{json.dumps(default)} (what this experiment simulates, stated in its summary; "
            f"not a choice)")


def _designs(value: Any, default: Any) -> str | None:
    """The default lists the embedded designs, the uncertified one (the main result) first
    (``experiments.observer_discrimination.designs``)."""
    known = list(default)
    expected = (f"a list of distinct designs among {', '.join(map(json.dumps, known))}, "
                f"{json.dumps(known[0])} included (the main result)")
    if (isinstance(value, list) and all(isinstance(v, str) and v in known for v in value)
            and len(set(value)) == len(value) and known[0] in value):
        return None
    return expected


OPTION_RULES: dict[str, Rule] = {
    "t_end": _positive, "t_end_days": _positive, "duration_s": _positive, "h0": _positive,
    "h_max_s": _positive, "rtol": _rtol, "atol": _atol,
    "method": _choice(METHODS), "step_matrices": _choice(STEP_MATRICES),
    "law": _label, "loop": _label,
    "observer": _flag, "sensor_noise": _flag, "mirror": _flag,
    "perturbation": _positive, "scale": _positive,
    "tail": _fraction(False, True, "a fraction of the run"),
    "initial_estimate_error": _non_negative(" (m)"),
    "asymmetry": _fraction(True, False, "a relative size"),
    "asymmetry_seed": _seed, "noise_seed": _seed,
    "stop_slip_error": _non_negative(" (relative to d_max; 0: never stop)"),
    "designs": _designs,
}
"""The rule of every option of every experiment (:func:`override_options`), by its key."""


def _like_default(value: Any, default: Any) -> str | None:
    """The fallback for an option without a rule: a value of its default's JSON type."""
    if isinstance(default, bool) != isinstance(value, bool) or (
            _is_number(default) and not _is_number(value)) or (
            isinstance(default, str) and not isinstance(value, str)):
        return f"a value like {_show(default)}"
    return None


def _combinations(options: Mapping[str, Any]) -> None:
    """Options valid one by one that do not go together."""
    if options.get("method") == "events" and ("h0" in options or "h_max_s" in options):
        raise ExperimentError("--set method: expected \"timestepping\" or \"auto\" (this "
                              "experiment gives the integrator h0 and step options the "
                              "event-driven one does not take), got \"events\"")
    if options.get("observer") is False:
        given = [k for k in ("initial_estimate_error", "sensor_noise") if options.get(k)]
        if given:
            raise ExperimentError(f"--set {', '.join(given)}: only with the observer "
                                  f"(observer=true)")


def override_options(options: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` (an experiment's option table) with ``overrides`` (``--set``, or a sweep
    spec's ``set = {...}``) replacing entries, checked before any work: the one validation of
    the experiments' options.

    Only existing keys; each value by its key's rule (:data:`OPTION_RULES`): time spans, step
    sizes (:data:`POSITIVE_OPTIONS`), ``perturbation`` and ``scale`` positive finite numbers,
    ``rtol`` in (0, 1), ``atol`` a positive number or (where its default is a mapping) a
    mapping of :data:`ATOL_KEYS` to positive numbers, ``method`` and ``step_matrices`` one of
    :data:`METHODS` / :data:`STEP_MATRICES`, ``law`` and ``loop`` their default (labels),
    ``observer``, ``sensor_noise``, ``mirror`` true or false, ``tail`` in (0, 1],
    ``asymmetry`` in [0, 1), ``initial_estimate_error`` and ``stop_slip_error`` finite >= 0
    (0: none, never stop), the seeds integers >= 0, ``designs`` distinct embedded designs with
    the paper's; an option without a rule takes a value of its default's JSON type.  Then the
    combinations: ``method = "events"`` not where the table has ``h0`` / ``h_max_s`` (the
    time-stepping integrator's), ``initial_estimate_error`` and ``sensor_noise`` only with
    ``observer = true``.

    Raises
    ------
    ExperimentError
        Naming the option (``--set KEY``) and what was expected.
    """
    out = dict(options)
    for key, value in overrides.items():
        if key not in out:
            raise ExperimentError(f"--set {key}: unknown option; expected one of "
                                  f"{', '.join(sorted(out))}")
        expected = OPTION_RULES.get(key, _like_default)(value, out[key])
        if expected is not None:
            raise ExperimentError(f"--set {key}: expected {expected}, got {_show(value)}")
        out[key] = value
    _combinations(out)
    return out


def common_fields(res: Any) -> dict[str, Any]:
    """The fields every summary has, from one simulation result.

    ``max_slip_rate`` is the result's ``peak`` (the event-driven integrator's exact maximum on
    its dense output, time-stepping's step values), not the largest saved row.
    """
    peak = res.peak
    return {
        "n_events": len(res.events),
        "max_slip_rate": float(peak.value) if peak is not None else 0.0,
        "max_slip_rate_time_s": float(peak.time) if peak is not None else None,
        "max_slip_rate_element": int(peak.element) if peak is not None else None,
        "final_mean_slip": float(np.mean(res.slip[-1] - res.slip[0])),
        "status": res.status,
        "message": res.message,
        "method": res.method,
        "t_end_s": float(res.t[-1]),
    }


def run(experiment: Experiment, params: ParameterSet | str | Path | None = None, *,
        out: str | Path | None = None, quick: bool = False, use_cache: bool = True,
        cache_root: str | Path | None = None, progress: bool = False,
        write_figures: bool = True, overrides: Mapping[str, Any] | None = None,
        param_overrides: Mapping[str, Any] | None = None) -> RunOutput:
    """Run an experiment (or reuse its cached results) and write its outputs.

    Parameters
    ----------
    experiment : Experiment
    params : ParameterSet, path or None
        Parameter set; None uses the experiment's default.
    out : path or None
        Output directory (default :func:`default_out`: ``results/NAME``,
        ``results/NAME-STEM`` for a parameter file, ``-quick`` appended with ``quick``),
        checked and created by :func:`passivity_cert.outpaths.output_directory` once the
        parameters and options are valid, before any simulation: an explicit one needs an
        existing parent, the default may create its parents; an empty string is refused
        (``Path("")`` would be the working directory).
    quick : bool
        Coarser, shorter variant used by the tests.
    use_cache : bool
        Reuse (and store) results under the content-hash cache.
    progress : bool
        Show progress on stderr: one line saying whether the result is simulated or reused
        from the cache, and the simulator's progress bar.
    write_figures : bool
        Also draw the experiment's figures into ``out``.
    overrides : mapping or None
        Replace some of the experiment's options (:func:`override_options`); they are part
        of the cache key and of the summary.  ``operator`` (:data:`OPERATOR_OPTION`) is not
        one of them: it sets how the parameter set's K_s is built
        (:func:`passivity_cert.model.parameters.request_operator`), which the summary's
        ``operator`` states.
    param_overrides : mapping or None
        ``{"section.key": value}`` replacing entries of the parameter file (``--param``).

    Returns
    -------
    RunOutput

    Raises
    ------
    passivity_cert.outpaths.OutputPathError
        When ``out`` cannot be used as the output directory.
    ExperimentError
        For an invalid option, ``--set operator`` included (nothing is created).
    """
    if out is not None:
        nonempty_path(out)
    overrides = dict(overrides or {})
    p = _load_params(experiment, params, param_overrides, overrides.pop(OPERATOR_OPTION, None))
    options = override_options(experiment.options(quick), overrides)
    if experiment.check_parameters is not None:
        experiment.check_parameters(p, options)
    out_dir = output_directory(default_out(experiment, quick, params) if out is None else out,
                               default=out is None)
    key = cache.content_key(experiment.name, p, options)
    entry = cache.cache_dir_for(key, cache_root)
    hit = _cached_results(entry, None) if use_cache else None
    started = time.perf_counter()
    if progress:
        what = (f"reusing the cached result {entry}" if hit is not None else
                f"simulating (result cached in {entry})" if use_cache else
                "simulating (not cached)")
        print(f"{experiment.name}: {what}", file=sys.stderr, flush=True)
    if hit is None:
        checkpoint = entry.with_name(entry.name + ".checkpoint.npz") if use_cache else None
        if checkpoint is not None:
            checkpoint.parent.mkdir(parents=True, exist_ok=True)
        results, extras = experiment.simulate(p, options, RunContext(progress, checkpoint))
        if use_cache:
            _store(entry, results, extras)
            if checkpoint is not None:
                checkpoint.unlink(missing_ok=True)
    else:
        results, extras = hit
    elapsed = time.perf_counter() - started

    main = results[experiment.main_result]
    summary: dict[str, Any] = {
        "experiment": experiment.name,
        "parameters": {"name": p.name, "source": p.source},
        "quick": quick,
        "options": options,
        "cache_key": key,
        "cached": hit is not None,
        "wall_s": float(sum(r.wall_s for r in results.values())),
        "compile_s": float(sum(r.compile_s for r in results.values())),
        "runner_wall_s": elapsed,
        "out_dir": str(out_dir),
        "operator": p.operator_choice.to_dict(),
        **common_fields(main),
    }
    summary.update(experiment.summarize(p, results, extras, options))
    verdicts = summary.get("verdicts", {})
    summary["all_confirmed"] = bool(
        all(r.status in experiment.finished for r in results.values())
        and all(v.get("verdict") == "confirmed" for v in verdicts.values()))
    for name, res in results.items():
        _write_result(res, entry if use_cache else None, out_dir, name)
    figures: list[Path] = []
    if write_figures:
        figures = experiment.figures(p, results, summary, out_dir)
    summary["figures"] = [str(f) for f in figures]
    summary = jsonable(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return RunOutput(summary, results, tuple(figures), out_dir, hit is not None, p, extras)


def human_summary(summary: Mapping[str, Any]) -> str:
    """A few readable lines from a summary dict."""
    lines = [
        f"{summary['experiment']} on {summary['parameters']['name']}"
        f"{' (quick)' if summary['quick'] else ''}: {summary['status']}"
        f"{' [cached]' if summary['cached'] else ''}, simulated wall {summary['wall_s']:.2f} s"
        f" (+ {summary.get('compile_s', 0.0):.2f} s compiling)",
        f"  t_end {summary['t_end_s']:.4g} s, events {summary['n_events']}, max slip rate "
        f"{summary['max_slip_rate']:.3e} m/s at t = {summary['max_slip_rate_time_s']:.4g} s, "
        f"final mean slip {summary['final_mean_slip']:.4g} m",
    ]
    if "operator" in summary:
        lines.append(f"  operator: {summary['operator']['statement']}")
    for key, value in summary.get("highlights", {}).items():
        lines.append(f"  {key}: {value}")
    for name, v in summary.get("verdicts", {}).items():
        numbers = ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items()
                            if k not in ("verdict", "claim"))
        lines.append(f"  [{v['verdict']}] {name}: {v.get('claim', '')}")
        if numbers:
            lines.append(f"      {numbers}")
    lines.append(f"  outputs in {summary.get('out_dir', '')}")
    return "\n".join(lines)


def _fmt(x: Any) -> str:
    """A verdict's number (or list of numbers) through :func:`format_number`."""
    if isinstance(x, list | tuple):
        return "[" + ", ".join(_fmt(v) for v in x) + "]"
    return format_number(x) if isinstance(x, float) else str(x)
