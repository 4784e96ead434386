"""The machine-independent comparisons of :mod:`compare` pass within their tolerance and
fail beyond it, with a message of one short line."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from compare import assert_images_close, assert_same_file, assert_text_close


def test_images_within_tolerance_pass_and_beyond_it_fail_briefly(tmp_path):
    rng = np.random.default_rng(5)
    a = rng.integers(0, 256, (400, 500, 3), dtype=np.uint8)
    b = a.copy()
    b[0, 0, 0] ^= 1  # one sample one level off: 1.7e-6 of the samples
    cv2.imwrite(str(tmp_path / "a.png"), a)
    cv2.imwrite(str(tmp_path / "b.png"), b)
    assert_images_close(tmp_path / "b.png", tmp_path / "a.png")
    b[:10] = 255 - b[:10]
    cv2.imwrite(str(tmp_path / "c.png"), b)
    with pytest.raises(AssertionError) as info:
        assert_images_close(tmp_path / "c.png", tmp_path / "a.png")
    message = str(info.value).splitlines()[0]
    assert message.startswith("c.png: 2.") and "of the samples differ" in message
    assert len(message) < 200


def test_same_file_compares_digests_not_contents(tmp_path):
    (tmp_path / "a").write_bytes(bytes(1 << 20))
    (tmp_path / "b").write_bytes(bytes(1 << 20))
    assert_same_file(tmp_path / "a", tmp_path / "b")
    (tmp_path / "b").write_bytes(bytes(1 << 20) + b"x")
    with pytest.raises(AssertionError) as info:
        assert_same_file(tmp_path / "a", tmp_path / "b")
    assert "1048576 bytes" in str(info.value) and len(str(info.value).splitlines()[0]) < 200


def test_text_numbers_within_tolerance(tmp_path):
    (tmp_path / "a.csv").write_text("name,x\nP1,1.0000000000001\n")
    (tmp_path / "b.csv").write_text("name,x\nP1,1.0\n")
    assert_text_close(tmp_path / "a.csv", tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("name,x\nP1,1.001\n")
    with pytest.raises(AssertionError, match=r"c\.csv: number 1 is 1\.001, expected 1\.0"):
        assert_text_close(tmp_path / "c.csv", tmp_path / "b.csv")
    (tmp_path / "d.csv").write_text("name,x\nQ1,1.0\n")
    with pytest.raises(AssertionError, match="differs from b.csv beyond numbers"):
        assert_text_close(tmp_path / "d.csv", tmp_path / "b.csv")
    (tmp_path / "a.json").write_text('{"p": [1.0, 2], "n": "x"}')
    (tmp_path / "b.json").write_text('{"p": [1.00000000000001, 2], "n": "x"}')
    assert_text_close(tmp_path / "a.json", tmp_path / "b.json")
    (tmp_path / "c.json").write_text('{"p": [1.5, 2], "n": "x"}')
    with pytest.raises(AssertionError, match=r"c\.json\.p\[0\]: 1\.5, expected 1\.0"):
        assert_text_close(tmp_path / "c.json", tmp_path / "a.json")
