"""Tests of rectify.image: real files through OpenCV, EXIF against Pillow, geometry of
reduced decoding, premultiplied alpha and the error messages."""

import errno
import hashlib
import json
import math
import os
import pathlib
import struct
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image as PILImage
from PIL import ImageOps, TiffImagePlugin

from rectify.errors import InputError, OutputError
from rectify.image import codecs
from rectify.image.alpha import full_scale, premultiply, unpremultiply
from rectify.image.capture import quiet_opencv
from rectify.image.codecs import image_size, read_image, write_image
from rectify.image.exif import Exif, apply_orientation, orientation_matrix, read_exif
from rectify.image.formats import check_writable_format, writable_extensions

RNG_SEED = 20261214


def rng(offset=0):
    return np.random.default_rng(RNG_SEED + offset)


def random_pixels(shape, dtype, offset=0):
    g = rng(offset)
    if np.dtype(dtype).kind == "f":
        return g.random(shape, dtype=np.float32)
    return g.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True, dtype=dtype)


def folder_is(tmp_path, names):
    """Assert the folder holds exactly ``names``: nothing partial, no temporary file."""
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


def gaussian_blob(height, width, cx, cy, sigma=5.0):
    y, x = np.mgrid[0:height, 0:width]
    return np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma**2))


def centroid(channel, background):
    """Intensity-weighted centre ``(col, row)`` above a known background level."""
    w = channel.astype(np.float64) - background
    rows, cols = np.mgrid[0 : w.shape[0], 0 : w.shape[1]]
    return np.array([(w * cols).sum() / w.sum(), (w * rows).sum() / w.sum()])


def pillow_exif(orientation=None, make=None, model=None, focal=None, f35=None):
    exif = PILImage.Exif()
    if orientation is not None:
        exif[0x0112] = orientation
    if make is not None:
        exif[0x010F] = make
    if model is not None:
        exif[0x0110] = model
    sub = exif.get_ifd(0x8769)
    if focal is not None:
        sub[0x920A] = TiffImagePlugin.IFDRational(*focal)
    if f35 is not None:
        sub[0xA405] = f35
    return exif


def tiff_block(byte_order, ifd0, exif_ifd=()):
    """A TIFF structure written independently of the parser under test.

    Entries are ``(tag, type, value)``: type 2 a str, 3/4 an int, 5 a ``(num, den)`` pair.
    Values longer than 4 bytes go to a data area after the IFDs.
    """
    bo = byte_order

    def encode(typ, value):
        if typ == 2:
            raw = value.encode() + b"\0"
            return raw, len(raw)
        if typ == 5:
            return struct.pack(bo + "II", *value), 1
        return struct.pack(bo + {3: "H", 4: "I"}[typ], value), 1

    ifd0 = list(ifd0)
    ifd0_offset = 8
    n0 = len(ifd0) + (1 if exif_ifd else 0)
    sub_offset = ifd0_offset + 2 + 12 * n0 + 4
    data_offset = sub_offset + (2 + 12 * len(exif_ifd) + 4 if exif_ifd else 0)
    if exif_ifd:
        ifd0.append((0x8769, 4, sub_offset))
    data = bytearray()

    def ifd(entries):
        out = bytearray(struct.pack(bo + "H", len(entries)))
        for tag, typ, value in sorted(entries):
            raw, count = encode(typ, value)
            if len(raw) <= 4:
                field = raw.ljust(4, b"\0")
            else:
                field = struct.pack(bo + "I", data_offset + len(data))
                data.extend(raw)
            out += struct.pack(bo + "HHI", tag, typ, count) + field
        return out + b"\0\0\0\0"

    head = (b"II" if bo == "<" else b"MM") + struct.pack(bo + "HI", 42, ifd0_offset)
    body = ifd(ifd0) + (ifd(list(exif_ifd)) if exif_ifd else b"")
    return head + body + bytes(data)


def jpeg_with_app1(path, payload, pixels=None):
    """Write a JPEG whose first segment after SOI is APP1 ``Exif\\0\\0`` + payload."""
    if pixels is None:
        pixels = np.full((8, 8), 100, np.uint8)
    encoded = cv2.imencode(".jpg", pixels)[1].tobytes()
    segment = b"Exif\0\0" + payload
    app1 = b"\xff\xe1" + struct.pack(">H", len(segment) + 2) + segment
    path.write_bytes(encoded[:2] + app1 + encoded[2:])
    return path


CAMERA_BLOCK_FIELDS = dict(
    orientation=6,
    make="Acme",
    model="Rectifier 3000",
    focal_length_mm=4.25,
    focal_length_35mm=26.0,
    focal_plane_x_resolution=4000 / 6.17,
    focal_plane_y_resolution=3000 / 4.55,
    focal_plane_resolution_unit=4,
    pixel_x_dimension=4000,
    pixel_y_dimension=3000,
)


def camera_block(byte_order):
    return tiff_block(
        byte_order,
        [(0x0112, 3, 6), (0x010F, 2, "Acme"), (0x0110, 2, "Rectifier 3000")],
        [
            (0x920A, 5, (17, 4)),
            (0xA405, 3, 26),
            (0xA20E, 5, (4000 * 100, 617)),
            (0xA20F, 5, (3000 * 100, 455)),
            (0xA210, 3, 4),
            (0xA002, 4, 4000),
            (0xA003, 3, 3000),
        ],
    )


# --- round trips through real files -------------------------------------------------------

ROUND_TRIPS = [
    (ext, dtype, channels)
    for ext, dtypes in [
        (".png", [np.uint8, np.uint16]),
        (".tif", [np.uint8, np.uint16, np.float32]),
        (".tiff", [np.uint16]),
    ]
    for dtype in dtypes
    for channels in (1, 3, 4)
]


@pytest.mark.parametrize(("ext", "dtype", "channels"), ROUND_TRIPS)
def test_round_trip_keeps_dtype_channels_and_pixels(tmp_path, ext, dtype, channels):
    shape = (23, 37) if channels == 1 else (23, 37, channels)
    pixels = random_pixels(shape, dtype)
    path = write_image(tmp_path / f"img{ext}", pixels)
    img = read_image(path)
    assert img.pixels.dtype == np.dtype(dtype)
    assert img.pixels.shape == shape
    np.testing.assert_array_equal(img.pixels, pixels)
    assert (img.orientation, img.scale, img.full_size) == (1, 1, (37, 23))
    assert (img.width, img.height, img.channels) == (37, 23, channels)
    folder_is(tmp_path, [f"img{ext}"])


@pytest.mark.parametrize("channels", [3, 4])
def test_webp_lossless_round_trip(tmp_path, channels):
    pixels = random_pixels((19, 28, channels), np.uint8)
    if channels == 4:
        pixels[..., 3] = 255  # colour under alpha 0 is not kept by lossless WebP
        pixels[::3, :, 3] = 17
    path = write_image(tmp_path / "img.webp", pixels)
    np.testing.assert_array_equal(read_image(path).pixels, pixels)
    assert image_size(path) == (28, 19)


