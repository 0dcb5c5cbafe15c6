"""Output paths named on the command line: one rule for ``passivity-cert``, ``python -m
experiments`` and ``python -m paper_figs``.

* A file (``passivity-cert ... --out PATH``) is written only into an existing, writable
  directory; a path that is a directory, or that names the input parameter file, is refused.
* A directory (``python -m experiments NAME --out DIR``, ``python -m paper_figs --out DIR``)
  may be new, but its parent must exist: a mistyped ``--out /nonexistent/run`` is refused
  instead of creating a tree somewhere unexpected (the filesystem root).  An existing path
  must be a writable directory.  The commands' own defaults (``results/NAME`` under the working
  directory) may create their missing parents, but never through an existing file.

Every refusal is an :class:`OutputPathError` whose message starts with the option and the path
as given; the commands print it in one line and exit with code 2 (invalid input).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["OutputPathError", "nonempty_path", "output_directory", "output_file"]


class OutputPathError(ValueError):
    """An output path that cannot be used; the message names the option and the path."""


def nonempty_path(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """``path`` as a :class:`~pathlib.Path`, refused when empty or blank.

    ``Path("")`` is the working directory, so ``--out ''`` would write there; a command must
    hand over the option's text as given (argparse's ``type=Path`` has already turned ``''``
    into ``.``).

    Raises
    ------
    OutputPathError
        When ``path`` is empty or only blanks.
    """
    if not str(path).strip():
        raise OutputPathError(f"{option} {str(path)!r}: expected a path, got an empty string "
                              f"(it would write into the working directory)")
    return Path(path)


def output_file(path: str | os.PathLike[str], *, option: str = "--out",
                input_file: str | os.PathLike[str] | None = None) -> Path:
    """Check that ``path`` can be written as a file, before any work is done.

    Parameters
    ----------
    path : path-like
        The file to write (it may exist: it is replaced).
    option : str
        The command-line option that named it (for the message).
    input_file : path-like or None
        The command's input file, which must not be overwritten.

    Returns
    -------
    Path
        ``path`` as a :class:`~pathlib.Path`.

    Raises
    ------
    OutputPathError
        When ``path`` is empty, the input file, a directory, or in a missing or unwritable
        directory.
    """
    target = nonempty_path(path, option)
    prefix = f"{option} {str(path)!r}"
    if input_file is not None and target.resolve() == Path(input_file).resolve():
        raise OutputPathError(f"{prefix} is the input parameter file; choose another path")
    if target.is_dir():
        raise OutputPathError(f"{prefix}: cannot write: it is a directory; expected a file name")
    parent = target.parent
    if not parent.is_dir():
        raise OutputPathError(f"{prefix}: cannot write: its directory {str(parent)!r} does not "
                              f"exist" + (" (it is a file)" if parent.exists() else ""))
    if not os.access(parent, os.W_OK):
        raise OutputPathError(f"{prefix}: cannot write: its directory {str(parent)!r} is not "
                              f"writable")
    return target


def output_directory(path: str | os.PathLike[str], *, option: str = "--out",
                     default: bool = False) -> Path:
    """Check, then create, the output directory ``path`` (the module's rule).

    Parameters
    ----------
    path : path-like
        The directory the command writes into.
    option : str
        The command-line option that named it (for the message).
    default : bool
        True when ``path`` is the command's own default (``results/NAME`` under the working
        directory): its missing parents are created too.  An explicit path needs an existing
        parent.

    Returns
    -------
    Path
        The directory, which exists when this returns.

    Raises
    ------
    OutputPathError
        When ``path`` (or one of its parents) is an existing non-directory, when an explicit
        path's parent does not exist, or when the directory cannot be created or written.
    """
    target = nonempty_path(path, option)
    prefix = f"{option} {str(path)!r}" + (" (the default)" if default else "")
    for part in (target, *target.parents):
        if part.exists() and not part.is_dir():
            what = "is" if part == target else f"is inside {str(part)!r}, which is"
            raise OutputPathError(f"{prefix} {what} an existing file; expected a directory")
    if not target.exists() and not default and not target.parent.is_dir():
        raise OutputPathError(f"{prefix}: its parent directory {str(target.parent)!r} does not "
                              f"exist; create it first (no directory tree is created "
                              f"implicitly)")
    try:
        target.mkdir(parents=default, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"{prefix}: cannot create the directory: "
                              f"{exc.strerror or exc}") from None
    if not os.access(target, os.W_OK):
        raise OutputPathError(f"{prefix}: the directory is not writable")
    return target
