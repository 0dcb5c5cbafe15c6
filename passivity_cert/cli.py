"""The ``passivity-cert`` console script: ``check``, ``design``, ``export``.

Exit codes: 0 every check passes (``design``: the designed observer is certified; ``export``:
written), 1 some check fails (``design``: gains written but not certified), 2 invalid input
(bad parameter file, unwritable output or ``--out`` naming the input file, bad option; the
rule for ``--out`` is :mod:`passivity_cert.outpaths`). Expected errors print one line on
stderr naming the key and what was expected, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from passivity_cert.certify import certify
from passivity_cert.design.placement import DEFAULT_MAX_SENSORS
from passivity_cert.model.parameters import (
    DEFAULT_PARAMETERS,
    ParameterError,
    ParameterSet,
    apply_overrides,
    load_parameters,
    parse_assignments,
    read_parameter_text,
)
from passivity_cert.outpaths import OutputPathError, output_file
from passivity_cert.report import render_certificate, render_notes, to_toml

__all__ = ["add_version_option", "main", "package_version"]

PROG = "passivity-cert"
EXIT_PASS, EXIT_FAIL, EXIT_INPUT = 0, 1, 2
EXIT_BROKEN_PIPE = 141
MAX_SPLIT = 12
"""Deepest ``check --box ... --split DEPTH``: up to 2^DEPTH leaves, each decided again, so the
cost doubles per level (the two-block example: 4 s at depth 10, 37 s at 14; the paper's fault
44 s at depth 3)."""


def package_version() -> str:
    """The installed distribution's version (``--version`` of every command)."""
    try:
        return metadata.version("passivity-cert")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def add_version_option(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` the ``--version`` option of every command: its ``prog`` and
    :func:`package_version`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser (``passivity-cert``, ``python -m experiments``,
        ``python -m paper_figs``).
    """
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")


def _check_output(args: argparse.Namespace) -> None:
    """Reject a bad ``--out`` (and ``design``'s ``--plot``) before any work (``design`` can
    take minutes at n = 100): an empty name, the input parameter file, a directory, or a file
    in a missing or unwritable directory."""
    for option, path in (("--out", args.out), ("--plot", getattr(args, "plot", None))):
        if path is not None:
            output_file(path, option=option, input_file=args.file)


def _check_design_options(args: argparse.Namespace) -> None:
    """Refuse ``design`` options that the chosen mode would silently ignore."""
    if args.reference and args.sensors is not None:
        raise ParameterError("--reference", "designs the well layout, not the sensors: do not "
                                            "combine it with --sensors")
    if args.sensors is None or args.reference:
        for option, value in (("--max-sensors", args.max_sensors),
                              ("--target-margin", args.target_margin),
                              ("--plot", args.plot)):
            if value is not None:
                raise ParameterError(option, "needs --sensors CANDIDATES.toml (it applies to "
                                             "the sensor placement only)")
    if args.max_sensors is not None and args.max_sensors < 1:
        raise ParameterError("--max-sensors", f"expected a positive number of sensors, got "
                                              f"{args.max_sensors}")
    if args.target_margin is not None and not math.isfinite(args.target_margin):
        raise ParameterError("--target-margin", f"expected a finite margin (Pa/m), got "
                                                f"{args.target_margin}")


def _write(path: str, text: str) -> None:
    """Write ``text`` to ``path``; an OSError becomes a one-line input error."""
    try:
        Path(path).write_text(text)
    except OSError as exc:
        raise OutputPathError(f"--out {path!r}: cannot write: {exc.strerror}") from None


def _load(args: argparse.Namespace) -> ParameterSet:
    """The parameter set of FILE (or the embedded default) with the ``--param`` overrides."""
    return load_parameters(args.file, parse_assignments(args.param, "--param"))


def _source_document(args: argparse.Namespace) -> dict[str, Any]:
    """The parameter file as written (before the [fault] generator expands), already valid,
    with the ``--param`` overrides."""
    text, _ = read_parameter_text(args.file)
    return apply_overrides(tomllib.loads(text), parse_assignments(args.param, "--param"))


def _cmd_check(args: argparse.Namespace) -> int:
    if args.robust:
        return _cmd_check_robust(args)
    if args.box or args.split:
        return _cmd_check_box(args)
    params = _load(args)
    cert = replace(certify(params), source=read_parameter_text(args.file)[1],
                   overrides=parse_assignments(args.param, "--param"))
    if args.out:
        _write(args.out, cert.to_json() + "\n")
    if args.json:           # stdout stays one JSON document; the notes are in it, and on stderr
        sys.stdout.write(cert.to_json() + "\n")
        sys.stderr.write(render_notes(cert))
    else:
        sys.stdout.write(render_certificate(cert, params.source))
    return EXIT_PASS if cert.certified else EXIT_FAIL


def _cmd_check_box(args: argparse.Namespace) -> int:
    """``check --box``: one certificate for every parameter set of the box."""
    from passivity_cert.box.certify import certify_box, render_box
    from passivity_cert.box.keys import parse_box

    if not args.box:
        raise ParameterError("--split", "needs a box (--box SECTION.KEY=LOW:HIGH)")
    if not 0 <= args.split <= MAX_SPLIT:
        raise ParameterError("--split", f"expected a depth from 0 to {MAX_SPLIT} (up to "
                                        f"2^{MAX_SPLIT} = {2**MAX_SPLIT} sub-boxes; the cost "
                                        f"doubles per level), got {args.split}")
    try:
        box = parse_box(args.box)
    except ParameterError as exc:
        if exc.key.startswith("--"):
            raise
        raise ParameterError("--box", str(exc)) from None
    overrides = parse_assignments(args.param, "--param")
    for axis in box.axes:
        if axis.key in overrides:
            raise ParameterError("--param", f"{axis.key} is also given by --box {axis.key}="
                                            f"LOW:HIGH (the box spans it): give one of them")
    result = certify_box(args.file, box, overrides=overrides, split=args.split)
    if args.out:
        _write(args.out, result.to_json() + "\n")
    sys.stdout.write(result.to_json() + "\n" if args.json else render_box(result))
    return EXIT_PASS if result.certified else EXIT_FAIL


def _progress(line: str) -> None:
    """A progress line of a long command, on stderr."""
    print(line, file=sys.stderr, flush=True)


def _cmd_design_reference(args: argparse.Namespace) -> int:
    """``design --reference``: the largest feasible d_max and the fewest wells reaching 0.5 m
    (:mod:`passivity_cert.design.reference`); exit 0 when a layout reaches it."""
    from passivity_cert.design.reference import design_reference

    result = design_reference(_source_document(args), progress=_progress)
    _write(args.out, to_toml(result.document, result.header()))
    sys.stdout.write(result.summary(args.out) + "\n")
    return EXIT_PASS if result.reached else EXIT_FAIL


def _cmd_check_robust(args: argparse.Namespace) -> int:
    """``check --robust group``: the scale margin of the group's uncertainty box."""
    from passivity_cert.box.robust import GROUP_BOX, GROUP_NOMINAL, render_robust, robust_margin

    if args.box or args.split:
        raise ParameterError("--robust", "takes its own box: do not combine it with --box or "
                                         "--split")
    result = robust_margin(args.file, GROUP_BOX, GROUP_NOMINAL,
                           overrides=parse_assignments(args.param, "--param"),
                           progress=_progress)
    if args.out:
        _write(args.out, result.to_json() + "\n")
    sys.stdout.write(result.to_json() + "\n" if args.json else render_robust(result))
    return EXIT_PASS if result.certified else EXIT_FAIL


def _cmd_design(args: argparse.Namespace) -> int:
    if args.reference:
        return _cmd_design_reference(args)
    from passivity_cert.checks.sliding_observer import check_observer_friction_well_posed
    from passivity_cert.design.observer_gains import design_observer
    from passivity_cert.design.sliding_gains import design_sliding_observer

    if args.sensors is not None:
        return _cmd_place(args)
    params = _load(args)
    try:
        sliding = design_sliding_observer(params, progress=_progress)
        if sliding.checks[0].passed:
            L1, L2, checks = sliding.L1, sliding.L2, sliding.checks
            how = sliding.method
        else:
            appendix = design_observer(params)
            L1, L2, how = appendix.L1, appendix.L2, appendix.path
            checks = (sliding.checks[0],
                      check_observer_friction_well_posed(params, L1, L2), appendix.check)
    except np.linalg.LinAlgError as exc:
        raise ParameterError("observer.nominal_mass",
                             f"expected a nonsingular matrix (default plant.mass); M_0^-1 "
                             f"failed: {exc}") from None
    L1c, L2c = _significant(params, L1, L2)
    if not (np.array_equal(L1c, L1) and np.array_equal(L2c, L2)):
        checks = _observer_checks(params, L1c, L2c, sliding=checks[0].passed)
    document = _source_document(args)
    observer = dict(document.get("observer", {}))
    observer["L1"] = L1c.tolist()
    observer["L2"] = L2c.tolist()
    document["observer"] = observer
    header = "\n".join([*_leading_comments(args),
                        f"{params.name} with observer gains L1, L2 from `{PROG} design`",
                        f"(source: {params.source}); check it with `{PROG} check` on this "
                        f"file."])
    _write(args.out, to_toml(document, header))
    sys.stdout.write(f"wrote {args.out}: L1, L2 ({params.n}x{params.m}) of the designed "
                     f"observer ({how})\n")
    sys.stdout.write(f"operator: {params.operator_choice.statement}\n")
    for check in checks:
        verdict = "certified" if check.passed else "NOT certified"
        sys.stdout.write(f"{check.id}: {verdict}: {check.detail}\n")
    return EXIT_PASS if all(c.passed for c in checks) else EXIT_FAIL


def _cmd_place(args: argparse.Namespace) -> int:
    """``design --sensors``: choose the sensors, design their gains, certify (placement.py)."""
    from passivity_cert.design.layout_figure import draw_layout
    from passivity_cert.design.placement import fault_geometry, load_candidates, place_sensors

    plot = args.plot or str(Path(args.out).with_suffix("")) + "_layout.png"
    output_file(plot, option="--plot", input_file=args.file)
    params = _load(args)
    try:
        candidates = load_candidates(args.sensors, params, fault_geometry(params))
    except ParameterError as exc:
        if exc.key.startswith("--"):
            raise
        raise ParameterError("--sensors", f"invalid candidates file {args.sensors}: "
                                          f"{exc}") from None
    max_sensors = DEFAULT_MAX_SENSORS if args.max_sensors is None else args.max_sensors
    result = place_sensors(params, _source_document(args), candidates,
                           max_sensors=max_sensors, target=args.target_margin,
                           log=sys.stderr)
    verdict = "CERTIFIED" if result.passed else "NOT CERTIFIED"
    header = "\n".join([*_leading_comments(args),
                        f"{params.name} with {len(result.sensors)} sensors chosen from "
                        f"{args.sensors} and their gains by `{PROG} design --sensors` "
                        f"({verdict}); check it with `{PROG} check` on this file."])
    _write(args.out, to_toml(result.document, header))
    draw_layout(result, params, plot)
    sys.stdout.write(f"operator: {params.operator_choice.statement}\n")
    sys.stdout.write("sensors  margin of K0 + W0 on ker C_m (Pa/m; floating point, the selection "
                     "rule: the proof is the certificate below)\n")
    for step in result.steps:
        sys.stdout.write(f"{step.count:7d}  {step.margin:+.4g}\n")
    sys.stdout.write(f"lower bound {result.lower_bound} sensors (inertia of K0 + W0); chosen "
                     f"{len(result.sensors)}, margin {result.margin.absolute:+.4g} Pa/m\n")
    for s in result.sensors:
        sys.stdout.write(f"  {s.to_mapping()}\n")
    if result.passed:
        cert = result.certificate
        for check_id in ("observer_sliding_detectable", "observer_sliding_hurwitz",
                         "observer_friction_well_posed", "observer_hurwitz"):
            m = cert[check_id].margin
            sys.stdout.write(f"  certified {check_id}: margin {m.absolute:.4g} {m.units}\n")
        sys.stdout.write(f"wrote {args.out} and {plot}: CERTIFIED ({len(cert.checks)}/"
                         f"{len(cert.checks)} checks pass)\n")
        return EXIT_PASS
    gains = "its gains" if result.certificate is not None else "zero gains"
    sys.stdout.write(f"wrote {args.out} (the best layout, with {gains}: not certified) and "
                     f"{plot}: {result.witness['reason']}; best margin "
                     f"{result.witness['best_margin']:+.4g} Pa/m\n")
    for trial in result.witness["tried"]:
        sys.stdout.write(f"  {trial['sensors']} sensors: failed {', '.join(trial['failed_checks'])}"
                         f"\n")
    return EXIT_FAIL


def _leading_comments(args: argparse.Namespace) -> list[str]:
    """The comment block at the top of the input file (its documentation), without ``#``."""
    text, _ = read_parameter_text(args.file)
    out = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        out.append(line[1:].removeprefix(" "))
    return out


def _observer_checks(params: ParameterSet, L1: np.ndarray, L2: np.ndarray, *,
                     sliding: bool) -> tuple[Any, ...]:
    """The observer checks on the gains as written (detectability does not depend on them)."""
    from passivity_cert.checks.observer import check_observer_hurwitz
    from passivity_cert.checks.sliding_observer import (
        check_observer_friction_well_posed,
        check_observer_sliding_detectable,
        check_observer_sliding_hurwitz,
    )

    out = [check_observer_sliding_detectable(params)]
    if sliding:
        out.append(check_observer_sliding_hurwitz(params, L1, L2))
    out += [check_observer_friction_well_posed(params, L1, L2),
            check_observer_hurwitz(params, L1, L2)]
    return tuple(out)


def _significant(params: ParameterSet, L1: np.ndarray, L2: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The gains as written, without the numerical noise of the synthesis (set to 0).

    Noise is an entry below 1e-12 of its gain's largest, and a whole gain whose injection is
    below 1e-12 of the estimate's own mechanics: the stiffness ``K0 lambda1 L1 C_m`` against
    ``|K0|``, the damping ``M0 lambda2 L2 C_m`` against ``sqrt(|K0| |M0|)`` (largest entries;
    lambda1 = 1/epsilon, lambda2 = 1/epsilon^2).  A synthesis that needs no injection
    computes one at rounding level (about 1e-16 where needed gains are O(0.1)).
    """
    K0 = np.asarray(params.nominal_stiffness, dtype=float)
    M0 = np.asarray(params.nominal_mass, dtype=float)
    C = np.asarray(params.output, dtype=float)
    k0, m0 = float(np.max(np.abs(K0))), float(np.max(np.abs(M0)))

    def cleaned(gain: np.ndarray, injection: np.ndarray, scale: float) -> np.ndarray:
        if float(np.max(np.abs(injection), initial=0.0)) <= 1e-12 * scale:
            return np.zeros_like(gain)
        top = float(np.max(np.abs(gain), initial=0.0))
        return np.where(np.abs(gain) <= 1e-12 * top, 0.0, gain)

    eps = params.epsilon
    return (cleaned(L1, K0 @ (L1 / eps) @ C, k0),
            cleaned(L2, M0 @ (L2 / eps**2) @ C, math.sqrt(k0 * m0)))


def _cmd_export(args: argparse.Namespace) -> int:
    from passivity_cert.model.export import export_npz

    params = _load(args)
    try:
        export_npz(params, args.out)
    except OSError as exc:
        raise OutputPathError(f"--out {args.out!r}: cannot write: {exc.strerror}") from None
    sys.stdout.write(f"wrote {args.out}: parameter set {params.name!r} (n = {params.n}, "
                     f"q = {params.q}) in SI\n")
    return EXIT_PASS


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Check a frictional system's parameter set against the conditions of the "
                    "passivity-based control paper (A2-A6, cond1, Lemma 1, observer).")
    add_version_option(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    file_help = f"parameter set (TOML); default: the embedded {DEFAULT_PARAMETERS}"
    param_help = ("replace an entry of the parameter set (JSON value), e.g. --param "
                  "observer.epsilon=0.1; repeatable")

    check = sub.add_parser("check", help="run every check; exit 0 all pass, 1 any fails, "
                                         "2 invalid input")
    add_version_option(check)
    check.add_argument("file", nargs="?", metavar="FILE", help=file_help)
    check.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help=param_help)
    check.add_argument("--json", action="store_true", help="print the certificate as JSON")
    check.add_argument("--out", metavar="PATH", help="also write the JSON certificate to PATH")
    check.add_argument("--box", action="append", default=[], metavar="SECTION.KEY=LOW:HIGH",
                       help="certify every parameter set with KEY in [LOW, HIGH] at once "
                            "(repeatable: a box; docs/box_certificates.md)")
    check.add_argument("--split", type=int, default=0, metavar="DEPTH",
                       help=f"with --box: bisect a box that is not certified down to DEPTH "
                            f"levels (at most {MAX_SPLIT}) and report the certified sub-boxes")
    check.add_argument("--robust", choices=("group",),
                       help="group: certify the research group's uncertainty box (nominal "
                            "model +-10 %% in G, rho, L_y, -20 %% in zeta) and bisect on its "
                            "scale: certified lower bound, failing upper bound, worst-case "
                            "parameter (docs/box_certificates.md)")
    check.set_defaults(func=_cmd_check)

    design = sub.add_parser("design", help="synthesise observer gains L1, L2 for the sliding "
                                           "regime (or, when it is not detectable, the "
                                           "appendix's LMI) and write the parameter set with "
                                           "them")
    add_version_option(design)
    design.add_argument("file", nargs="?", metavar="FILE", help=file_help)
    design.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help=param_help)
    design.add_argument("--out", metavar="PATH", required=True,
                        help="TOML file to write (the input with [observer] L1, L2 replaced)")
    design.add_argument("--sensors", metavar="CANDIDATES.toml",
                        help="choose the fewest sensors of this candidate set for which the "
                             "whole certificate passes, design their gains and write the "
                             "parameter set with them (docs/sensors.md section 5)")
    design.add_argument("--max-sensors", type=int, default=None, metavar="N",
                        help=f"with --sensors: most sensors chosen (default "
                             f"{DEFAULT_MAX_SENSORS})")
    design.add_argument("--target-margin", type=float, default=None, metavar="PA_PER_M",
                        help="with --sensors: margin of K0 + W0 on ker C_m the greedy "
                             "selection aims at (default 1%% of the largest eigenvalue)")
    design.add_argument("--plot", metavar="PNG",
                        help="with --sensors: the map-view layout figure (default: OUT "
                             "without .toml + _layout.png)")
    design.add_argument("--reference", action="store_true",
                        help="instead: the largest d_max the file's well layout reaches "
                             "(proved pressure_feasibility), and the fewest wells that reach "
                             "the paper's 0.5 m; writes that layout")
    design.set_defaults(func=_cmd_design)

    export = sub.add_parser("export", help="write the expanded parameter set as .npz (SI)")
    add_version_option(export)
    export.add_argument("file", nargs="?", metavar="FILE", help=file_help)
    export.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help=param_help)
    export.add_argument("--out", metavar="PATH.npz", required=True, help="the .npz to write")
    export.set_defaults(func=_cmd_export)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``passivity-cert``; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "design":
            _check_design_options(args)
        _check_output(args)
        return args.func(args)
    except ParameterError as exc:
        if exc.key.startswith("--"):               # an option, not the parameter set
            print(f"{PROG}: error: {exc}", file=sys.stderr)
        else:
            where = args.file or f"<embedded {DEFAULT_PARAMETERS}>"
            print(f"{PROG}: error: invalid parameter set {where}: {exc}", file=sys.stderr)
    except OutputPathError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
    except BrokenPipeError:
        # the reader closed the pipe (`| head`): no traceback, the shell's SIGPIPE status
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    return EXIT_INPUT
