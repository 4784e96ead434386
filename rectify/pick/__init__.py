"""``rectify pick``: a local web page to pick control points, with the fit and a rectified
preview computed by the library as the points change.

:class:`~rectify.pick.session.PickSession` holds the image, its points and their fit;
:class:`~rectify.pick.server.PickServer` serves it to a page (``static/``, plain
JavaScript) on 127.0.0.1 only, every request with the session's token. Conventions: image
``(col, row)``, pixel centres at integers, y down, on the image as shown (EXIF applied)
unless the points are QGIS ``.points`` (the stored pixels), as ``rectify warp`` reads them.
The API: ``docs/pick.md``.
"""

from __future__ import annotations

import os

from rectify.pick.server import HOST, MAX_BODY, PickServer
from rectify.pick.session import PickSession

__all__ = ["PickSession", "PickServer", "HOST", "MAX_BODY", "open_session"]


def open_session(image: str | os.PathLike, points: str | os.PathLike | None = None, *,
                 output: str | os.PathLike | None = None, port: int = 0,
                 root: str | os.PathLike = ".", token: str | None = None) -> PickServer:
    """A server (not yet serving) for the session of ``image`` and ``points``, on
    ``127.0.0.1:port``; parameters as :class:`PickSession` and :class:`PickServer`."""
    return PickServer(PickSession(image, points, output=output, root=root), port, token)
