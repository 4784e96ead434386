"""The curated public API of ``import rectify``."""

import subprocess
import sys

import pytest

import rectify


@pytest.mark.parametrize("name", [n for n in rectify.__all__ if n != "__version__"])
def test_every_public_name_resolves_to_its_module_object(name):
    value = getattr(rectify, name)
    module = sys.modules[getattr(value, "__module__", None) or value.__name__]
    assert value is getattr(module, name, module)
    assert name in dir(rectify)


def test_errors_form_one_hierarchy():
    for name in ("InputError", "OptionError", "FileFormatError", "DegenerateError",
                 "HorizonError", "OutputError"):
        assert issubclass(getattr(rectify, name), rectify.RectifyError)
    assert issubclass(rectify.OptionError, rectify.InputError)
    assert issubclass(rectify.HorizonError, rectify.DegenerateError)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'warp_arrayy'"):
        rectify.warp_arrayy  # noqa: B018


def test_import_rectify_loads_neither_numpy_nor_opencv():
    code = ("import sys, rectify; print(sorted(m for m in ('numpy', 'cv2', 'typer') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_the_paper_s_camera_through_the_public_names():
    import numpy as np

    cam = rectify.Camera.look_at((0.0, -10.0, 2.0), (0.0, 0.0, 2.0))
    rt = cam.project(np.array([[0.0, 0.0, 2.0]]))
    assert np.allclose(rt, 0.0, atol=1e-12)  # the viewpoint projects to the principal point
    m = rectify.ProjectiveMapping.fit(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float),
        np.array([[10, 20], [30, 20], [30, 50], [10, 50]], float))
    assert np.allclose(m(np.array([[0.5, 0.5]])), [[20, 35]])
