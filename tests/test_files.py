"""Atomic output files: nothing partial, nothing overwritten, leftovers recognised."""

import pytest

from rectify.errors import OutputError
from rectify.files import atomic_output, remove_leftovers, write_text


def test_atomic_output_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.png"
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"half")
            assert tmp.parent == tmp_path and tmp.suffix == ".png"
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_atomic_output_refuses_existing_and_replaces_with_overwrite(tmp_path):
    target = write_text(tmp_path / "a.json", "old")
    with pytest.raises(OutputError, match=r"a\.json: exists already \(use --overwrite"):
        write_text(target, "new")
    assert target.read_text() == "old"
    write_text(target, "new", overwrite=True)
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_missing_folder_and_folder_target(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        write_text(tmp_path / "no" / "a.txt", "x")
    with pytest.raises(OutputError, match="is a folder"):
        write_text(tmp_path, "x")


def test_remove_leftovers_matches_only_its_own_temporaries(tmp_path):
    target = tmp_path / "map.tif"
    mine = [tmp_path / ".map.abcd1234.tif", tmp_path / ".map.zz__yy00.tif"]
    others = [tmp_path / ".map.abc.tif", tmp_path / ".map.abcd1234.png",
              tmp_path / ".mapx.abcd1234.tif", tmp_path / "map.tif"]
    for p in mine + others:
        p.write_bytes(b"x")
    assert remove_leftovers(target) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in others)
