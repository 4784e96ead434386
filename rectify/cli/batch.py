"""``rectify batch``: every image of a folder tree, in parallel or on a Dask cluster."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app
from rectify.errors import shown as _shown

_MAX_FAILURES_SHOWN = 10


InputDir = Annotated[Path, typer.Argument(
    show_default=False, help="Folder of images (.jpg .jpeg .png .tif .tiff .webp), walked "
    "recursively, following links to folders (each folder once), hidden files skipped.")]
OutputDir = Annotated[Path, typer.Option(
    "--output", "-o", show_default=False, help="Output folder; mirrors the input's "
    "sub-folders. Not inside INPUT_DIR, also not through a link.")]
Points = Annotated[Path | None, typer.Option(
    "--points", show_default=False, help="One control-point file (.csv, .json, .points) for "
    "every image. Default: the sidecar NAME.csv, NAME.json or NAME.points of each NAME.jpg.")]
Verticals = Annotated[str | None, typer.Option(
    "--verticals", parser=opt.pan, metavar="auto|DEG", show_default=False,
    help="Correct converging verticals instead: 'auto' (tilt estimated from each image) or "
    "the camera tilt in degrees.")]
Glob = Annotated[str | None, typer.Option(
    "--glob", show_default=False, help="Only images matching PATTERN (case-insensitive): "
    "the file name, or with '/' the path relative to INPUT_DIR ('*' matches across folders).")]
Format = Annotated[str | None, typer.Option(
    "--format", show_default=False, help="Output format png, jpg or tif. Default: the input's.")]
Workers = Annotated[int | None, typer.Option(
    "--workers", "-j", show_default=False, help="Local worker processes. Default: the cores.")]
Scheduler = Annotated[str | None, typer.Option(
    "--scheduler", show_default=False, help="Run on a dask.distributed scheduler at "
    "tcp://HOST:PORT. It must answer within 10 s and have a worker within 30 s.")]
Resume = Annotated[bool, typer.Option(
    "--resume", help="Skip images whose output exists and whose input, points and options "
    "are unchanged since the last run; redo the others, replacing without --overwrite only "
    "what this folder's batch wrote for images it left unfinished (also after a kill).")]
Quiet = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No progress and no table; failures still set the exit code and "
    "get one error line.")]


@app.command("batch")
@opt.correction_options
def batch_cli(
    input_dir: InputDir, output: OutputDir, points: Points = None, verticals: Verticals = None,
    glob: Glob = None, format: Format = None, resolution: opt.Resolution = None,
    size: opt.Size = None, extent: opt.Extent = None, interp: opt.Interp = "linear",
    background: opt.Background = None, world_file: opt.WorldFile = False,
    compress: opt.Compress = None, cog: opt.Cog = False,
    refine: opt.Refine = False, robust: opt.Robust = None, quality: opt.Quality = None,
    max_pixels: opt.MaxPixels = 500.0, ignore_exif: opt.IgnoreExif = False,
    no_antialias: opt.NoAntialias = False, workers: Workers = None,
    scheduler: Scheduler = None, resume: Resume = False, quiet: Quiet = False,
    overwrite: opt.Overwrite = False, camera: opt.Camera = None,
    estimate_distortion: opt.EstimateDistortion = None, crs: opt.CrsOption = None,
    *, correction,
) -> None:
    """Rectify every image of INPUT_DIR into OUTPUT_DIR, in parallel.

    Each image is one job, done as rectify warp (control points: --points for all, or a
    sidecar per image) or rectify verticals (--verticals) does it; a bad image fails
    alone. OUTPUT_DIR/rectify-batch.json lists every image with its status (done,
    skipped, failed; pending or interrupted after Ctrl-C), output, RMS, error, seconds
    and a fingerprint of its input, points and options for --resume. Exit code 1 if any
    image failed. Ctrl-C stops cleanly (running images finish, the summary is written); a
    second one abandons the running images. No partial file is ever left.

    On a Dask cluster (pip install 'rectify[dask]'), start a scheduler and workers, one
    thread each, on storage every worker sees at the same paths:

    \b
      dask scheduler                                         # prints tcp://HOST:8786
      dask worker tcp://HOST:8786 --nworkers 4 --nthreads 1  # on each machine
      rectify batch IN -o OUT --scheduler tcp://HOST:8786
    """
    if scheduler is None:  # the fork server imports the library on another core meanwhile
        from rectify.batch.workers import start_fork_server

        start_fork_server()
    from rectify.batch import BatchSpec
    from rectify.jobs import WarpOptions

    # the library refuses bad values (OptionError), which the app shows as usage errors
    options = WarpOptions(
        interp=interp, background=background, max_pixels=max_pixels, quality=quality,
        ignore_exif=ignore_exif, overwrite=overwrite, antialias=not no_antialias,
        world_file=world_file, compress=compress, cog=cog)
    spec = BatchSpec(
        points=points, verticals=verticals, extent=extent or "points", resolution=resolution,
        size=size, refine=refine, robust=robust, options=options, format=format,
        camera=camera, estimate_distortion=estimate_distortion, crs=crs, **correction)
    _run(input_dir, output, spec, glob=glob, resume=resume, workers=workers,
         scheduler=scheduler, quiet=quiet)


def _run(input_dir, output, spec, *, glob, resume, workers, scheduler, quiet) -> None:
    """Plan and run the batch; print the table and the error line; exit 1 or 128+N."""
    from rectify.batch import BatchInterrupted, plan_batch, run_batch

    display = _Display(quiet=quiet, terminal=sys.stderr.isatty())
    try:
        plan = plan_batch(input_dir, output, spec, glob=glob, resume=resume)
        with display:
            result = run_batch(plan, workers=workers, scheduler=scheduler,
                               progress=display.update)
    except BatchInterrupted as stop:
        # stopped and summarised: a further Ctrl-C must not cut the report short
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        result = stop.result
        display.table(result)
        done = result.counts["done"] + result.counts["skipped"]
        how, code = "interrupted", 130
        if stop.signum is not None:
            how, code = f"terminated ({signal.Signals(stop.signum).name})", 128 + stop.signum
        typer.echo(f"error: {how}: {done} of {len(result.records)} images finished, "
                   f"summary in {_shown(result.summary)}", err=True)
        raise typer.Exit(code) from None
    display.table(result)
    if result.failed:
        typer.echo(f"error: {len(result.failed)} of {len(result.records)} images failed (see "
                   f"{_shown(result.summary)})", err=True)
        raise typer.Exit(1)


#: Terminal columns from which the bar shows its rate, elapsed time and ETA too.
_WIDE_BAR = 100


def _stopping(n: int) -> str:
    return (f"stopping: finishing {n} image{'s' if n != 1 else ''} already handed to the "
            "workers (Ctrl-C again to abandon them)")


class _Display:
    """Progress on stderr (a rich bar on a terminal, else a line per image) and the table
    on stdout; nothing when ``quiet``."""

    def __init__(self, *, quiet: bool, terminal: bool):
        self.quiet, self.terminal = quiet, terminal
        self._bar = self._task = None

    def __enter__(self) -> _Display:
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()

    def _start_bar(self, total: int) -> None:
        """Started by the first event: nothing shows before the workers are ready."""
        if self._bar is None:
            from rich import progress as rp
            from rich.console import Console

            console = Console(stderr=True)
            count, failed = rp.MofNCompleteColumn(), rp.TextColumn("[red]{task.fields[failed]}")
            if console.width >= _WIDE_BAR:
                columns = (rp.TextColumn("rectify batch"), rp.BarColumn(), count,
                           rp.TextColumn("{task.fields[rate]}"), rp.TimeElapsedColumn(),
                           rp.TextColumn("ETA"), rp.TimeRemainingColumn(), failed)
            else:  # a narrow terminal: the count and the failures still fit on one line
                columns = (rp.BarColumn(bar_width=max(4, console.width - 24)), count, failed)
            self._bar = rp.Progress(*columns, console=console, transient=False)
            self._bar.start()
            self._task = self._bar.add_task("batch", total=total, rate="", failed="")

    def update(self, event) -> None:
        """Show one :class:`rectify.batch.BatchProgress` event."""
        if self.quiet:
            return
        failed = f"{event.failed} failed" if event.failed else ""
        if self.terminal:
            self._start_bar(event.total)
            task = self._bar.tasks[self._task]
            speed = task.finished_speed or task.speed
            rate = f"{speed:.2f} img/s" if speed else ""
            self._bar.update(self._task, completed=event.finished, rate=rate, failed=failed)
            if event.stopping is not None:
                self._bar.console.print(_stopping(event.stopping), markup=False)
            return
        if event.stopping is not None:
            typer.echo(_stopping(event.stopping), err=True)
        elif event.record is not None:
            r = event.record
            detail = r.error if r.status == "failed" else f"{r.seconds:.2f} s"
            typer.echo(f"[{event.finished}/{event.total}] {r.status} "
                       f"{_shown(r.input)}: {_shown(detail)}", err=True)

    def table(self, result) -> None:
        """Print the counts per status and the failed images (the first few) on stdout."""
        if self.quiet:
            return
        from rich.console import Console
        from rich.table import Column, Table
        from rich.text import Text

        table = Table("status", Column("images", justify="right"), title_justify="left",
                      title=f"rectify batch: {len(result.records)} images in "
                      f"{result.seconds:.1f} s ({result.executor})")
        for status, n in result.counts.items():
            if n:
                table.add_row(status, str(n))
        console = Console(soft_wrap=True)
        console.print(table)
        if failed := result.failed:
            fails = Table("failed image", "error")
            for r in failed[:_MAX_FAILURES_SHOWN]:
                fails.add_row(Text(_shown(r.input)), Text(_shown(r.error)))
            if len(failed) > _MAX_FAILURES_SHOWN:
                fails.add_row(f"… {len(failed) - _MAX_FAILURES_SHOWN} more", "see the summary")
            console.print(fails)
        console.print(f"summary: {_shown(result.summary)}", markup=False, highlight=False)
