"""Command line: ``python -m experiments NAME [--out DIR] [--quick] [--params FILE]
[--param SECTION.KEY=VALUE] [--set KEY=VALUE] [--progress | --no-progress]`` (``--set
operator=auto|dense|fft|hmatrix`` chooses how the parameter set's K_s is built, for every
experiment), and ``python -m
experiments sweep SPEC.toml --out DIR [--scheduler ADDRESS] [--workers N]`` (parameter studies
on Dask, docs/sweeps.md).

Progress (what is simulated or reused, the simulator's progress bar) goes to stderr when it is
a terminal; ``--progress`` / ``--no-progress`` force it on or off.  ``--out DIR`` follows
:mod:`passivity_cert.outpaths` (an explicit DIR needs an existing parent).

Exit status: 0 when the simulations succeeded and every verdict is ``confirmed``, 1 when a
simulation failed (including an exception inside the simulator, reported in one line with
where it was raised; ``--traceback`` shows it whole) or a verdict is not confirmed, 2 on
invalid input (unknown experiment, unreadable or invalid parameter file, unusable ``--out``,
bad option).
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

from experiments.registry import NAMES, get
from experiments.runner import (
    OPERATOR_OPTION,
    ExperimentError,
    add_progress_option,
    human_summary,
    run,
    show_progress,
)
from passivity_cert.cli import add_version_option
from passivity_cert.model.errors import ParameterError
from passivity_cert.model.operators import AUTO, DENSE_LIMIT
from passivity_cert.model.parameters import parse_assignments
from passivity_cert.outpaths import OutputPathError

SET_OPTIONS = """\
perturbations of controlled and observer_discrimination (--set KEY=VALUE, docs/experiments.md):
  initial_estimate_error=M  initial estimate error (m, largest element slip error) along the
                            most weakly observed unstable sliding mode (default 0)
  asymmetry=REL             seeded antisymmetric relative heterogeneity of sigma' and d_c, in
                            [0, 1) (default 0); asymmetry_seed=N, an integer >= 0 (default 0)
  sensor_noise=true         seeded band-limited sensor noise, noise_std of [[observer.sensors]]
                            or 1e-11 m/s (default false); noise_seed=N, an integer >= 0
                            (default 0)
  stop_slip_error=REL       stop the run once an element's slip error passes REL x d_max, a
                            number >= 0 (default 0: never; observer_discrimination: 1e-3)
  mirror=false              run every element of a mirror-symmetric loop (default true: the
                            unperturbed loop on a uniform grid runs folded, sim.mirror_loop)
"""


def option_table(name: str) -> str:
    """The ``--set`` options of experiment ``name`` with their defaults (full run, and the
    quick variant's where it differs), from the experiment's own option table."""
    experiment = get(name)
    full, quick = experiment.options(False), experiment.options(True)
    lines = [f"--set options of {name} (KEY=VALUE, JSON; default, and with --quick where it "
             f"differs):"]
    for key in sorted(set(full) | set(quick)):
        line = f"  {key} = {json.dumps(full.get(key))}"
        if quick.get(key) != full.get(key):
            line += f"  (--quick: {json.dumps(quick.get(key))})"
        lines.append(line)
    kinds = ", ".join(json.dumps(k) for k in (AUTO, *experiment.operators))
    lines += [f"  {OPERATOR_OPTION} = {json.dumps(AUTO)}  (how the parameter set's K_s is built: "
              f"{kinds};",
              f"      auto: dense for n <= {DENSE_LIMIT}; a set without [fault] or with a "
              f"stored kernel file:",
              "      \"auto\" or \"dense\" only; docs/operators.md)"]
    return "\n".join(lines)


def _parser(name: str | None = None) -> argparse.ArgumentParser:
    epilog = (option_table(name) if name in NAMES else
              "python -m experiments NAME --help lists the --set options of experiment NAME.")
    epilog += "\n\n" + SET_OPTIONS
    ap = argparse.ArgumentParser(
        prog="python -m experiments",
        description="Run one of the paper's experiments and write results, summary.json and "
                    "figures.", epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version_option(ap)
    ap.add_argument("name", help=f"experiment: {', '.join(NAMES)}")
    ap.add_argument("--out", default=None,
                    help="output directory; its parent must exist (default results/NAME, "
                         "results/NAME-STEM with --params STEM.toml, -quick appended with "
                         "--quick; created with its parents)")
    ap.add_argument("--quick", action="store_true", help="coarser, shorter variant")
    ap.add_argument("--params", type=Path, default=None,
                    help="parameter file (TOML); default: the experiment's own default")
    ap.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override an entry of the parameter file (JSON value), e.g. "
                         "--param observer.epsilon=0.1 (the paper's observer gain)")
    ap.add_argument("--no-cache", action="store_true", help="recompute even if cached")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    add_progress_option(ap)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override an option of the experiment (JSON value), e.g. "
                         "--set observer=false --set t_end_days=30 (the options: below, with "
                         "NAME given)")
    ap.add_argument("--traceback", action="store_true",
                    help="show the full traceback when the simulator raises")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (``sweep`` has its own options:
    :mod:`experiments.sweep.run`)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["sweep"]:
        from experiments.sweep.run import main as sweep_main

        return sweep_main(argv[1:])
    args = _parser(next((a for a in argv if a in NAMES), None)).parse_args(argv)
    try:
        output = run(get(args.name), args.params, out=args.out, quick=args.quick,
                     use_cache=not args.no_cache, progress=show_progress(args.progress),
                     write_figures=not args.no_figures,
                     overrides=parse_assignments(args.set, "--set"),
                     param_overrides=parse_assignments(args.param, "--param"))
    except (ExperimentError, ParameterError, OutputPathError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if args.traceback:
            raise
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        print(f"error: {args.name}: the simulation raised {type(exc).__name__}: {exc} "
              f"(at {frame.filename}:{frame.lineno}); nothing was cached; rerun with "
              f"--traceback for details", file=sys.stderr)
        return 1
    print(human_summary(output.summary))
    return 0 if output.confirmed else 1


if __name__ == "__main__":
    sys.exit(main())
