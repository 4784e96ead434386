"""Atomic output files: nothing partial, nothing overwritten, leftovers recognised."""

import os
import stat

import pytest

from rectify.errors import OutputError
from rectify.files import (
    atomic_output,
    check_distinct,
    remove_leftovers,
    temporary_name,
    write_text,
)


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
    mine = [temporary_name(target) for _ in range(2)]
    others = [tmp_path / ".map.abcd1234.tif",  # a user's hidden file of the old shape
              tmp_path / ".rectify-tmp.map.ABCD1234.tif",  # not the temporary alphabet
              tmp_path / ".rectify-tmp.map.abc.tif",
              tmp_path / ".rectify-tmp.map.abcd1234.png",
              tmp_path / ".rectify-tmp.mapx.abcd1234.tif", tmp_path / "map.tif"]
    for p in mine + others:
        p.write_bytes(b"x")
    assert remove_leftovers(target) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in others)


def test_new_files_follow_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    old = os.umask(0o022)
    try:
        new = write_text(tmp_path / "new.txt", "x")
        assert stat.S_IMODE(new.stat().st_mode) == 0o644
        kept = tmp_path / "kept.txt"
        kept.write_text("old")
        os.chmod(kept, 0o664)
        write_text(kept, "new", overwrite=True)
        assert stat.S_IMODE(kept.stat().st_mode) == 0o664
    finally:
        os.umask(old)


def test_outputs_distinct_from_inputs_and_each_other(tmp_path):
    img = tmp_path / "a.jpg"
    img.write_bytes(b"x")
    check_distinct([img, None], [tmp_path / "o.png", None, tmp_path / "o.json"])
    with pytest.raises(OutputError, match=r"a\.jpg: is an input of this command"):
        check_distinct([img], [tmp_path / "sub" / ".." / "a.jpg"])
    with pytest.raises(OutputError, match=r"o\.png: is given for two outputs"):
        check_distinct([img], [tmp_path / "o.png", tmp_path / "o.png"])


def test_check_regular_file_refuses_what_a_read_could_not_finish(tmp_path):
    from rectify.errors import InputError
    from rectify.files import check_regular_file

    ok = tmp_path / "pts.csv"
    ok.write_text("col,row,x,y\n")
    assert check_regular_file(ok, "control-point file") == 12
    with pytest.raises(InputError, match=r"pts\.csv: 0\.0 MiB is larger than a "
                                         r"control-point file may be"):
        check_regular_file(ok, "control-point file", max_bytes=10)
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match=r"pipe\.csv: is a FIFO, expected a regular image"):
        check_regular_file(fifo, "image")  # returns at once: a read would block
    with pytest.raises(InputError, match=r"is a device, expected a regular control-point"):
        check_regular_file("/dev/zero", "control-point file")
    with pytest.raises(InputError, match=r"is a folder"):
        check_regular_file(tmp_path, "image")
    with pytest.raises(InputError, match=r"nope\.csv: no such control-point file"):
        check_regular_file(tmp_path / "nope.csv", "control-point file")