def test_channel_order_is_bgr_against_pillow(tmp_path):
    bgra = np.zeros((2, 3, 4), np.uint8)
    bgra[0, 0] = (255, 0, 0, 255)  # blue
    bgra[0, 1] = (0, 255, 0, 255)  # green
    bgra[0, 2] = (0, 0, 255, 128)  # red, half transparent
    write_image(tmp_path / "order.png", bgra)
    rgba = np.asarray(PILImage.open(tmp_path / "order.png").convert("RGBA"))
    np.testing.assert_array_equal(rgba[0], [(0, 0, 255, 255), (0, 255, 0, 255), (255, 0, 0, 128)])

    rgb = random_pixels((5, 7, 3), np.uint8)
    PILImage.fromarray(rgb).save(tmp_path / "pillow.png")
    np.testing.assert_array_equal(read_image(tmp_path / "pillow.png").pixels,
                                  rgb[..., ::-1])


def test_jpeg_default_quality_is_95_and_quality_is_passed(tmp_path):
    gradient = np.add.outer(np.arange(40), np.arange(60)).astype(np.uint8) * 3
    pixels = np.dstack([gradient, gradient[::-1], rng().integers(0, 255, (40, 60), np.uint8)])
    default = write_image(tmp_path / "default.jpg", pixels)
    low = write_image(tmp_path / "low.jpeg", pixels, quality=30)
    for path, quality in ((default, 95), (low, 30)):
        encoded = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, quality])[1]
        # the same encoder on the same machine: the quality is what differs
        assert hashlib.sha256(path.read_bytes()).digest() == hashlib.sha256(encoded).digest()
    err_default = np.abs(read_image(default).pixels.astype(int) - pixels).mean()
    err_low = np.abs(read_image(low).pixels.astype(int) - pixels).mean()
    assert err_default < err_low
    grey = write_image(tmp_path / "grey.JPG", gradient)
    assert read_image(grey).pixels.ndim == 2


def test_write_image_overwrite(tmp_path):
    first = np.zeros((4, 5), np.uint8)
    second = np.full((4, 5), 7, np.uint8)
    path = write_image(tmp_path / "a.png", first)
    with pytest.raises(OutputError, match=r"a\.png: exists already \(use --overwrite"):
        write_image(path, second)
    np.testing.assert_array_equal(read_image(path).pixels, first)
    write_image(path, second, overwrite=True)
    np.testing.assert_array_equal(read_image(path).pixels, second)
    folder_is(tmp_path, ["a.png"])


# --- EXIF orientation ---------------------------------------------------------------------


def asymmetric_rgb():
    """An image no flip or transpose maps onto itself: a gradient plus a marked corner."""
    rows, cols = np.mgrid[0:12, 0:17]
    rgb = np.dstack([rows * 20, cols * 15, (rows * cols) % 251]).astype(np.uint8)
    rgb[0, 0] = (255, 255, 255)
    return rgb


@pytest.mark.parametrize("orientation", range(1, 9))
@pytest.mark.parametrize("ext", [".tif", ".png"])
def test_orientation_lossless_matches_pillow_exif_transpose(tmp_path, orientation, ext):
    path = tmp_path / f"o{orientation}{ext}"
    PILImage.fromarray(asymmetric_rgb()).save(path, exif=pillow_exif(orientation))
    viewer = np.asarray(ImageOps.exif_transpose(PILImage.open(path)))[..., ::-1]
    img = read_image(path)
    np.testing.assert_array_equal(img.pixels, viewer)
    assert img.orientation == img.exif.orientation == orientation
    assert img.full_size == image_size(path) == (viewer.shape[1], viewer.shape[0])

    stored = read_image(path, ignore_exif=True)
    np.testing.assert_array_equal(stored.pixels, asymmetric_rgb()[..., ::-1])
    assert stored.orientation == 1 and stored.exif.orientation == orientation
    assert image_size(path, ignore_exif=True) == (17, 12)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_orientation_jpeg_matches_pillow_on_the_same_decoded_pixels(tmp_path, orientation):
    path = tmp_path / f"o{orientation}.jpg"
    PILImage.fromarray(asymmetric_rgb()).save(path, exif=pillow_exif(orientation), quality=100)
    stored = read_image(path, ignore_exif=True).pixels
    as_pillow = PILImage.fromarray(stored[..., ::-1].copy())
    as_pillow.getexif()[0x0112] = orientation
    viewer = np.asarray(ImageOps.exif_transpose(as_pillow))[..., ::-1]
    img = read_image(path)
    np.testing.assert_array_equal(img.pixels, viewer)
    assert img.orientation == orientation


def test_orientation_of_16_bit_and_float_tiff(tmp_path):
    for dtype in (np.uint16, np.float32):
        stored = random_pixels((9, 14), dtype)
        path = tmp_path / f"six_{np.dtype(dtype).name}.tif"
        PILImage.fromarray(stored).save(path, exif=pillow_exif(6))
        img = read_image(path)
        assert img.pixels.dtype == np.dtype(dtype)
        np.testing.assert_array_equal(img.pixels, np.rot90(stored, k=-1))  # quarter turn
        np.testing.assert_array_equal(read_image(path, ignore_exif=True).pixels, stored)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_orientation_matrix_agrees_with_apply_orientation(orientation):
    height, width = 5, 8
    stored = np.arange(height * width).reshape(height, width)
    shown = apply_orientation(stored, orientation)
    assert shown.flags.c_contiguous
    m = orientation_matrix(orientation, width, height)
    rows, cols = np.mgrid[0:height, 0:width]
    col_d, row_d, one = m @ np.stack([cols.ravel(), rows.ravel(), np.ones(cols.size)])
    np.testing.assert_array_equal(one, 1.0)
    np.testing.assert_array_equal(shown[row_d.astype(int), col_d.astype(int)], stored.ravel())


ORIENTATION_TABLE = {  # displayed (col, row) of stored (c, r), typed in from the EXIF table
    1: lambda c, r, w, h: (c, r), 2: lambda c, r, w, h: (w - 1 - c, r),
    3: lambda c, r, w, h: (w - 1 - c, h - 1 - r), 4: lambda c, r, w, h: (c, h - 1 - r),
    5: lambda c, r, w, h: (r, c), 6: lambda c, r, w, h: (h - 1 - r, c),
    7: lambda c, r, w, h: (h - 1 - r, w - 1 - c), 8: lambda c, r, w, h: (r, w - 1 - c),
}


