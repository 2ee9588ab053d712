"""``toolkit._io.atomic_replace_dir``: a folder appears whole in place of its target, or not
at all (the ending of ``sacpid export`` and ``sacpid export --ship``), on real files."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from toolkit._io import atomic_replace_dir


def _tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (hidden ones too) with its bytes, by relative path."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}  # fmt: skip


def _fill(tmp: Path, tag: bytes) -> None:
    (tmp / "a.json").write_bytes(b"{}" + tag)
    (tmp / "sub").mkdir()
    (tmp / "sub" / "b.bin").write_bytes(tag * 100)


def test_a_new_folder_appears_whole_with_ordinary_permissions(tmp_path: Path) -> None:
    target = tmp_path / "deep" / "bundle"  # parents created
    with atomic_replace_dir(target) as tmp:
        assert tmp.parent == target.parent and tmp.is_dir() and not target.exists()
        _fill(tmp, b"new")
    assert _tree(target) == {"a.json": b"{}new", "sub/b.bin": b"new" * 100}
    assert os.listdir(target.parent) == ["bundle"]  # no temporary folder left
    assert target.stat().st_mode & 0o777 == 0o755  # not mkdtemp's private 0o700


def test_a_failure_half_way_leaves_no_target_and_no_temporary_folder(tmp_path: Path) -> None:
    target = tmp_path / "bundle"
    with pytest.raises(RuntimeError, match="half way"):
        with atomic_replace_dir(target) as tmp:
            _fill(tmp, b"new")
            raise RuntimeError("half way")
    assert os.listdir(tmp_path) == []


def test_an_existing_folder_is_replaced(tmp_path: Path) -> None:
    target = tmp_path / "bundle"
    target.mkdir()
    (target / "old.txt").write_text("old")
    (target / ".hidden").write_text("old")
    with atomic_replace_dir(target) as tmp:
        _fill(tmp, b"new")
        assert (target / "old.txt").read_text() == "old"  # untouched until the block ends
    assert _tree(target) == {"a.json": b"{}new", "sub/b.bin": b"new" * 100}
    assert os.listdir(tmp_path) == ["bundle"]  # the old folder removed, nothing left aside


def test_a_failure_keeps_an_existing_folder_as_it_was(tmp_path: Path) -> None:
    target = tmp_path / "bundle"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_replace_dir(target) as tmp:
            _fill(tmp, b"new")
            raise KeyboardInterrupt
    assert _tree(target) == {"old.txt": b"old"}
    assert os.listdir(tmp_path) == ["bundle"]


def test_a_file_target_is_refused_before_any_write(tmp_path: Path) -> None:
    target = tmp_path / "bundle"
    target.write_text("a file")
    with pytest.raises(FileExistsError, match="is a file"):
        with atomic_replace_dir(target):
            raise AssertionError("the block must not run")
    assert target.read_text() == "a file" and os.listdir(tmp_path) == ["bundle"]


def test_a_figure_is_written_whole_with_its_provenance_and_closed(tmp_path: Path) -> None:
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from toolkit._io import atomic_write_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    prov = {"command": "sacpid curves --policy sac=x", "toolkit_version": "9.9", "seed": 3}
    out = atomic_write_figure(tmp_path / "sub" / "f.png", fig, prov)
    text = Image.open(out).text
    assert json.loads(text["Description"]) == prov
    assert text["Software"] == "sacpid 9.9"
    assert not plt.fignum_exists(fig.number)  # closed: a long sweep of plots does not leak
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["f.png"]  # no temporary left
    bare = atomic_write_figure(tmp_path / "bare.png", plt.subplots()[0])
    assert "Description" not in Image.open(bare).text
