"""The ``passivity-cert`` console script: ``check``, ``design``, ``export``.

Exit codes: 0 every check passes (``design``: the designed observer is certified; ``export``:
written), 1 some check fails (``design``: gains written but not certified), 2 invalid input
(bad parameter file, unwritable output or ``--out`` naming the input file, bad option).
Expected errors print one line on stderr naming the key and what was expected, never a
traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from passivity_cert.certify import certify
from passivity_cert.parameters import (
    DEFAULT_PARAMETERS,
    ParameterError,
    ParameterSet,
    apply_overrides,
    load_parameters,
    parse_assignments,
)
from passivity_cert.report import render_certificate, to_toml

__all__ = ["main"]

PROG = "passivity-cert"
EXIT_PASS, EXIT_FAIL, EXIT_INPUT = 0, 1, 2


class _OutputError(Exception):
    """The output file could not be written."""


def _check_output(args: argparse.Namespace) -> None:
    """Reject a bad ``--out`` before any work (``design`` can take minutes at n = 100).

    A path naming the input parameter file (it would be destroyed), a directory, or a file in
    a missing or unwritable directory is an input error.
    """
    if not args.out:
        return
    target = Path(args.out)
    if args.file and target.resolve() == Path(args.file).resolve():
        raise _OutputError(f"--out {args.out!r} is the input parameter file; choose another path")
    parent = target.parent
    if target.is_dir() or not parent.is_dir() or not os.access(parent, os.W_OK):
        reason = ("is a directory" if target.is_dir() else
                  "its directory does not exist" if not parent.is_dir() else
                  "its directory is not writable")
        raise _OutputError(f"cannot write {args.out!r}: {reason}")


def _write(path: str, text: str) -> None:
    """Write ``text`` to ``path``; an OSError becomes a one-line input error."""
    try:
        Path(path).write_text(text)
    except OSError as exc:
        raise _OutputError(f"cannot write {path!r}: {exc.strerror}") from None


def _load(args: argparse.Namespace) -> ParameterSet:
    """The parameter set of FILE (or the embedded default) with the ``--param`` overrides."""
    return load_parameters(args.file, parse_assignments(args.param, "--param"))


def _source_document(args: argparse.Namespace) -> dict[str, Any]:
    """The parameter file as written (before the [fault] generator expands), already valid,
    with the ``--param`` overrides."""
    if args.file is None:
        text = resources.files("passivity_cert.data").joinpath(DEFAULT_PARAMETERS).read_text()
    else:
        text = Path(args.file).read_text()
    return apply_overrides(tomllib.loads(text), parse_assignments(args.param, "--param"))


def _cmd_check(args: argparse.Namespace) -> int:
    params = _load(args)
    cert = certify(params)
    if args.out:
        _write(args.out, cert.to_json() + "\n")
    sys.stdout.write(cert.to_json() + "\n" if args.json else
                     render_certificate(cert, params.source))
    return EXIT_PASS if cert.certified else EXIT_FAIL


def _cmd_design(args: argparse.Namespace) -> int:
    from passivity_cert.observer import design_observer

    params = _load(args)
    try:
        design = design_observer(params)
    except np.linalg.LinAlgError as exc:
        raise ParameterError("observer.nominal_mass",
                             f"expected a nonsingular matrix (default plant.mass); M_0^-1 "
                             f"failed: {exc}") from None
    document = _source_document(args)
    observer = dict(document.get("observer", {}))
    observer["L1"] = design.L1.tolist()
    observer["L2"] = design.L2.tolist()
    document["observer"] = observer
    header = (f"{params.name} with observer gains L1, L2 from `{PROG} design`\n"
              f"(source: {params.source}); check it with `{PROG} check` on this file.")
    _write(args.out, to_toml(document, header))
    sys.stdout.write(f"wrote {args.out}: L1, L2 ({params.n}x{params.m}) of the designed "
                     f"observer ({design.path})\n")
    verdict = "certified" if design.check.passed else "NOT certified"
    sys.stdout.write(f"observer_hurwitz: {verdict}: {design.check.detail}\n")
    return EXIT_PASS if design.check.passed else EXIT_FAIL


def _cmd_export(args: argparse.Namespace) -> int:
    from passivity_cert.export import export_npz

    params = _load(args)
    try:
        export_npz(params, args.out)
    except OSError as exc:
        raise _OutputError(f"cannot write {args.out!r}: {exc.strerror}") from None
    sys.stdout.write(f"wrote {args.out}: parameter set {params.name!r} (n = {params.n}, "
                     f"q = {params.q}) in SI\n")
    return EXIT_PASS


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Check a frictional system's parameter set against the conditions of the "
                    "passivity-based control paper (A2-A6, cond1, Lemma 1, observer).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    file_help = f"parameter set (TOML); default: the embedded {DEFAULT_PARAMETERS}"
    param_help = ("replace an entry of the parameter set (JSON value), e.g. --param "
                  "observer.epsilon=0.1; repeatable")

    check = sub.add_parser("check", help="run every check; exit 0 all pass, 1 any fails, "
                                         "2 invalid input")
    check.add_argument("file", nargs="?", metavar="FILE", help=file_help)
    check.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help=param_help)
    check.add_argument("--json", action="store_true", help="print the certificate as JSON")
    check.add_argument("--out", metavar="PATH", help="also write the JSON certificate to PATH")
    check.set_defaults(func=_cmd_check)

    design = sub.add_parser("design", help="synthesise observer gains L1, L2 (LMI) and write "
                                           "the parameter set with them")
    design.add_argument("file", nargs="?", metavar="FILE", help=file_help)
    design.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help=param_help)
    design.add_argument("--out", metavar="PATH", required=True,
                        help="TOML file to write (the input with [observer] L1, L2 replaced)")
    design.set_defaults(func=_cmd_design)

    export = sub.add_parser("export", help="write the expanded parameter set as .npz (SI)")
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
        _check_output(args)
        return args.func(args)
    except ParameterError as exc:
        where = args.file or f"<embedded {DEFAULT_PARAMETERS}>"
        print(f"{PROG}: error: invalid parameter set {where}: {exc}", file=sys.stderr)
    except _OutputError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
    return EXIT_INPUT
