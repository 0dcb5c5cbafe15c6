"""A non-editable install ships every data file the packages read at run time (issue 14: the
experiments' data was missing from the wheel, so two documented commands failed)."""

from __future__ import annotations

import warnings
from pathlib import Path

ROOT = Path(__file__).parents[1]
PACKAGES = ("passivity_cert", "sim", "experiments", "paper_figs")


def _shipped_data(build_dir: Path) -> set[str]:
    """The package data files setuptools puts into the wheel (its ``build_py`` selection from
    pyproject.toml), as paths relative to the checkout."""
    from setuptools.config.pyprojecttoml import apply_configuration
    from setuptools.dist import Distribution

    dist = Distribution({"script_name": "setup.py"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # [tool.setuptools] is "beta" in some versions
        apply_configuration(dist, ROOT / "pyproject.toml")
    dist.get_command_obj("egg_info").egg_base = str(build_dir)   # not into the checkout
    build_py = dist.get_command_obj("build_py")
    build_py.build_lib = str(build_dir / "lib")
    build_py.ensure_finalized()
    return {(Path(src) / name).as_posix() for _, src, _, names in build_py.data_files
            for name in names}


def test_every_runtime_data_file_is_in_the_wheel(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    data = {p.relative_to(ROOT).as_posix()
            for package in PACKAGES for folder in (ROOT / package).rglob("data")
            for p in folder.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts}
    assert {"experiments/data/paper_gains_as_si.toml",
            "passivity_cert/data/paper_fault.toml"} <= data
    missing = data - _shipped_data(tmp_path)
    assert not missing, f"not in pyproject's package-data: {sorted(missing)}"
