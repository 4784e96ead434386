"""``rectify pick``: serve a page to pick control points on an image, on 127.0.0.1 only."""

from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


@app.command("pick")
def pick_cli(
    image: opt.InputImage,
    points: Annotated[Path | None, typer.Argument(
        help="Control points to start from (.csv, .json, .points).", show_default=False)] = None,
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", show_default=False,
        help="Where the page saves by default, inside the current folder (.csv, .json or "
        ".points by extension; default POINTS, else IMAGE's name with .csv).")] = None,
    port: Annotated[int, typer.Option(
        "--port", min=0, max=65535, help="Port on 127.0.0.1 (0: a free one).")] = 0,
    no_browser: Annotated[bool, typer.Option(
        "--no-browser", help="Do not open the default browser.")] = False,
) -> None:
    """Pick control points on IMAGE in a local web page, with live residuals and a
    rectified preview; stop with Ctrl-C.

    Prints `open http://127.0.0.1:PORT/?token=TOKEN` first: every request needs the token.
    The page reads and saves files inside the current folder only. Points refer to the
    image as shown (EXIF orientation applied), those of QGIS .points files to the stored
    pixels, as `rectify warp` reads them.
    """
    import threading
    import webbrowser

    from rectify.interrupts import Terminated
    from rectify.pick import open_session

    server = open_session(image, points, output=output, port=port)
    try:
        typer.echo(f"open {server.url}")
        typer.echo("serving on 127.0.0.1 only; Ctrl-C stops", err=True)
        if not no_browser:  # in a thread: a console browser must not hold up the server
            threading.Thread(target=webbrowser.open, args=(server.url,), daemon=True).start()
        server.serve_forever()
    except Terminated:  # SIGTERM, SIGHUP: exit 143, 129 as every command does
        raise
    except KeyboardInterrupt:
        typer.echo("stopped", err=True)
    finally:
        server.server_close()
        server.session.tiles.wait()
