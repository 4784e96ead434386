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
    with pytest.raises(InputError, match=r"pts\.csv: 12 bytes, larger than a "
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


def test_output_set_appears_together_or_not_at_all(tmp_path, monkeypatch):
    from rectify.files import OutputSet

    (tmp_path / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with OutputSet(overwrite=True) as outputs:
            outputs.write_text(tmp_path / "a.json", "{}")
            outputs.write_text(tmp_path / "old.txt", "new")
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"]
    # a rename that fails midway undoes those done, where nothing was there before
    replace = os.replace

    def failing(src, dst):
        if str(dst).endswith("b.png"):
            raise OSError(28, os.strerror(28))
        replace(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OutputError, match=r"b\.png: cannot write: No space left on device$"):
        with OutputSet(overwrite=True) as outputs:
            outputs.write_text(tmp_path / "a.json", "{}")
            outputs.write_bytes(tmp_path / "b.png", b"png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"]


def test_leftovers_by_age_and_lock(tmp_path):
    import fcntl
    import time

    target = tmp_path / "o.png"
    new, old, held = (temporary_name(target) for _ in range(3))
    for p in (new, old, held):
        p.write_bytes(b"x")
    t = time.time() - 3600
    os.utime(old, (t, t))
    os.utime(held, (t, t))
    with open(held, "rb") as f:  # another open file: its lock is another writer's
        fcntl.flock(f, fcntl.LOCK_EX)
        assert remove_leftovers(target, since=time.time() - 60) == 1
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted([new.name, held.name])
    assert remove_leftovers(target, since=time.time() - 60) == 1
    assert [p.name for p in tmp_path.iterdir()] == [new.name]
    other = temporary_name(tmp_path / "report.json")
    other.write_bytes(b"x")
    assert remove_leftovers(target, folder=True) == 2
    assert list(tmp_path.iterdir()) == []


def test_names_too_long_for_the_temporary_name(tmp_path):
    from rectify.files import check_writable

    limit = os.pathconf(tmp_path, "PC_NAME_MAX") - 22
    check_writable(tmp_path / ("a" * limit))
    with pytest.raises(OutputError, match=rf"file name too long \({limit + 1} bytes; at most "
                                          rf"{limit} in "):
        write_text(tmp_path / ("a" * (limit + 1)), "x")
    assert list(tmp_path.iterdir()) == []


def test_placing_a_file_never_replaces_one_that_appeared_meanwhile(tmp_path):
    """The last step of a commit, without overwrite: a name taken since the check keeps
    its file (a link fails where a rename would replace it silently)."""
    from rectify.files import _place

    target, tmp = tmp_path / "out.png", tmp_path / ".rectify-tmp.out.abcdefgh.png"
    tmp.write_text("new")
    target.write_text("the user's, written after the check")
    with pytest.raises(OutputError, match=r"out\.png: appeared while writing"):
        _place(tmp, target, overwrite=False)
    assert target.read_text() == "the user's, written after the check"
    assert tmp.read_text() == "new"  # left for the caller's clean-up
    target.unlink()
    _place(tmp, target, overwrite=False)
    assert target.read_text() == "new" and not tmp.exists()
    tmp.write_text("newer")
    _place(tmp, target, overwrite=True)
    assert target.read_text() == "newer" and not tmp.exists()


def test_read_text_is_bounded_and_names_the_files_role(tmp_path, monkeypatch):
    from rectify import files
    from rectify.errors import FileFormatError, InputError

    path = tmp_path / "a.wld"
    path.write_bytes(b"\xef\xbb\xbf1\r\n2\r3\n")
    assert files.read_text(path, "world file") == "1\n2\n3\n"
    monkeypatch.setattr(files, "MAX_TEXT_BYTES", 4)
    with pytest.raises(InputError, match=r"a\.wld: 10 bytes, larger than a world file may be"):
        files.read_text(path, "world file")
    path.write_bytes(b"1\n\xe92\n")
    monkeypatch.setattr(files, "MAX_TEXT_BYTES", 64)
    with pytest.raises(FileFormatError, match=r"a\.wld, line 2: not UTF-8 text"):
        files.read_text(path, "world file")
    with pytest.raises(InputError, match=r"no\.wld: no such world file"):
        files.read_text(tmp_path / "no.wld", "world file")