@pytest.mark.parametrize("orientation", range(1, 9))
def test_orientation_matrix_is_the_exif_table(orientation):
    width, height, c, r = 7, 4, 2.0, 1.0
    m = orientation_matrix(orientation, width, height)
    expected = ORIENTATION_TABLE[orientation](c, r, width, height)
    np.testing.assert_array_equal(m @ [c, r, 1.0], [*expected, 1.0])


def test_orientation_six_is_a_quarter_turn_with_stored_row_zero_on_the_right():
    stored = np.array([[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(apply_orientation(stored, 6), [[4, 1], [5, 2], [6, 3]])
    np.testing.assert_array_equal(apply_orientation(stored, 8), [[3, 6], [2, 5], [1, 4]])
    with pytest.raises(InputError, match="orientation 1 to 8, got 9"):
        apply_orientation(stored, 9)


# --- reduced decoding ---------------------------------------------------------------------

BLOB_H, BLOB_W, BLOB_CX, BLOB_CY = 203, 301, 141.3, 87.6  # sizes that are no multiple of 8


REDUCED_MODES = {
    "grey.jpg": {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
                 8: cv2.IMREAD_REDUCED_GRAYSCALE_8},
    "colour.jpg": {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
                   8: cv2.IMREAD_REDUCED_COLOR_8},
}


def reduced_formula(c, s):
    return (np.asarray(c) + 0.5) / s - 0.5


@pytest.mark.parametrize("s", [2, 4, 8])
@pytest.mark.parametrize("kind", ["grey.jpg", "colour.jpg", "grey.png", "bgra.png"])
def test_reduced_decoding_follows_the_documented_geometry(tmp_path, kind, s):
    blob = gaussian_blob(BLOB_H, BLOB_W, BLOB_CX, BLOB_CY)
    grey = np.rint(30 + 200 * blob).astype(np.uint8)
    if kind == "colour.jpg":  # the feature only in red: goes through subsampled chroma
        pixels = np.dstack([np.full_like(grey, 30), np.full_like(grey, 30), grey])
    elif kind == "bgra.png":
        pixels = np.dstack([grey, grey, grey, np.full_like(grey, 255)])
    else:
        pixels = grey
    path = tmp_path / kind
    write_image(path, pixels, quality=100 if kind.endswith(".jpg") else None)

    img = read_image(path, reduce=s)
    assert img.scale == s
    assert img.full_size == (BLOB_W, BLOB_H)
    assert img.pixels.shape[:2] == (math.ceil(BLOB_H / s), math.ceil(BLOB_W / s))
    channel = img.pixels if img.pixels.ndim == 2 else img.pixels[..., 2]
    found = centroid(channel, 30)
    expected = reduced_formula([BLOB_CX, BLOB_CY], s)
    np.testing.assert_allclose(found, expected, atol=0.05)
    np.testing.assert_allclose((img.reduced_from_full @ [BLOB_CX, BLOB_CY, 1])[:2], expected)
    # the half-pixel slip this guards against is far outside the tolerance
    assert np.abs(found - np.array([BLOB_CX, BLOB_CY]) / s).min() > 0.2

    if kind.endswith(".jpg"):  # decoded reduced by libjpeg, not decoded in full
        np.testing.assert_array_equal(img.pixels, cv2.imread(str(path), REDUCED_MODES[kind][s]))


@pytest.mark.parametrize("orientation", [3, 6, 8])
@pytest.mark.parametrize("ext", [".jpg", ".tif"])
def test_reduced_from_full_holds_in_the_displayed_frame(tmp_path, orientation, ext):
    grey = np.rint(30 + 200 * gaussian_blob(BLOB_H, BLOB_W, BLOB_CX, BLOB_CY)).astype(np.uint8)
    path = tmp_path / f"o{orientation}{ext}"
    PILImage.fromarray(grey).save(path, exif=pillow_exif(orientation), quality=100)
    full = read_image(path)
    shown = centroid(full.pixels, 30)
    for s in (2, 4, 8):
        img = read_image(path, reduce=s)
        assert img.orientation == orientation and img.full_size == full.full_size
        expected = (img.reduced_from_full @ [*shown, 1])[:2]
        np.testing.assert_allclose(centroid(img.pixels, 30), expected, atol=0.05)
    np.testing.assert_array_equal(full.reduced_from_full, np.eye(3))


def test_reduced_sizes_round_up_and_tiny_images_keep_one_pixel(tmp_path):
    path = write_image(tmp_path / "tiny.png", random_pixels((5, 9, 3), np.uint16))
    assert read_image(path, reduce=2).pixels.shape == (3, 5, 3)
    assert read_image(path, reduce=8).pixels.shape == (1, 2, 3)
    assert read_image(path, reduce=8).pixels.dtype == np.uint16


def test_reducing_bgra_lets_no_colour_bleed_from_transparent_pixels(tmp_path):
    pixels = np.zeros((8, 8, 4), np.uint8)
    pixels[..., 1] = 255  # green under alpha 0
    pixels[:, 1::2] = (0, 0, 200, 255)  # opaque red in every other column
    path = write_image(tmp_path / "stripes.png", pixels)
    reduced = read_image(path, reduce=2).pixels
    np.testing.assert_array_equal(reduced[..., :3], np.broadcast_to([0, 0, 200], (4, 4, 3)))
    np.testing.assert_array_equal(reduced[..., 3], 128)


# --- EXIF values --------------------------------------------------------------------------


@pytest.mark.parametrize("byte_order", ["<", ">"])
def test_exif_from_hand_built_blocks_in_both_byte_orders(tmp_path, byte_order):
    path = jpeg_with_app1(tmp_path / "camera.jpg", camera_block(byte_order))
    exif = read_exif(path)
    for name, value in CAMERA_BLOCK_FIELDS.items():
        assert getattr(exif, name) == pytest.approx(value), name
    assert read_image(path).orientation == 6


def test_exif_written_by_pillow_in_jpeg_and_tiff(tmp_path):
    exif = pillow_exif(orientation=8, make="Canon", model="EOS 5D", focal=(24, 1), f35=24)
    PILImage.fromarray(asymmetric_rgb()).save(tmp_path / "pillow.jpg", exif=exif)
    found = read_exif(tmp_path / "pillow.jpg")
    assert (found.orientation, found.make, found.model) == (8, "Canon", "EOS 5D")
    assert (found.focal_length_mm, found.focal_length_35mm) == (24.0, 24.0)
    assert found.focal_plane_x_resolution is None
    # Pillow's TIFF writer keeps IFD0 tags only
    PILImage.fromarray(asymmetric_rgb()).save(tmp_path / "pillow.tif", exif=exif)
    found = read_exif(tmp_path / "pillow.tif")
    assert (found.orientation, found.make, found.model) == (8, "Canon", "EOS 5D")


def grey_tiff_file(path, byte_order, pixels, ifd0_extra, exif_ifd):
    """An uncompressed 8-bit grey TIFF file, IFD0 and Exif sub-IFD written by hand."""
    height, width = pixels.shape

    def build(strip_offset):
        ifd0 = [(256, 4, width), (257, 4, height), (258, 3, 8), (259, 3, 1), (262, 3, 1),
                (273, 4, strip_offset), (277, 3, 1), (278, 4, height),
                (279, 4, pixels.size), *ifd0_extra]
        return tiff_block(byte_order, ifd0, exif_ifd)

    header = build(0)
    path.write_bytes(build(len(header)) + pixels.tobytes())
    return path


@pytest.mark.parametrize("byte_order", ["<", ">"])
def test_exif_of_a_tiff_file_with_an_exif_sub_ifd(tmp_path, byte_order):
    pixels = random_pixels((6, 10), np.uint8)
    block_ifd0 = [(0x0112, 3, 6), (0x010F, 2, "Acme"), (0x0110, 2, "Rectifier 3000")]
    path = grey_tiff_file(tmp_path / "hand.tif", byte_order, pixels, block_ifd0,
                          [(0x920A, 5, (17, 4)), (0xA405, 3, 26), (0xA002, 4, 4000)])
    exif = read_exif(path)
    assert (exif.orientation, exif.make, exif.model) == (6, "Acme", "Rectifier 3000")
    assert (exif.focal_length_mm, exif.focal_length_35mm) == (4.25, 26.0)
    assert exif.pixel_x_dimension == 4000
    np.testing.assert_array_equal(read_image(path).pixels, np.rot90(pixels, k=-1))
    np.testing.assert_array_equal(read_image(path, ignore_exif=True).pixels, pixels)
    assert image_size(path) == (6, 10)


def test_exif_block_is_the_one_opencv_reports(tmp_path):
    block = camera_block(">")
    path = tmp_path / "meta.jpg"
    assert cv2.imwriteWithMetadata(str(path), np.zeros((8, 8), np.uint8),
                                   [cv2.IMAGE_METADATA_EXIF], [np.frombuffer(block, np.uint8)])
    _, kinds, blocks = cv2.imreadWithMetadata(str(path), cv2.IMREAD_UNCHANGED)
    assert list(kinds) == [cv2.IMAGE_METADATA_EXIF] and bytes(blocks[0].ravel()) == block
    assert read_exif(path) == read_exif(jpeg_with_app1(tmp_path / "b.jpg", block))
    assert read_exif(path).model == "Rectifier 3000"


def test_focal_length_in_pixels():
    exif = Exif(**CAMERA_BLOCK_FIELDS)
    f_px = 4.25 * 4000 / 6.17
    assert exif.focal_length_px(4000, 3000) == pytest.approx(f_px)
    assert exif.focal_length_px(1500, 2000) == pytest.approx(f_px / 2)  # rotated, reduced
    only_35mm = Exif(focal_length_35mm=26.0)
    assert only_35mm.focal_length_px(4000, 3000) == pytest.approx(26.0 / 43.2666 * 5000, 1e-5)
    inch = Exif(focal_length_mm=50.0, focal_plane_x_resolution=2540.0)
    assert inch.focal_length_px(100, 100) == pytest.approx(5000.0)  # unit 2 (inch) default
    assert Exif(focal_length_mm=50.0).focal_length_px(100, 100) is None
    assert Exif().focal_length_px(100, 100) is None


def test_exif_without_metadata_and_other_formats(tmp_path):
    write_image(tmp_path / "plain.png", np.zeros((3, 4), np.uint8))
    cv2.imwrite(str(tmp_path / "plain.bmp"), np.zeros((3, 4), np.uint8))
    assert read_exif(tmp_path / "plain.png") == Exif()
    assert read_exif(tmp_path / "plain.bmp") == Exif()
    assert read_image(tmp_path / "plain.bmp").pixels.shape == (3, 4)
    with pytest.raises(InputError, match=r"nothing\.jpg: no such image file"):
        read_exif(tmp_path / "nothing.jpg")


def test_every_truncation_of_an_exif_block_gives_a_usable_image(tmp_path):
    block = camera_block("<")
    pixels = random_pixels((8, 8), np.uint8)
    for n in range(len(block)):
        path = jpeg_with_app1(tmp_path / "cut.jpg", block[:n], pixels)
        exif = read_exif(path)
        assert isinstance(exif, Exif)
        img = read_image(path)
        assert img.pixels.shape == (8, 8) and img.orientation in (1, 6)
    assert read_exif(path).orientation == 6  # the last cut still holds IFD0


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_garbage_exif_never_raises(tmp_path, data):
    block = bytearray(camera_block(data.draw(st.sampled_from(["<", ">"]))))
    for _ in range(data.draw(st.integers(1, 12))):
        position = data.draw(st.integers(0, len(block) - 1))
        block[position] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        block = bytearray(data.draw(st.binary(max_size=64)))
    path = jpeg_with_app1(tmp_path / "garbage.jpg", bytes(block))
    exif = read_exif(path)
    assert exif.orientation is None or 1 <= exif.orientation <= 8
    assert read_image(path).pixels.shape == (8, 8)


def test_garbage_tiff_header_gives_empty_exif(tmp_path):
    path = tmp_path / "bad.tif"
    path.write_bytes(b"II*\0" + struct.pack("<I", 10**9) + b"\0" * 32)
    assert read_exif(path) == Exif()


# --- errors -------------------------------------------------------------------------------


def test_missing_and_undecodable_files(tmp_path):
    with pytest.raises(InputError, match=r"missing\.png: no such image file"):
        read_image(tmp_path / "missing.png")
    with pytest.raises(InputError, match="is a folder"):
        read_image(tmp_path)
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(InputError, match=r"cannot decode .*text\.png as an image"):
        read_image(tmp_path / "text.png")
    whole = cv2.imencode(".jpg", random_pixels((64, 64, 3), np.uint8))[1].tobytes()
    (tmp_path / "cut.jpg").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(InputError, match=r"cannot decode .*cut\.jpg as an image \(truncated"):
        read_image(tmp_path / "cut.jpg")
    with pytest.raises(InputError, match="truncated"):
        image_size(tmp_path / "cut.jpg")
    whole = cv2.imencode(".png", random_pixels((64, 64, 3), np.uint8))[1].tobytes()
    (tmp_path / "cut.png").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(InputError, match=r"cannot decode .*cut\.png as an image"):
        read_image(tmp_path / "cut.png")


def test_codecs_print_nothing_on_failure_or_on_warnings(tmp_path, capfd):
    whole = cv2.imencode(".tif", random_pixels((64, 64, 3), np.uint8))[1].tobytes()
    (tmp_path / "cut.tif").write_bytes(whole[: len(whole) // 2])
    write_image(tmp_path / "bgra.tif", random_pixels((4, 4, 4), np.uint8))
    capfd.readouterr()
    with pytest.raises(InputError, match=r"cannot decode .*cut\.tif"):
        read_image(tmp_path / "cut.tif")
    assert read_image(tmp_path / "bgra.tif").channels == 4  # libtiff warns here
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("dtype", [np.int8, np.int16, np.int32, np.float64])
def test_unsupported_pixel_types_are_refused_on_reading(tmp_path, dtype):
    path = tmp_path / "odd.tif"
    assert cv2.imwrite(str(path), np.ones((4, 4), dtype))
    assert cv2.imread(str(path), cv2.IMREAD_UNCHANGED).dtype == np.dtype(dtype)
    with pytest.raises(InputError, match=f"unsupported pixel type {np.dtype(dtype).name}: "
                                         "expected uint8, uint16 or float32"):
        read_image(path)


def test_reduce_must_be_a_power_of_two_up_to_eight(tmp_path):
    path = write_image(tmp_path / "a.png", np.zeros((4, 4), np.uint8))
    for bad in (0, 3, 16, 2.5, True):
        with pytest.raises(InputError, match="reduce must be one of 1, 2, 4, 8"):
            read_image(path, reduce=bad)


WRITE_ERRORS = [
    ("a.jpg", np.zeros((4, 4, 4), np.uint8), {}, "JPEG has no alpha channel"),
    ("a.jpg", np.zeros((4, 4), np.uint16), {}, r"JPEG holds 8-bit pixels only, got grey uint16"),
    ("a.jpeg", np.zeros((4, 4, 3), np.float32), {}, r"8-bit pixels only.*use \.tif"),
    ("a.png", np.zeros((4, 4), np.float32), {}, r"PNG holds no float pixels.*use \.tif"),
    ("a.bmp", np.zeros((4, 4), np.uint8), {}, r"cannot write \.bmp: expected one of \.png, "),
    ("a", np.zeros((4, 4), np.uint8), {}, "without extension"),
    ("a.tif", np.zeros((4, 4), bool), {}, "cannot write bool pixels"),
    ("a.tif", np.zeros((4, 4), np.float64), {}, "cannot write float64 pixels"),
    ("a.tif", np.zeros((4, 4, 2), np.uint8), {}, r"shape \(4, 4, 2\)"),
    ("a.tif", np.zeros((0, 4), np.uint8), {}, "empty image"),
    ("a.png", np.zeros((4, 4), np.uint8), {"quality": 90}, "quality applies to .jpg"),
    ("a.jpg", np.zeros((4, 4), np.uint8), {"quality": 101}, "quality must be an integer 1 to"),
    ("a.webp", np.zeros((4, 4), np.uint8), {}, "WebP stores no grey images"),
    ("wide.jpg", np.zeros((1, 70000), np.uint8), {},
     r"JPEG holds at most 65500 pixels on a side, got 70000 x 1 pixels: use \.png or \.tif"),
    ("a.gif", np.zeros((4, 4, 3), np.uint8), {}, r"cannot write \.gif: GIF holds at most 256"),
    ("a.tif", np.zeros((4, 4), np.uint8), {"quality": 90}, "quality applies to .jpg"),
    ("a.jpg", np.zeros((4, 4), np.uint8), {"quality": True}, "quality must be an integer"),
]


@pytest.mark.parametrize(("name", "pixels", "kwargs", "message"), WRITE_ERRORS)
def test_write_errors_leave_no_file(tmp_path, name, pixels, kwargs, message):
    with pytest.raises(OutputError, match=message):
        write_image(tmp_path / name, pixels, **kwargs)
    folder_is(tmp_path, [])


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    def interrupted(self, data):
        with open(self, "wb") as f:
            f.write(bytes(data)[:10])
        raise KeyboardInterrupt

    monkeypatch.setattr(pathlib.Path, "write_bytes", interrupted)
    with pytest.raises(KeyboardInterrupt):  # a name written by rectify itself
        write_image(tmp_path / os.fsdecode(b"\xffa.png"), np.zeros((4, 4), np.uint8))
    folder_is(tmp_path, [])


def test_interrupted_encoding_leaves_no_file_and_restores_descriptor_2(tmp_path, monkeypatch):
    before = os.fstat(2)

    def interrupted(target, pixels, params):
        assert os.fstat(2).st_ino != before.st_ino  # codec output is being captured
        raise KeyboardInterrupt

    monkeypatch.setattr(cv2, "imwrite", interrupted)  # UTF-8 paths: OpenCV writes
    monkeypatch.setattr(cv2, "imencode", interrupted)  # other paths: encoded in memory
    for name in ("a.png", os.fsdecode(b"\xffa.png")):
        with pytest.raises(KeyboardInterrupt):
            write_image(tmp_path / name, np.zeros((4, 4), np.uint8))
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)
    folder_is(tmp_path, [])


def test_a_failing_file_write_is_an_output_error(tmp_path, monkeypatch):
    def full(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pathlib.Path, "write_bytes", full)
    # a name that is not UTF-8 is encoded in memory and written by rectify
    name = os.fsdecode(b"\xffa.tif")
    with pytest.raises(OutputError, match=r"a\.tif: cannot write: No space left on device$"):
        write_image(tmp_path / name, np.zeros((4, 4), np.uint8))
    folder_is(tmp_path, [])
    # a UTF-8 name is written by OpenCV; when it fails (without saying why) the image is
    # encoded in memory and written by rectify, which reports the system's reason
    monkeypatch.setattr(cv2, "imwrite", lambda *args: False)
    with pytest.raises(OutputError, match=r"b\.tif: cannot write: No space left on device$"):
        write_image(tmp_path / "b.tif", np.zeros((4, 4), np.uint8))
    folder_is(tmp_path, [])
    monkeypatch.undo()
    monkeypatch.setattr(cv2, "imwrite", lambda *args: False)
    write_image(tmp_path / "c.tif", np.full((4, 4), 7, np.uint8))
    assert np.all(cv2.imread(str(tmp_path / "c.tif"), cv2.IMREAD_UNCHANGED) == 7)
    folder_is(tmp_path, ["c.tif"])


def test_writable_extensions():
    assert set(writable_extensions()) >= {".png", ".jpg", ".jpeg", ".tif", ".tiff"}
    assert (".webp" in writable_extensions()) == cv2.haveImageWriter("x.webp")


# --- format checks without pixels ---------------------------------------------------------

FORMAT_REFUSALS = [
    ("a", {}, r"cannot write a file without extension: expected one of \.png, \.jpg, "),
    ("a.bmp", {}, r"cannot write \.bmp: expected one of \.png, \.jpg, \.jpeg, \.tif, \.tiff"),
    ("a.GIF", {}, r"cannot write \.gif: GIF holds at most 256 colours.*use \.png"),
    ("a.png", {"quality": 80},
     r"quality applies to \.jpg, \.jpeg, \.webp and JPEG-compressed \.tif only, not \.png"),
    ("a.tiff", {"quality": 80}, r"quality applies to .* not \.tiff"),
    ("a.jpg", {"quality": 0}, "quality must be an integer 1 to 100, got 0"),
    ("a.webp", {"quality": 2.5}, "quality must be an integer 1 to 100, got 2.5"),
    ("a.webp", {"channels": 1}, "WebP stores no grey images, got grey: use .png"),
    ("a.webp", {"dtype": np.uint16}, "WebP holds 8-bit pixels only, got uint16"),
    ("a.jpg", {"channels": 4}, r"JPEG has no alpha channel, got BGRA: use \.png or \.tif"),
    ("a.JPEG", {"dtype": "uint16", "channels": 3},
     r"JPEG holds 8-bit pixels only, got BGR uint16: use \.png or \.tif"),
    ("a.jpg", {"dtype": np.float32}, r"JPEG holds 8-bit pixels only, got float32: use \.tif$"),
    ("a.png", {"dtype": np.float32, "channels": 4}, r"PNG holds no float pixels, got BGRA "
                                                     r"float32: use \.tif"),
    ("a.tif", {"dtype": np.float64}, "cannot write float64 pixels: expected uint8, uint16 or"),
    ("a.tif", {"dtype": "no such type"}, "cannot write pixels of type 'no such type'"),
    ("a.tif", {"channels": 2}, r"cannot write 2-channel pixels: expected 1 \(grey\), 3"),
    ("a.png", {"shape": (0, 10)}, r"cannot write an empty image of shape \(0, 10\)"),
    ("a.jpg", {"shape": (10, 70000)}, r"JPEG holds at most 65500 pixels on a side, got 70000 x "
                                      r"10 pixels: use \.png or \.tif"),
    ("a.jpeg", {"shape": (65501, 1)}, "JPEG holds at most 65500 pixels on a side"),
    ("a.webp", {"shape": (16384, 100)}, r"WebP holds at most 16383 pixels on a side, got 100 x "
                                        "16384"),
    ("a.png", {"shape": (1, 1_000_001)}, r"PNG holds at most 1000000 pixels .*: use \.tif$"),
    ("a.jpg", {"shape": (1, 2_000_000)}, r"JPEG holds at most 65500 .*: use \.tif$"),
    ("a.tif", {"shape": (32768, 32768), "dtype": np.float32},
     r"float32 TIFF holds less than 4 GiB of pixels .* got 32768 x 32768 float32 pixels, 4\.0 "),
    ("a.tif", {"shape": (16384, 16384), "dtype": np.float32, "channels": 4},
     r"got 16384 x 16384 BGRA float32 pixels, 4\.0 GiB"),
]


@pytest.mark.parametrize(("name", "given", "message"), FORMAT_REFUSALS)
def test_check_writable_format_refuses_without_pixels(tmp_path, name, given, message):
    with pytest.raises(OutputError, match=message):
        check_writable_format(tmp_path / name, **given)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("name", "given"),
    [
        ("a.jpg", {}),
        ("a.JPG", {"shape": (65500, 65500), "dtype": np.uint8, "channels": 3, "quality": 1}),
        ("a.jpeg", {"channels": 1, "quality": np.int64(100)}),
        ("a.webp", {"shape": (16383, 16383), "channels": 4, "quality": 50}),
        ("a.png", {"shape": (1_000_000, 1_000_000), "dtype": np.uint16, "channels": 4}),
        ("a.tif", {"shape": (32767, 32768), "dtype": np.float32, "channels": 1}),
        ("a.tiff", {"shape": (100_000, 100_000), "dtype": np.uint16, "channels": 4}),
        ("a.png", {"dtype": "uint8"}),
    ],
)
def test_check_writable_format_accepts_what_the_format_holds(tmp_path, name, given):
    assert check_writable_format(tmp_path / name, **given) == tmp_path / name


def test_check_writable_format_refuses_malformed_arguments():
    with pytest.raises(InputError, match=r"shape: expected \(height, width\), got \(1, 2, 3\)"):
        check_writable_format("a.png", shape=(1, 2, 3))
    with pytest.raises(InputError, match="shape: expected an integer, got 2.5"):
        check_writable_format("a.png", shape=(2.5, 3))
    with pytest.raises(InputError, match=r"shape: expected \(height, width\) >= 0"):
        check_writable_format("a.png", shape=(-1, 3))
    with pytest.raises(InputError, match="channels: expected an integer, got '3'"):
        check_writable_format("a.png", channels="3")


SIDE_LIMITS = [(".jpg", 65500, ()), (".png", 1_000_000, ()), (".webp", 16383, (3,))]


@pytest.mark.parametrize(("ext", "limit", "extra"), SIDE_LIMITS)
def test_side_limits_are_those_of_the_encoders(tmp_path, ext, limit, extra):
    at_limit = np.zeros((1, limit, *extra), np.uint8)
    beyond = np.zeros((1, limit + 1, *extra), np.uint8)
    assert cv2.imencode(ext, at_limit)[0]
    try:
        encoded = cv2.imencode(ext, beyond)[0]
    except cv2.error:
        encoded = False
    assert not encoded
    path = write_image(tmp_path / f"at_limit{ext}", at_limit)
    assert image_size(path) == (limit, 1)
    assert check_writable_format(f"tall{ext}", shape=(limit, 1)).name == f"tall{ext}"
    with pytest.raises(OutputError, match=f"at most {limit} pixels on a side"):
        check_writable_format(f"tall{ext}", shape=(limit + 1, 1))


def test_write_image_refuses_by_check_writable_format_before_encoding(tmp_path, monkeypatch):
    calls = []
    check = check_writable_format

    def spy(path, **given):
        calls.append(given)
        return check(path, **given)

    def no_encoding(*args):
        raise AssertionError("encoded an image the format cannot hold")

    monkeypatch.setattr(codecs, "check_writable_format", spy)
    write_image(tmp_path / "a.jpg", np.zeros((3, 5, 3), np.uint8), quality=70)
    assert calls == [{"shape": (3, 5), "dtype": np.dtype(np.uint8), "channels": 3,
                      "quality": 70}]
    monkeypatch.setattr(cv2, "imencode", no_encoding)
    with pytest.raises(OutputError, match="JPEG holds at most 65500 pixels on a side"):
        write_image(tmp_path / "wide.jpg", np.zeros((1, 65501), np.uint8))
    with pytest.raises(OutputError, match="exists already"):
        write_image(tmp_path / "a.jpg", np.zeros((3, 5, 3), np.uint8))
    folder_is(tmp_path, ["a.jpg"])


def test_full_scale():
    assert full_scale(np.uint8) == 255.0
    assert full_scale(np.dtype(np.uint16)) == 65535.0
    assert full_scale("float32") == 1.0
    for dtype in (np.int16, np.float64, bool):
        with pytest.raises(InputError, match=f"expected a pixel type uint8, uint16 or float32, "
                                             f"got {np.dtype(dtype)}"):
            full_scale(dtype)
    with pytest.raises(InputError, match="got 'pixels'"):
        full_scale("pixels")
    opaque = np.full((1, 1, 4), 65535, np.uint16)
    assert premultiply(opaque)[0, 0, 0] == full_scale(np.uint16)


# --- file names and codec output ----------------------------------------------------------

NON_UTF8_SCRIPT = textwrap.dedent("""
    import json, os, sys
    from pathlib import Path
    import numpy as np
    from rectify.image.codecs import image_size, read_image, write_image

    folder = Path(sys.argv[1])
    name = "caf" + os.fsdecode(b"\\xff")
    grey = (np.arange(24 * 40, dtype=np.uint16).reshape(24, 40) % 251).astype(np.uint8)
    png = write_image(folder / (name + ".png"), grey)
    jpg = write_image(folder / (name + ".jpg"), np.dstack([grey] * 3), quality=100)
    full = read_image(png)
    reduced = read_image(jpg, reduce=2)
    print(json.dumps({
        "png_equal": bool((full.pixels == grey).all()),
        "jpg_reduced_shape": list(reduced.pixels.shape),
        "jpg_size": list(image_size(jpg)),
    }))
""")


def test_reading_an_image_imports_no_pillow_scipy_or_scikit_image(tmp_path):
    # the warp path's start-up: EXIF is read by rectify's own parser (benchmarks/bench_exif.py)
    path = write_image(tmp_path / "a.jpg", np.zeros((8, 8, 3), np.uint8))
    code = ("import sys; from rectify.image.codecs import read_image; read_image(sys.argv[1]);"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'PIL', 'scipy', 'skimage'}))")
    p = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                       timeout=120)
    assert (p.returncode, p.stdout.strip()) == (0, "[]"), p.stderr


