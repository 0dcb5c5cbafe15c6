"""Command line: ``python -m paper_figs [--out DIR] [--quick] [--only NAME ...]``.

Regenerates every figure of the paper (PNG and PDF) into ``DIR`` (default ``results/figures``),
reusing cached experiment results (see :mod:`experiments.cache`) and running what is missing,
with a progress bar.  Also writes ``DIR/figures.md`` (Markdown image links with captions, for
the README) and ``DIR/figures.json``.  Exit status 0 on success, 1 when an experiment's
simulation failed (the other figures are still drawn), 2 on invalid input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from paper_figs.build import FIGURES, VARIANTS, BuildError, build


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m paper_figs",
                                 description="Regenerate every figure of the paper.")
    ap.add_argument("--out", type=Path, default=Path("results") / "figures",
                    help="output directory (default results/figures)")
    ap.add_argument("--quick", action="store_true",
                    help="use the experiments' quick variants (coarser, shorter)")
    ap.add_argument("--only", nargs="+", metavar="NAME", default=None,
                    help=f"only these figures or variants: {', '.join([*FIGURES, *VARIANTS])}")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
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
        made = build(args.out, quick=args.quick, only=args.only, progress=not args.no_progress)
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
