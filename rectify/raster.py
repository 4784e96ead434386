"""Temporary re-export of :mod:`rectify.image` and :mod:`rectify.georef` (issue 13); removed
once every caller imports from those modules."""

from rectify import georef
from rectify.georef import georeferencing_files, world_file_path, write_prj, write_world_file
from rectify.image.alpha import full_scale, premultiply, unpremultiply
from rectify.image.capture import quiet_opencv as _quiet_opencv  # noqa: F401
from rectify.image.codecs import (
    DEFAULT_MAX_PIXELS,
    REDUCTIONS,
    Image,
    image_size,
    megapixels,
    read_image,
    write_image,
)
from rectify.image.exif import Exif, apply_orientation, orientation_matrix, read_exif
from rectify.image.formats import check_writable_format, writable_extensions

__all__ = [
    "Exif", "Image", "read_exif", "read_image", "image_size", "write_image",
    "check_writable_format", "writable_extensions", "full_scale", "orientation_matrix",
    "apply_orientation", "premultiply", "unpremultiply", "world_file_path",
    "georeferencing_files", "write_world_file", "read_world_file", "write_prj", "REDUCTIONS",
    "DEFAULT_MAX_PIXELS", "megapixels",
]


def read_world_file(path) -> tuple[float, float, float, float, float, float]:
    """The old return type: ``(A, D, B, E, C, F)``; :func:`rectify.georef.read_world_file`
    gives a :class:`rectify.georef.GeoTransform`."""
    return georef.read_world_file(path).to_world_file()