def test_a_warp_imports_nothing_it_does_not_need(tmp_path):
    """The whole ``rectify warp`` of a map with a world file (.aux.xml too): no Pillow,
    SciPy or scikit-image (+200 and +380 ms a start), and not urllib's network stack
    (ssl, email: +70 ms, pulled in by xml.sax.saxutils)."""
    root = pathlib.Path(__file__).parents[1]
    heavy = {"PIL", "scipy", "skimage", "ssl", "email", "urllib.request", "http.client"}
    code = ("import atexit, sys; from rectify.cli import main\n"
            f"atexit.register(lambda: print(sorted({heavy!r} & set(sys.modules))))\n"
            "main(sys.argv[1:])")
    args = ["warp", root / "samples/map_scan.jpg", root / "samples/map.points", "-o",
            tmp_path / "map.png", "--extent", "499650,5399650,503350,5402350",
            "--resolution", "25", "--world-file"]
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, timeout=120)
    assert (p.returncode, p.stdout.strip()) == (0, "[]"), (p.stdout, p.stderr)
    assert (tmp_path / "map.png.aux.xml").is_file()


def test_names_that_are_not_utf8_are_read_and_written(tmp_path):
    # in a child process: OpenCV crashes the process when it is handed such a name
    p = subprocess.run([sys.executable, "-c", NON_UTF8_SCRIPT, str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, (p.returncode, p.stderr)
    assert p.stderr == ""
    assert json.loads(p.stdout) == {"png_equal": True, "jpg_reduced_shape": [12, 20, 3],
                                    "jpg_size": [40, 24]}
    stem = os.fsencode(tmp_path) + b"/caf\xff"
    assert sorted(os.listdir(os.fsencode(tmp_path))) == [b"caf\xff.jpg", b"caf\xff.png"]
    assert os.path.getsize(stem + b".png") > 0


def corrupt_jpeg(path):
    noise = rng(7).integers(0, 256, (200, 300, 3), dtype=np.uint8)
    data = bytearray(cv2.imencode(".jpg", noise)[1].tobytes())
    data[len(data) // 2 : len(data) // 2 + 50] = b"\x00" * 50
    path.write_bytes(bytes(data))
    return path


def test_corrupt_jpeg_data_is_refused_also_inside_another_capture(tmp_path, capfd):
    bad = corrupt_jpeg(tmp_path / "bad.jpg")
    capfd.readouterr()
    with pytest.raises(InputError, match=r"cannot decode .*bad\.jpg as an image \(Corrupt JPEG"):
        read_image(bad)
    with quiet_opencv():  # as while another thread decodes
        with pytest.raises(InputError, match=r"bad\.jpg as an image \(Corrupt JPEG data"):
            read_image(bad, reduce=2)
    assert capfd.readouterr() == ("", "")


def test_codec_capture_works_without_os_pread(tmp_path, monkeypatch, capfd):
    # Windows has no os.pread: every read whose codec printed anything failed there
    bad = corrupt_jpeg(tmp_path / "bad.jpg")
    monkeypatch.delattr(os, "pread")
    capfd.readouterr()
    with pytest.raises(InputError, match=r"bad\.jpg as an image \(Corrupt JPEG data"):
        read_image(bad)
    with quiet_opencv():  # the nested capture reads the shared file from where it began
        with pytest.raises(InputError, match=r"bad\.jpg as an image \(Corrupt JPEG data"):
            read_image(bad, reduce=2)
        os.write(2, b"a line from elsewhere\n")
    assert capfd.readouterr() == ("", "a line from elsewhere\n")


def test_opencv_never_opens_an_input_and_writes_through_a_utf8_name(tmp_path, monkeypatch):
    path = write_image(tmp_path / "a.png", np.zeros((4, 5), np.uint8))
    for name in ("imread", "imreadmulti", "imreadWithMetadata", "imcount"):
        monkeypatch.setattr(cv2, name, lambda *a, **k: pytest.fail("OpenCV opened the input"))
    assert read_image(path).pixels.shape == (4, 5) and image_size(path) == (5, 4)
    written = []
    imwrite = cv2.imwrite
    monkeypatch.setattr(cv2, "imwrite", lambda name, *a: written.append(name) or imwrite(name, *a))
    write_image(tmp_path / "b.png", np.zeros((4, 5), np.uint8))
    assert len(written) == 1 and ".rectify-tmp.b." in written[0]


def test_other_output_on_descriptor_2_during_a_codec_call_is_passed_on(tmp_path, monkeypatch,
                                                                       capfd):
    path = write_image(tmp_path / "a.png", np.zeros((4, 4), np.uint8))
    decode = cv2.imdecode

    def noisy(data, flags):
        os.write(2, b"libpng warning: iCCP: known incorrect sRGB profile\n")
        os.write(2, b"a line from elsewhere\n\n")
        return decode(data, flags)

    monkeypatch.setattr(cv2, "imdecode", noisy)
    capfd.readouterr()
    assert read_image(path).pixels.shape == (4, 4)
    assert capfd.readouterr() == ("", "a line from elsewhere\n\n")


def test_descriptor_2_is_the_real_one_outside_the_codec_calls(tmp_path, monkeypatch):
    real = os.fstat(2)
    seen = []
    write_bytes = pathlib.Path.write_bytes
    fromfile = np.fromfile

    def watched_write(self, data):
        seen.append(("write", os.fstat(2).st_ino))
        return write_bytes(self, data)

    def watched_read(path, dtype):
        seen.append(("read", os.fstat(2).st_ino))
        return fromfile(path, dtype)

    monkeypatch.setattr(pathlib.Path, "write_bytes", watched_write)
    monkeypatch.setattr(np, "fromfile", watched_read)
    path = write_image(tmp_path / os.fsdecode(b"\xffa.jpg"), np.zeros((8, 8), np.uint8))
    read_image(path)
    assert seen == [("write", real.st_ino), ("read", real.st_ino)]


# --- premultiplied alpha ------------------------------------------------------------------


def test_premultiply_round_trip_is_exact_for_every_uint8_pair():
    colour, alpha = np.meshgrid(np.arange(256), np.arange(256), indexing="ij")
    bgra = np.stack([colour, 255 - colour, colour // 2, alpha], axis=-1).astype(np.uint8)
    pre = premultiply(bgra)
    assert pre.dtype == np.float32
    np.testing.assert_allclose(pre[..., :3], bgra[..., :3] * (alpha[..., None] / 255.0),
                               rtol=1e-6, atol=1e-4)
    np.testing.assert_array_equal(pre[..., 3], alpha)
    back = unpremultiply(pre, dtype=np.uint8)
    visible = alpha > 0
    np.testing.assert_array_equal(back[visible], bgra[visible])
    np.testing.assert_array_equal(back[~visible], 0)


def test_premultiply_round_trip_uint16_and_float32():
    bgra16 = random_pixels((64, 64, 4), np.uint16, 1)
    bgra16[:4, :, 3] = 0
    bgra16[4:8, :, 3] = 1
    back = unpremultiply(premultiply(bgra16), dtype=np.uint16)
    np.testing.assert_array_equal(back[4:], bgra16[4:])
    np.testing.assert_array_equal(back[:4], 0)

    bgraf = random_pixels((64, 64, 4), np.float32, 2)
    bgraf[:4, :, 3] = 0.0
    back = unpremultiply(premultiply(bgraf), dtype=np.float32)
    assert back.dtype == np.float32
    np.testing.assert_allclose(back[4:], bgraf[4:], rtol=2e-7)
    np.testing.assert_array_equal(back[:4], 0.0)


def test_unpremultiply_clips_interpolation_overshoot():
    pre = np.array([[[300.0, 10.0, -5.0, 270.0], [40.0, 40.0, 40.0, -3.0]]], np.float32)
    np.testing.assert_array_equal(unpremultiply(pre, dtype=np.uint8),
                                  [[[255, 10, 0, 255], [0, 0, 0, 0]]])


def test_premultiply_refuses_non_bgra():
    with pytest.raises(InputError, match=r"expected BGRA pixels of shape \(H, W, 4\), got"):
        premultiply(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="expected uint8, uint16 or float32 pixels, got int32"):
        premultiply(np.zeros((4, 4, 4), np.int32))
    with pytest.raises(InputError, match="expected dtype uint8, uint16 or float32, got int8"):
        unpremultiply(np.zeros((4, 4, 4), np.float32), dtype=np.int8)


def test_read_image_refuses_more_pixels_than_the_limit_before_decoding(tmp_path, monkeypatch,
                                                                       huge_png):
    """The header's size is checked before decoding; a JPEG counts as its decoder reduces
    it, which saves the memory; other formats are reduced after a full decode."""
    path = tmp_path / "a.jpg"
    cv2.imwrite(str(path), np.zeros((400, 600, 3), np.uint8))
    assert read_image(path, reduce=2, max_pixels=300 * 200).pixels.shape == (200, 300, 3)
    with pytest.raises(InputError, match=r"a\.jpg: the image is 600 x 400 pixels by its header "
                                         r"decoded at 1/2 \(0\.06 MP decoded\), more than the "
                                         r"limit of 0\.06 MP on pixels decoded"):
        read_image(path, reduce=2, max_pixels=300 * 200 - 1)
    png = tmp_path / "a.png"
    cv2.imwrite(str(png), np.zeros((400, 600), np.uint16))
    with pytest.raises(InputError, match=r"600 x 400 pixels by its header \(0\.24 MP\)"):
        read_image(png, reduce=8, max_pixels=240_000 - 1)
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoded"))
    with pytest.raises(InputError, match=r"30000 x 30000 pixels by its header \(900 MP\), more "
                                         r"than the limit of 500 MP"):
        read_image(huge_png)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.jpg", "a.png"]


def test_a_header_declaring_no_pixels_cannot_be_decoded(tmp_path):
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    path = tmp_path / "empty.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 0, 0, 8, 0,
                                                                        0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))
    with pytest.raises(InputError, match=r"empty\.png as an image \(its header declares 0 x 0 "
                                         r"pixels\)"):
        image_size(path)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_premultiplied_alpha_matches_the_numpy_formula(dtype):
    """OpenCV's passes give the values of the formula written with numpy: colour · α/m,
    and back colour · m/α where α > 0 (0 elsewhere), alpha clipped to 0…m."""
    rng = np.random.default_rng(7)
    m = full_scale(dtype)
    bgra = (rng.random((37, 53, 4)) * m).astype(dtype)
    bgra[::5, ::3, 3] = 0
    ref = bgra.astype(np.float32)
    ref[..., :3] *= ref[..., 3:4] * np.float32(1.0 / m)
    pre = premultiply(bgra)
    np.testing.assert_allclose(pre, ref, rtol=2e-7, atol=0)
    over = pre * np.float32(1.02)  # interpolation overshoot
    alpha = np.clip(over[..., 3:4], 0.0, m)
    colour = np.divide(over[..., :3] * np.float32(m), alpha, out=np.zeros_like(over[..., :3]),
                       where=alpha > 0)
    want = np.concatenate([colour, alpha], axis=2)
    if np.dtype(dtype).kind == "u":
        want = np.clip(np.rint(want), 0, m)
    got = unpremultiply(over, dtype=dtype)
    assert got.dtype == dtype
    np.testing.assert_allclose(got.astype(np.float64), want.astype(dtype).astype(np.float64),
                               rtol=1e-6, atol=1 if np.dtype(dtype).kind == "u" else 0)
    assert unpremultiply(over, dtype=dtype, overwrite=False) is not over
