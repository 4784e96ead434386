"""Lens profiles from lensfun: EXIF lens tags, the lookup, and the conversion to OpenCV's
model checked against lensfun's own modifier (lensfunpy) on the real database."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image as PILImage
from PIL import TiffImagePlugin
from test_image import jpeg_with_app1, tiff_block

from rectify.camera import DIAGONAL_35MM
from rectify.errors import InputError
from rectify.image.exif import Exif, read_exif
from rectify.profiles import _real_focal, brown_from_lensfun, lens_from_exif, profile_from_exif

CANON = dict(make="Canon", model="Canon EOS 5D Mark II", lens_model="EF24-105mm f/4L IS USM")


@pytest.fixture(scope="module")
def lensfunpy():
    import lensfunpy  # the test extra installs it: never skipped

    return lensfunpy


def jpeg_with_exif(path, width, height, make, model, lens_model=None, focal=None):
    """A grey JPEG whose EXIF Pillow writes (little-endian): Make, Model, and in the Exif
    sub-IFD LensModel and FocalLength (a rational, in tenths of a millimetre)."""
    exif = PILImage.Exif()
    exif[0x010F], exif[0x0110] = make, model
    sub = exif.get_ifd(0x8769)
    if lens_model is not None:
        sub[0xA434] = lens_model
    if focal is not None:
        sub[0x920A] = TiffImagePlugin.IFDRational(round(focal * 10), 10)
    PILImage.new("L", (width, height), 128).save(path, exif=exif)
    return path


def lensfun_distorted(lensfunpy, exif, width, height, focal, points):
    """Where lensfun's modifier (undistorted → distorted, no rescaling) takes ``points``,
    one point per call: its whole-grid call runs SSE code whose approximate square roots
    are off by up to 0.1 px, its one-point call the plain model in float32."""
    db = lensfunpy.Database(load_common=False)
    camera = db.find_cameras(exif.make, exif.model)[0]
    lens = db.find_lenses(camera, exif.lens_make, exif.lens_model)[0]
    mod = lensfunpy.Modifier(lens, camera.crop_factor, width, height)
    mod.initialize(focal, 8.0, 1000.0, scale=1.0, flags=lensfunpy.ModifyFlags.DISTORTION)
    return np.array([mod.apply_geometry_distortion(u, v, 1, 1)[0, 0] for u, v in points])


# (EXIF, stored size, focal mm, crop factor of the body): ptlens between two calibrations
# (28, 35 mm) on full frame, in landscape and portrait (x/y swapped); a 4:3 Micro Four
# Thirds ptlens profile; a poly3 profile calibrated at crop 1.534 used on a crop-2 body.
CASES = {
    "ptlens-landscape": (CANON, (900, 600), 30.0, 1.0),
    "ptlens-portrait": (CANON, (600, 900), 30.0, 1.0),
    "ptlens-4:3": (dict(make="Panasonic", model="DMC-GH4",
                        lens_model="Lumix G 14mm f/2.5 Asph."), (800, 600), 14.0, 2.0),
    "poly3-other-crop": (dict(make="Panasonic", model="DMC-GH4",
                              lens_model="Samyang 16mm f/2.0 ED AS UMC CS"), (800, 600),
                         16.0, 2.0),
    # k1, k2, k3 alone leave more than 0.1 px: the rational k4, k5, k6 are used
    "ptlens-rational": (dict(CANON, lens_model="EF16-35mm f/2.8L II USM"), (900, 600), 16.0,
                        1.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_profile_matches_lensfuns_modifier(tmp_path, lensfunpy, case):
    fields, (width, height), focal, crop = CASES[case]
    path = jpeg_with_exif(tmp_path / "photo.jpg", width, height, focal=focal, **fields)
    exif = read_exif(path)
    profile = profile_from_exif(exif, width, height, name=str(path))
    lens = profile.lens
    assert (lens.width, lens.height, profile.focal_mm, profile.crop_factor) == (
        width, height, pytest.approx(focal), pytest.approx(crop))
    assert profile.max_error_px <= 0.5
    # lensfun's undistorted image: centred, a pinhole of the nominal focal length; ours is
    # that scaled by fx / f_L about the centre (the scale of P(0) absorbed in fx)
    f_lensfun = focal * math.hypot(width, height) * crop / DIAGONAL_35MM
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    assert (lens.cx, lens.cy) == pytest.approx(tuple(centre), abs=1e-9)
    rng = np.random.default_rng(14)
    ideal_lensfun = rng.uniform((0, 0), (width - 1, height - 1), (300, 2))
    ideal_lensfun[:4] = [(0, 0), (width - 1, 0), (0, height - 1), (width - 1, height - 1)]
    ideal = centre + (ideal_lensfun - centre) * lens.fx / f_lensfun
    expected = lensfun_distorted(lensfunpy, exif, width, height, focal, ideal_lensfun)
    error = np.hypot(*(lens.distort(ideal) - expected).T)
    tolerance = profile.max_error_px + 2e-3  # lensfun computes in float32
    assert error.max() <= tolerance
    # the distortion is large against the tolerance, and the wrong direction fails
    assert np.hypot(*(expected - ideal).T).max() > 1.0
    assert np.hypot(*(lens.undistort(ideal) - expected).T).max() > 50 * tolerance
    assert lens_from_exif(exif, width, height, name=str(path)) == lens
    assert (lens.k4 != 0) == ("k4=" in profile.describe()) == (case == "ptlens-rational")


def test_real_focal_length_of_the_profile_sets_the_focal_length(lensfunpy):
    # Sigma 18-200mm f/3.5-6.3 DC: <real-focal-length focal="26" real-focal="25.28"/>;
    # fx is lensfun's real (paraxial) focal length, up to the fit's freedom in scale
    exif = Exif(make="Canon", model="Canon EOS 7D", lens_model="Sigma 18-200mm f/3.5-6.3 DC",
                focal_length_mm=26.0)
    profile = profile_from_exif(exif, 900, 600, name="sigma.jpg")
    mm_to_px = math.hypot(900, 600) * profile.crop_factor / DIAGONAL_35MM
    assert profile.lens.fx / mm_to_px == pytest.approx(25.28, rel=5e-3)
    assert profile.lens.fx / mm_to_px != pytest.approx(26.0, rel=5e-3)
    assert "Sigma 18-200mm f/3.5-6.3 DC at 26 mm on Canon EOS 7D (ptlens" in profile.describe()


def test_every_lens_of_the_database_has_its_aspect_ratio_read(lensfunpy):
    from rectify.profiles import _database, _lens_key

    db, extras = _database()
    assert len(db.lenses) > 1000
    assert [lens.model for lens in db.lenses if _lens_key(lens) not in extras] == []
    ratios = {aspect for aspect, _ in extras.values()}
    assert {1.5, 4 / 3, 16 / 9, 1.0} <= ratios


def test_real_focal_interpolation_is_lensfuns_hermite_spline():
    points = ((10.0, 9.0), (20.0, 19.5), (30.0, 29.0), (40.0, 40.5))
    assert _real_focal((), 20.0) is None
    assert _real_focal(points, 20.0) == 19.5
    assert (_real_focal(points, 5.0), _real_focal(points, 45.0)) == (9.0, 40.5)
    # t = 0.5 between 20 and 30, tangents (29 − 9) / 2 and (40.5 − 19.5) / 2:
    # (y2 + y3) / 2 + (m2 − m3) / 8
    assert _real_focal(points, 25.0) == pytest.approx((19.5 + 29.0) / 2 + (10.0 - 10.5) / 8)
    linear = tuple((f, 0.9 * f + 1.0) for f in (10.0, 20.0, 30.0, 40.0))
    assert _real_focal(linear, 27.0) == pytest.approx(0.9 * 27.0 + 1.0)


def test_poly3_converts_exactly_in_closed_form():
    # ρd = ρ (1 − k + k ρ²), ρ = f_L t / s: fx = f_L (1 − k), k1 = k (f_L / s)² / (1 − k)
    k, f_l, s = -0.02, 1500.0, 400.0
    lens, error = brown_from_lensfun("poly3", (k,), width=1200, height=800,
                                     centre=(599.5, 399.5), focal_px=f_l, norm_px=s)
    assert error < 1e-9
    assert lens.fx == pytest.approx(f_l * (1 - k), rel=1e-12)
    assert lens.k1 == pytest.approx(k * (f_l / s) ** 2 / (1 - k), rel=1e-9)
    assert abs(lens.k2) < 1e-9 and abs(lens.k3) < 1e-9 and lens.k4 == 0.0


def test_ptlens_fit_is_refused_when_it_folds_back_inside_the_image():
    with pytest.raises(InputError, match="folds back"):
        brown_from_lensfun("ptlens", (0.0, -0.4, 0.0), width=1200, height=800,
                           centre=(599.5, 399.5), focal_px=1000.0, norm_px=400.0)


def test_conversion_error_above_the_limit_is_refused(lensfunpy):
    exif = Exif(focal_length_mm=24.0, **CANON)
    with pytest.raises(InputError, match=r"photo\.jpg: .*24 mm \(ptlens\).* px at 900×600"):
        profile_from_exif(exif, 900, 600, name="photo.jpg", max_error_px=1e-6)


@pytest.mark.parametrize(("fields", "words"), [
    (dict(make="Canon", model="Canon EOS 5D Mark II", lens_model="Zork 13mm f/9"),
     ["'Canon'", "'Canon EOS 5D Mark II'", "'Zork 13mm f/9'", "no lensfun lens profile"]),
    (dict(make="Acme", model="Rectifier 3000", lens_model="Zork 13mm f/9"),
     ["'Acme'", "'Rectifier 3000'", "'Zork 13mm f/9'", "no lensfun camera profile"]),
])
def test_no_matching_profile_names_make_model_and_lens(lensfunpy, fields, words):
    with pytest.raises(InputError) as info:
        lens_from_exif(Exif(focal_length_mm=13.0, **fields), 900, 600, name="shot.jpg")
    message = str(info.value)
    assert message.startswith("shot.jpg: ")
    for word in words:
        assert word in message


def test_ambiguous_fisheye_and_fixed_lenses(lensfunpy):
    gh4 = dict(make="Panasonic", model="DMC-GH4", focal_length_mm=14.0)
    with pytest.raises(InputError, match=r"'LUMIX G 14/F2\.5' .*matches several lensfun lens "
                       r"profiles equally well: 'Lumix G 14mm f/2\.5 Asph\.', 'Lumix G 14mm"):
        lens_from_exif(Exif(lens_model="LUMIX G 14/F2.5", **gh4), 800, 600, name="p.jpg")
    fisheye = Exif(**dict(gh4, lens_model="Samyang 8mm f/3.5 Fish-Eye CS", focal_length_mm=8.0))
    with pytest.raises(InputError, match="FISHEYE.* lens, expected a rectilinear lens"):
        lens_from_exif(fisheye, 800, 600, name="p.jpg")
    with pytest.raises(InputError, match=r"names no lens \(LensModel\) and lensfun has \d+ "):
        lens_from_exif(Exif(**gh4), 800, 600, name="p.jpg")
    # a compact camera's built-in lens needs no LensModel
    compact = Exif(make="Canon", model="Canon PowerShot G12", focal_length_mm=6.1)
    profile = profile_from_exif(compact, 800, 600, name="g12.jpg")
    assert profile.lens_name.startswith("Canon PowerShot G12") and profile.model == "poly5"


def test_missing_exif_values_are_named(lensfunpy):
    with pytest.raises(InputError, match=r"shot\.jpg: EXIF has no focal length"):
        lens_from_exif(Exif(**CANON), 900, 600, name="shot.jpg")
    with pytest.raises(InputError, match=r"shot\.jpg: EXIF has no camera Make and Model"):
        lens_from_exif(Exif(focal_length_mm=24.0), 900, 600, name="shot.jpg")
    with pytest.raises(InputError, match=r"outside the range 24–105 mm"):
        lens_from_exif(Exif(focal_length_mm=200.0, **CANON), 900, 600, name="shot.jpg")


def test_35mm_equivalent_focal_length_stands_in_for_a_missing_one(lensfunpy):
    with_mm = profile_from_exif(Exif(focal_length_mm=50.0, **CANON), 900, 600, name="a")
    with_35 = profile_from_exif(Exif(focal_length_35mm=50.0, **CANON), 900, 600, name="a")
    assert with_35 == with_mm


def test_missing_extra_is_a_clear_error_and_lensfunpy_is_imported_lazily(tmp_path):
    script = textwrap.dedent("""
        import sys

        class Blocker:  # as if lensfunpy were not installed
            def find_spec(self, name, path=None, target=None):
                if name == "lensfunpy" or name.startswith("lensfunpy."):
                    raise ImportError("No module named 'lensfunpy'")

        sys.meta_path.insert(0, Blocker())
        import rectify.warp, rectify.profiles
        from rectify.errors import InputError
        from rectify.image.exif import Exif
        assert "lensfunpy" not in sys.modules
        try:
            rectify.profiles.lens_from_exif(Exif(make="Canon", model="EOS"), 10, 10, name="x")
        except InputError as exc:
            print(exc)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == ("lens profiles need the 'lens' extra: "
                                   "pip install 'rectify[lens]'")


@pytest.mark.parametrize("byte_order", ["<", ">"])
def test_exif_lens_make_and_model_in_both_byte_orders(tmp_path, byte_order):
    block = tiff_block(byte_order, [(0x010F, 2, "Canon"), (0x0110, 2, "Canon EOS 5D")],
                       [(0x920A, 5, (24, 1)), (0xA433, 2, "Canon"),
                        (0xA434, 2, "EF24-105mm f/4L IS USM")])
    exif = read_exif(jpeg_with_app1(tmp_path / "lens.jpg", block))
    assert (exif.make, exif.model, exif.lens_make, exif.lens_model, exif.focal_length_mm) == (
        "Canon", "Canon EOS 5D", "Canon", "EF24-105mm f/4L IS USM", 24.0)


def test_lens_tags_in_ifd0_are_not_read_as_the_sub_ifds(tmp_path):
    block = tiff_block("<", [(0x010F, 2, "Canon"), (0xA434, 2, "in IFD0")],
                       [(0x920A, 5, (24, 1))])
    exif = read_exif(jpeg_with_app1(tmp_path / "lens.jpg", block))
    assert (exif.make, exif.lens_make, exif.lens_model) == ("Canon", None, None)
