"""Quiet codec calls: OpenCV's log off, and what libjpeg/libpng print on descriptor 2 caught.

While a codec call runs, descriptor 2 points at an unnamed temporary file; the codec
messages found there go to the caller, any other line to the real descriptor 2 afterwards
(docs/image.md).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import tempfile
import threading
from collections.abc import Iterator

import cv2

__all__ = ["quiet_opencv", "CORRUPT"]

#: The first words of libjpeg's warnings (``JWRN_*`` in its ``jerror.h``) and of libpng's
#: warnings and errors.
CODEC_MESSAGES = (
    "Corrupt JPEG data", "Premature end of JPEG file", "Unknown Adobe color transform",
    "Inconsistent progression sequence", "Warning: unknown JFIF revision",
    "Invalid SOS parameters", "Application transferred too many scanlines", "libpng ",
)

#: Messages for data the decoder had to invent (grey filler) or could not decode.
CORRUPT = ("Corrupt JPEG data", "Premature end of JPEG file", "libpng error")


@dataclasses.dataclass
class _Capture:
    log_level: int  # OpenCV's, before
    file: io.BufferedRandom | None = None  # None: descriptor 2 was left alone
    saved_fd: int = -1  # a duplicate of the real descriptor 2

    @classmethod
    def start(cls) -> _Capture:
        logging = cv2.utils.logging
        capture = cls(logging.getLogLevel())
        logging.setLogLevel(logging.LOG_LEVEL_SILENT)
        try:
            with contextlib.ExitStack() as undo:
                file = undo.enter_context(tempfile.TemporaryFile())
                saved = os.dup(2)
                undo.callback(os.close, saved)
                os.dup2(file.fileno(), 2)
                undo.pop_all()
        except OSError:  # no descriptor 2 to redirect, or no temporary file: none captured
            return capture
        capture.file, capture.saved_fd = file, saved
        return capture

    def end(self) -> bytes:
        """Point descriptor 2 back where it was; what it received meanwhile."""
        cv2.utils.logging.setLogLevel(self.log_level)
        if self.file is None:
            return b""
        try:
            os.dup2(self.saved_fd, 2)
        finally:
            os.close(self.saved_fd)
            with self.file:
                data = _read_from(self.file, 0)
        return data


_lock = threading.Lock()
_capture: _Capture | None = None
_users = 0


def _read_from(file: io.BufferedRandom, offset: int) -> bytes:
    """The capture file from ``offset`` on (``_lock`` held), leaving the file position, at
    which the codecs write, at the end."""
    fd = file.fileno()
    size = os.fstat(fd).st_size
    if size <= offset:
        return b""
    if hasattr(os, "pread"):
        return os.pread(fd, size - offset, offset)
    os.lseek(fd, offset, os.SEEK_SET)
    try:
        return os.read(fd, size - offset)
    finally:
        os.lseek(fd, 0, os.SEEK_END)


def _split(data: bytes) -> tuple[list[str], bytes]:
    """The codec messages among captured lines, and the other lines as they were."""
    codec: list[str] = []
    other: list[bytes] = []
    for line in data.splitlines(keepends=True):
        text = line.decode("utf-8", "replace").strip()
        if text.startswith(CODEC_MESSAGES):
            codec.append(text)
        else:
            other.append(line)
    return codec, b"".join(other)


def _write_fd2(data: bytes) -> None:
    with contextlib.suppress(OSError):
        view = memoryview(data)
        while view:
            view = view[os.write(2, view):]


@contextlib.contextmanager
def quiet_opencv() -> Iterator[list[str]]:
    """Enclose one codec call; the list yielded receives, when the block ends, the codec
    messages printed meanwhile (with several threads at once, maybe another's too)."""
    global _capture, _users
    with _lock:
        if _capture is None:
            _capture = _Capture.start()
        capture = _capture
        _users += 1
        start = 0 if capture.file is None else os.fstat(capture.file.fileno()).st_size
    mine: list[str] = []
    try:
        yield mine
    finally:
        with _lock:
            _users -= 1
            if _users == 0:
                _capture = None
                data = capture.end()
                codec, _ = _split(data[start:])
                _write_fd2(_split(data)[1])
            elif capture.file is not None:
                codec, _ = _split(_read_from(capture.file, start))
            else:
                codec = []
            mine.extend(codec)
