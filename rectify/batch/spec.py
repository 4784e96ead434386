"""What to do with every image of a batch; angles in radians (``verticals``)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from rectify.errors import OptionError, OutputError
from rectify.jobs import (
    GridOptions,
    VerticalsOptions,
    WarpOptions,
    check_background_format,
    crs_text,
)
from rectify.jobs.lenses import check_lens_options
from rectify.lens import Lens, read_lens
from rectify.warp import parse_background

__all__ = ["FORMATS", "BatchSpec", "check_alpha"]

#: Output formats selectable with ``BatchSpec.format``, and the extension each writes.
FORMATS = {"png": ".png", "jpg": ".jpg", "tif": ".tif"}
_LOSSY = (".jpg", ".jpeg", ".webp")  # the formats whose bytes ``quality`` decides
_POINTS_OPTIONS = (("extent", "points"), ("resolution", None), ("size", None),
                   ("refine", False), ("robust", None), ("estimate_distortion", None),
                   ("crs", None))
_VERTICALS_OPTIONS = (("focal_px", None), ("focal_mm", None), ("sensor_width_mm", None),
                      ("strength", 1.0), ("aspect", 1.0), ("crop", False))


@dataclass(frozen=True)
class BatchSpec:
    """What to do with every image of a batch.

    ``points``: one control-point file for every image; without it and ``verticals``,
    each ``NAME.ext`` uses its sidecar ``NAME.csv``, ``NAME.json`` or ``NAME.points``.
    ``verticals``: correct converging verticals instead, ``"auto"`` or the camera's tilt in
    radians. The grid options are checked as :attr:`grid`, the corrections' as
    :attr:`corrections`. ``format`` (png, jpg, tif; any case): default the input's own.
    ``camera``: a calibration file, read once as :attr:`lens`, or ``"auto"`` (each image's
    lensfun profile); ``estimate_distortion``: ``"k1"`` or ``"k1,k2"`` per image; ``crs``
    (``"EPSG:N"``, a WKT or a ``.prj`` file) overrides each points file's own.
    A bad value, or options that conflict or do not apply to the mode: :class:`OptionError`.
    """

    points: Path | None = None
    verticals: str | float | None = None
    extent: str | tuple[float, float, float, float] = "points"
    resolution: float | None = None
    size: tuple[int, int | None] | None = None
    refine: bool = False
    robust: str | None = None
    focal_px: float | None = None
    focal_mm: float | None = None
    sensor_width_mm: float | None = None
    strength: float = 1.0
    aspect: float = 1.0
    crop: bool = False
    options: WarpOptions = WarpOptions()
    format: str | None = None
    camera: Path | str | None = None
    estimate_distortion: str | None = None
    crs: str | None = None

    grid: GridOptions = dataclasses.field(init=False, repr=False, compare=False)
    lens: Lens | str | None = dataclasses.field(init=False, repr=False, compare=False)
    corrections: VerticalsOptions | None = dataclasses.field(init=False, repr=False,
                                                             compare=False)

    def __post_init__(self):
        if self.points is not None:
            object.__setattr__(self, "points", Path(self.points))
            if self.verticals is not None:
                raise OptionError(("points", "verticals"),
                                  "give control points or verticals, not both")
        if self.format is not None:
            if str(self.format).lower() not in FORMATS:
                raise OptionError(("format",), f"expected one of {', '.join(FORMATS)}, "
                                  f"got {self.format!r}")
            object.__setattr__(self, "format", str(self.format).lower())
            check_alpha(self.options, FORMATS[self.format], ("format", "background"))
        for name in ("compress", "cog"):
            if getattr(self.options, name) not in (None, False) and self.format != "tif":
                raise OptionError((name, "format"), "applies to TIFF outputs: add --format tif")
        if self.options.cog:
            from rectify.image.cog import rasterio_module

            rasterio_module()  # installed: checked once, not image by image
        object.__setattr__(self, "estimate_distortion",
                           check_lens_options(self.estimate_distortion, self.robust))
        lens = self.camera
        if lens is not None and str(lens) != "auto":
            lens = read_lens(lens)
        object.__setattr__(self, "lens", lens)
        if self.crs is not None:
            object.__setattr__(self, "crs", crs_text(self.crs))
        grid = GridOptions(self.extent, self.resolution, self.size)
        object.__setattr__(self, "grid", grid)
        for name in ("extent", "resolution", "size"):  # in the forms the grid checked
            object.__setattr__(self, name, getattr(grid, name))
        object.__setattr__(self, "corrections", None)
        if self.verticals is None:
            if given := self._given(_VERTICALS_OPTIONS):
                raise OptionError(given, "verticals options do not apply to control points")
            return
        if given := self._given(_POINTS_OPTIONS):
            raise OptionError(given, "control-point options do not apply to verticals mode")
        if self.options.world_file:
            raise OptionError(("world_file",), "verticals mode writes no world file: its "
                              "outputs are not georeferenced")
        object.__setattr__(self, "corrections", self._corrections())

    def _corrections(self) -> VerticalsOptions:
        if isinstance(self.verticals, str) and self.verticals != "auto":
            raise OptionError(("verticals",), "expected 'auto' or a tilt in radians, "
                              f"got {self.verticals!r}")
        auto = self.verticals == "auto"
        fields = {name: getattr(self, name) for name, _ in _VERTICALS_OPTIONS}
        try:
            corrections = VerticalsOptions(tilt=None if auto else self.verticals, auto=auto,
                                           **fields)
        except OptionError as exc:  # the tilt is batch's ``verticals``
            names = ["verticals" if n == "tilt" else n for n in exc.names]
            raise OptionError(names, exc.reason) from None
        if not auto:
            object.__setattr__(self, "verticals", corrections.tilt)
        for name in fields:
            object.__setattr__(self, name, getattr(corrections, name))
        return corrections

    def _given(self, defaults) -> list[str]:
        return [name for name, default in defaults if getattr(self, name) != default]

    @property
    def mode(self) -> str:
        """``"points"`` (one set for all), ``"sidecar"`` or ``"verticals"``."""
        if self.verticals is not None:
            return "verticals"
        return "points" if self.points is not None else "sidecar"

    def normalized(self, suffix: str | None = None) -> dict:
        """The options that decide an output's content, as JSON data; with the output's
        ``suffix``, ``quality`` only where it decides the bytes (JPEG, WebP). Paths (their
        bytes enter the fingerprint) and ``overwrite`` are left out."""
        warp = dataclasses.asdict(self.options)
        del warp["overwrite"]
        for name, default in (("compress", None), ("cog", False)):  # as for the CRS below
            if warp[name] == default:
                del warp[name]
        background = parse_background(self.options.background)
        warp["background"] = list(background) if isinstance(background, tuple) else background
        if suffix is not None and not self._lossy(suffix):
            warp["quality"] = None
        extent = self.extent if isinstance(self.extent, str) else [float(v) for v in self.extent]
        fields = {name: getattr(self, name) for name, _ in _POINTS_OPTIONS + _VERTICALS_OPTIONS}
        lens = {}  # only when given: the digests of earlier summaries stay as they were
        for name in ("estimate_distortion", "crs"):
            if fields[name] is None:
                del fields[name]
        if isinstance(self.lens, str):
            lens = {"camera": self.lens}
        elif self.lens is not None:
            lens = {"camera": {"size": [self.lens.width, self.lens.height],
                               "camera_matrix": self.lens.camera_matrix.tolist(),
                               "distortion": self.lens.distortion.tolist()}}
        return {"mode": self.mode, "verticals": self.verticals, **fields, "extent": extent,
                "size": None if self.size is None else list(self.size),
                "format": self.format, "warp": warp, **lens}

    def digest(self, suffix: str | None = None) -> str:
        """SHA-256 (hex) of :meth:`normalized` as canonical JSON."""
        text = json.dumps(self.normalized(suffix), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def options_for(self, output: Path) -> WarpOptions:
        """The warp options of one output: ``quality`` only for JPEG and WebP files (and
        JPEG-compressed TIFFs)."""
        if self.options.quality is not None and not self._lossy(output.suffix):
            return dataclasses.replace(self.options, quality=None)
        return self.options

    def _lossy(self, suffix: str) -> bool:
        """Whether ``quality`` decides the bytes of an output with this suffix."""
        return suffix.lower() in _LOSSY or (self.options.compress == "jpeg"
                                            and suffix.lower() in (".tif", ".tiff"))


def check_alpha(options: WarpOptions, suffix: str, names: tuple[str, ...],
                example: str | None = None) -> None:
    """Refuse a transparent background for a format without alpha
    (:func:`rectify.jobs.check_background_format`), as an :class:`OptionError`."""
    try:
        check_background_format(Path(f"output{suffix}"), options)
    except OutputError:
        what = f"{example} would be written as {suffix}" if example else f"{suffix} has none"
        raise OptionError(names, f"a transparent background needs a format with alpha: "
                          f"{what}; choose png or tif") from None
