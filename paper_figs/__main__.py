"""Command line: ``python -m paper_figs [--out DIR] [--quick] [--only NAME ...]
[--progress | --no-progress]``.

Regenerates every figure of the paper (PNG and PDF) into ``DIR`` (default ``results/figures``),
reusing cached experiment results (see :mod:`experiments.cache`) and running what is missing.
Progress (a bar over the figures' experiments, and each experiment's own) goes to stderr when
it is a terminal; ``--progress`` / ``--no-progress`` force it on or off.  ``--out DIR`` follows
:mod:`passivity_cert.outpaths` (an explicit DIR needs an existing parent).  Also writes
``DIR/figures.md`` (Markdown image links with captions, for the README) and
``DIR/figures.json``.  Exit status 0 on success, 1 when an experiment's simulation failed (the
other figures are still drawn), 2 on invalid input (unknown figure, unusable ``--out``).
"""

from __future__ import annotations

import argparse
import sys

from experiments.runner import add_progress_option, show_progress
from paper_figs.build import DEFAULT_OUT, FIGURES, VARIANTS, BuildError, build
from passivity_cert.cli import add_version_option
from passivity_cert.outpaths import OutputPathError, nonempty_path


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m paper_figs",
                                 description="Regenerate every figure of the paper.")
    add_version_option(ap)
    ap.add_argument("--out", default=None,
                    help=f"output directory; its parent must exist (default {DEFAULT_OUT}, "
                         f"created with its parents)")
    ap.add_argument("--quick", action="store_true",
                    help="use the experiments' quick variants (coarser, shorter)")
    ap.add_argument("--only", nargs="+", metavar="NAME", default=None,
                    help=f"only these figures or variants: {', '.join([*FIGURES, *VARIANTS])}")
    add_progress_option(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    unknown = sorted(set(args.only or ()) - set(FIGURES) - set(VARIANTS))
    if unknown:
        print(f"error: --only: unknown figure {unknown[0]!r}; expected one of "
              f"{', '.join([*FIGURES, *VARIANTS])}", file=sys.stderr)
        return 2
    status = 0
    try:
        out = None if args.out is None else nonempty_path(args.out)
        made = build(out, quick=args.quick, only=args.only,
                     progress=show_progress(args.progress))
    except OutputPathError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BuildError as exc:
        made = exc.made
        for name, reason in exc.failed.items():
            print(f"error: figure {name}: {reason}", file=sys.stderr)
        status = 1
    for name, paths in made.items():
        print(f"{name}: {', '.join(str(p) for p in paths)}")
    return status


if __name__ == "__main__":
    sys.exit(main())
