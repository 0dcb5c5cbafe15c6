"""passivity_cert.outpaths: the one --out rule of the three commands (file and directory)."""

from __future__ import annotations

import pytest

from passivity_cert.outpaths import OutputPathError, output_directory, output_file


def test_an_explicit_directory_needs_its_parent(tmp_path):
    assert output_directory(tmp_path / "new") == tmp_path / "new"
    assert (tmp_path / "new").is_dir()
    assert output_directory(tmp_path / "new") == tmp_path / "new"        # reused as it is
    with pytest.raises(OutputPathError, match=r"^--out '.*missing/run': its parent directory"):
        output_directory(tmp_path / "missing" / "run")
    assert not (tmp_path / "missing").exists()


def test_a_default_directory_creates_its_parents_but_not_through_a_file(tmp_path):
    target = tmp_path / "results" / "figures"
    assert output_directory(target, default=True).is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputPathError, match=r"\(the default\) is inside .*file'"):
        output_directory(tmp_path / "file" / "figures", default=True)


def test_the_option_is_named_in_the_message(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputPathError, match=r"^--dir '.*f' is an existing file"):
        output_directory(tmp_path / "f", option="--dir")


def test_a_file_may_be_replaced_but_not_be_a_directory_or_the_input(tmp_path):
    existing = tmp_path / "cert.json"
    existing.write_text("{}")
    assert output_file(existing) == existing
    with pytest.raises(OutputPathError, match="it is a directory"):
        output_file(tmp_path)
    with pytest.raises(OutputPathError, match="is the input parameter file"):
        output_file(tmp_path / "." / "cert.json", input_file=existing)
    with pytest.raises(OutputPathError, match=r"its directory .* does not exist \(it is a file\)"):
        output_file(existing / "x.json")
