"""Radial distortion estimated with the projective mapping (rectify.distortion).

Synthetic control points: a façade homography (8 parameters) and a pinhole camera
``P = K[R|t]`` on a building (11 parameters) into ideal pixels, distorted by a known Brown
radial model written out here, with seeded Gaussian noise. Independent reference:
``scipy.optimize.least_squares`` on the same model, with its own finite-difference Jacobian.
"""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from rectify.distortion import (
    MAX_CORRELATION,
    MIN_REDUNDANCY,
    fit_distortion,
)
from rectify.errors import DegenerateError, InputError, OptionError
from rectify.lens import Lens, read_lens
from rectify.projective import ProjectiveMapping

W, H = 2000, 1500
NOISE = 0.3  # px, per coordinate
HALF_DIAGONAL = math.hypot(W, H) / 2
CENTRE = np.array([(W - 1) / 2, (H - 1) / 2])
# a façade of about 25 m × 20 m seen obliquely, filling the image
FACADE = ProjectiveMapping.from_matrix([[95.0, 8.0, 90.0], [3.0, -88.0, 1420.0],
                                        [0.004, 0.0015, 1.0]])


def brown(ideal, k1, k2=0.0):
    """Radial distortion of ideal pixels about the image centre, normalised by the half
    diagonal, written out: ``u' = cx + f x (1 + k1 r² + k2 r⁴)``."""
    x, y = (ideal - CENTRE).T / HALF_DIAGONAL
    radial = 1 + k1 * (x * x + y * y) + k2 * (x * x + y * y) ** 2
    return CENTRE + HALF_DIAGONAL * np.column_stack([x * radial, y * radial])


def facade_points(distort, n=40, seed=1, reach=1.0):
    """``n`` façade points whose distorted images lie in the image, within ``reach`` of the
    half-width and half-height from the centre; their noisy observations."""
    rng = np.random.default_rng(seed)
    candidates = rng.uniform([-2, -2], [25, 19], size=(int(20 * n / reach**2), 2))
    candidates = candidates[np.all(np.abs(FACADE(candidates) - CENTRE) <= 1.1 * CENTRE, axis=1)]
    seen = distort(FACADE(candidates))
    inside = np.all(np.abs(seen - CENTRE) <= reach * CENTRE, axis=1)
    obj = candidates[inside][:n]
    assert len(obj) == n
    return obj, distort(FACADE(obj)) + rng.normal(0, NOISE, size=(n, 2))


def building():
    """A pinhole camera (fx = fy = 1700 px) looking at a building corner, and 40 points on
    two of its walls and its roof (metres; z up)."""
    rng = np.random.default_rng(5)
    walls = [np.column_stack([rng.uniform(0, 20, 14), np.zeros(14), rng.uniform(0, 14, 14)]),
             np.column_stack([np.full(14, 20.0), rng.uniform(0, 16, 14), rng.uniform(0, 14, 14)]),
             np.column_stack([rng.uniform(0, 20, 12), rng.uniform(0, 16, 12), np.full(12, 14)])]
    obj = np.vstack(walls)
    centre, target = np.array([30.0, -10.0, 7.0]), np.array([14.0, 4.0, 7.0])
    ahead = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(ahead, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    R = np.vstack([right, np.cross(ahead, right), ahead])  # camera rows: x right, y down, z ahead
    K = np.array([[1700.0, 0, CENTRE[0]], [0, 1700.0, CENTRE[1]], [0, 0, 1]])
    P = K @ np.column_stack([R, -R @ centre])
    return ProjectiveMapping.from_matrix(P), obj


# -- Recovery of the terms -------------------------------------------------------------


@pytest.mark.parametrize("k1", [-0.3, -0.1, 0.1])
def test_k1_is_recovered_and_the_residuals_fall_to_the_noise(k1):
    obj, img = facade_points(lambda p: brown(p, k1))
    fit = fit_distortion(obj, img, (W, H), terms="k1")
    (term,) = fit.terms
    assert term.name == "k1"
    assert term.value == pytest.approx(k1, rel=0.05)
    assert abs(term.value - k1) < 4 * term.sigma
    assert 0 < term.correlation < MAX_CORRELATION
    report = fit.mapping.report
    assert report.redundancy == 2 * 40 - 8 - 1 and report.n_params == 9
    assert fit.mapping.sigma0 == pytest.approx(NOISE, rel=0.15)
    # the RMS residual length of 2D noise σ is σ √(2 r / 2N)
    assert fit.mapping.rms == pytest.approx(NOISE * math.sqrt(71 / 40), rel=0.15)
    plain = ProjectiveMapping.fit(obj, img)
    assert plain.rms > 20 * fit.mapping.rms
    np.testing.assert_allclose(fit(obj), img - fit.mapping.residuals, atol=1e-9)


def test_k1_and_k2_are_recovered_together():
    k1, k2 = -0.25, 0.05
    obj, img = facade_points(lambda p: brown(p, k1, k2), seed=2)
    fit = fit_distortion(obj, img, (W, H), terms=("k1", "k2"))
    t1, t2 = fit.terms
    assert (t1.name, t2.name) == ("k1", "k2")
    assert t1.value == pytest.approx(k1, rel=0.05)
    assert abs(t2.value - k2) < 3 * t2.sigma
    assert fit.mapping.sigma0 == pytest.approx(NOISE, rel=0.15)
    assert fit.mapping.report.redundancy == 80 - 10
    cov = fit.mapping.report.covariance
    assert fit.k1_k2_correlation == pytest.approx(cov[8, 9] / math.sqrt(cov[8, 8] * cov[9, 9]))
    assert -1 < fit.k1_k2_correlation < -0.5  # r² and r⁴ trade off
    assert (fit.lens.k1, fit.lens.k2) == (t1.value, t2.value)


def test_the_11_parameter_mapping_with_k1_on_a_building():
    camera, obj = building()
    k1 = -0.15
    rng = np.random.default_rng(6)
    img = brown(camera(obj), k1) + rng.normal(0, NOISE, size=(len(obj), 2))
    assert np.all((img >= 0) & (img <= (W - 1, H - 1)))
    fit = fit_distortion(obj, img, (W, H), terms="k1")
    assert fit.terms[0].value == pytest.approx(k1, rel=0.05)
    assert fit.mapping.ndim == 3 and fit.mapping.report.redundancy == 80 - 12
    assert fit.mapping.sigma0 == pytest.approx(NOISE, rel=0.15)
    truth = camera.matrix
    np.testing.assert_allclose(fit.mapping.matrix, truth, rtol=0.05, atol=0.05 * abs(truth).max())
    assert ProjectiveMapping.fit(obj, img).rms > 10 * fit.mapping.rms


# -- An independent reference ----------------------------------------------------------


def _reference(obj, img, terms, lens):
    """scipy's least_squares on the model written out here (the paper's mapping of its
    parameters (aᵀ, bᵀ, cᵀ, a0, b0), then OpenCV's distortion, cv2.projectPoints); at its
    solution, from central differences: the covariance of all parameters, each term's
    multiple correlation with the mapping's parameters, and the correlation of k1 and k2."""
    d = obj.shape[1]
    u = 3 * d + 2

    def model(theta):
        a, b, c = theta[:d], theta[d:2 * d], theta[2 * d:3 * d]
        a0, b0 = theta[3 * d], theta[3 * d + 1]
        den = 1 + obj @ c
        ideal = np.column_stack([(a0 + obj @ a) / den, (b0 + obj @ b) / den])
        coeffs = dataclasses.replace(lens, **dict(zip(terms, theta[u:])))
        rays = np.column_stack([(ideal - (lens.cx, lens.cy)) / (lens.fx, lens.fy),
                                np.ones(len(ideal))])
        return cv2.projectPoints(rays, np.zeros(3), np.zeros(3), lens.camera_matrix,
                                 coeffs.distortion)[0][:, 0].ravel()

    plain = ProjectiveMapping.fit(obj, lens.undistort(img))
    start = np.concatenate([plain.params, np.zeros(len(terms))])
    theta = least_squares(lambda t: model(t) - img.ravel(), start, method="lm",
                          x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    steps = 1e-5 * np.maximum(np.abs(theta), 1e-3)
    J = np.column_stack([(model(theta + h) - model(theta - h)) / (2 * h[j])
                         for j, h in enumerate(np.diag(steps))])
    N = J.T @ J
    scale = 1 / np.sqrt(np.diag(N))
    Ninv = np.linalg.inv(N * np.outer(scale, scale)) * np.outer(scale, scale)
    e = model(theta) - img.ravel()
    sigma0 = math.sqrt(e @ e / (len(e) - len(theta)))
    rho = []
    for j in range(len(terms)):
        keep = [*range(u), u + j]
        sub = N[np.ix_(keep, keep)]
        s = 1 / np.sqrt(np.diag(sub))
        inv_kk = (np.linalg.inv(sub * np.outer(s, s)) * np.outer(s, s))[-1, -1]
        rho.append(math.sqrt(1 - 1 / (N[u + j, u + j] * inv_kk)))
    k1_k2 = Ninv[u, u + 1] / math.sqrt(Ninv[u, u] * Ninv[u + 1, u + 1]) if len(terms) > 1 else None
    return theta, sigma0**2 * Ninv, rho, k1_k2


REFERENCE_LENSES = {
    "image centre": Lens(fx=HALF_DIAGONAL, fy=HALF_DIAGONAL, cx=CENTRE[0], cy=CENTRE[1],
                         width=W, height=H, k2=0.04),
    "camera": Lens(fx=1900.0, fy=1700.0, cx=1130.0, cy=640.0, width=W, height=H, k2=0.15,
                   p1=3e-4, p2=-5e-4, k4=0.02),
}


@pytest.mark.parametrize("terms", [("k1",), ("k1", "k2")])
@pytest.mark.parametrize("normalisation", REFERENCE_LENSES)
def test_the_same_solution_as_scipy_least_squares(normalisation, terms):
    truth = dataclasses.replace(REFERENCE_LENSES[normalisation], k1=-0.2)
    obj, img = facade_points(truth.distort, n=25, seed=3)
    # without a lens only the estimated terms distort; with one its other terms are fixed
    lens = None if normalisation == "image centre" else truth
    fixed = dataclasses.replace(truth, **dict.fromkeys(("k1", "k2") if lens is None else terms,
                                                       0.0))
    fit = fit_distortion(obj, img, (W, H), terms=terms, lens=lens)
    theta, covariance, rho, k1_k2 = _reference(obj, img, terms, fixed)
    ours = np.concatenate([fit.mapping.params, [t.value for t in fit.terms]])
    np.testing.assert_allclose(ours, theta, rtol=1e-6)
    sigma = np.sqrt(np.diag(covariance))
    # both minimisers stop within about 1e-6 σ of the minimum
    assert np.all(np.abs(ours - theta) <= 1e-4 * sigma)
    np.testing.assert_allclose([t.sigma for t in fit.terms], sigma[8:], rtol=1e-4)
    np.testing.assert_allclose(np.sqrt(np.diag(fit.mapping.report.covariance)), sigma, rtol=1e-4)
    np.testing.assert_allclose(fit.mapping.report.covariance / np.outer(sigma, sigma),
                               covariance / np.outer(sigma, sigma), atol=1e-5)
    np.testing.assert_allclose([t.correlation for t in fit.terms], rho, rtol=1e-6)
    if k1_k2 is not None:
        assert fit.k1_k2_correlation == pytest.approx(k1_k2, rel=1e-5)


# -- Conventions: principal point, fx ≠ fy, distort not undistort -----------------------

CAMERA = dict(fx=1900.0, fy=1700.0, cx=1130.0, cy=640.0, width=W, height=H)


def _camera_points(lens, seed=4):
    return facade_points(lambda p: lens.distort(p), seed=seed)


def test_the_given_lens_normalises_and_keeps_its_other_coefficients():
    truth = Lens(**CAMERA, k1=-0.35, k2=0.02, p1=4e-4, p2=-6e-4)
    obj, img = _camera_points(truth)
    given = dataclasses.replace(truth, k1=0.1)  # its own k1 is replaced by the estimate
    fit = fit_distortion(obj, img, (W, H), terms="k1", lens=given)
    assert fit.terms[0].value == pytest.approx(truth.k1, rel=0.02)
    assert fit.mapping.sigma0 == pytest.approx(NOISE, rel=0.15)
    assert dataclasses.replace(fit.lens, k1=truth.k1) == truth
    assert not fit.centred
    # observed = distort(ideal) with the lens's own pixel frame, written out
    ideal = fit.mapping(obj)
    x, y = (ideal[:, 0] - 1130.0) / 1900.0, (ideal[:, 1] - 640.0) / 1700.0
    s = x * x + y * y
    radial = 1 + fit.lens.k1 * s + 0.02 * s * s
    u = 1130.0 + 1900.0 * (x * radial + 2 * 4e-4 * x * y - 6e-4 * (s + 2 * x * x))
    v = 640.0 + 1700.0 * (y * radial + 4e-4 * (s + 2 * y * y) - 2 * 6e-4 * x * y)
    np.testing.assert_allclose(fit(obj), np.column_stack([u, v]), atol=1e-9)


@pytest.mark.parametrize("wrong", ["x and y swapped", "undistorted, not distorted"])
def test_a_swapped_convention_does_not_fit(wrong):
    # the data of a lens with its x and y swapped, or undistorted by it, fitted with the
    # true lens: neither recovers k1 to 5 % at the noise level, so a swap inside
    # fit_distortion cannot pass the test above
    truth = Lens(**CAMERA, k1=-0.2)
    if wrong == "x and y swapped":
        other = Lens(fx=1700.0, fy=1900.0, cx=640.0, cy=1130.0, width=W, height=H, k1=-0.2)
        obj, img = _camera_points(other)
    else:
        obj, img = facade_points(lambda p: truth.undistort(p), seed=4)
    fit = fit_distortion(obj, img, (W, H), terms="k1", lens=truth)
    recovered = fit.terms[0].value == pytest.approx(truth.k1, rel=0.05)
    assert not (recovered and fit.mapping.sigma0 < 1.15 * NOISE)


def test_a_lens_calibrated_at_another_size_is_scaled():
    half = Lens(fx=950.0, fy=850.0, cx=564.75, cy=319.75, width=1000, height=750, k1=0.0)
    truth = dataclasses.replace(half.scaled_to(W, H), k1=-0.2)
    assert (truth.fx, truth.cx) == (1900.0, 1130.0)
    obj, img = _camera_points(truth)
    fit = fit_distortion(obj, img, (W, H), lens=half)
    assert (fit.lens.width, fit.lens.fx, fit.lens.cy) == (W, 1900.0, 640.0)
    assert fit.terms[0].value == pytest.approx(-0.2, rel=0.05)


def test_object_coordinates_of_utm_magnitude_give_the_same_terms():
    # a map in UTM metres: the paper's parameters are then badly scaled, the adjustment
    # in normalised frames is not
    obj, img = facade_points(lambda p: brown(p, -0.2), n=30, seed=13)
    local = fit_distortion(obj, img, (W, H))
    utm = fit_distortion(obj * 10 + (512_345.0, 5_412_345.0), img, (W, H))
    assert utm.terms[0].value == pytest.approx(local.terms[0].value, rel=1e-9)
    assert utm.terms[0].sigma == pytest.approx(local.terms[0].sigma, rel=1e-6)
    assert utm.mapping.sigma0 == pytest.approx(local.mapping.sigma0, rel=1e-6)
    np.testing.assert_allclose(utm.mapping.residuals, local.mapping.residuals, atol=1e-6)


# -- The result as data ----------------------------------------------------------------


def test_to_dict_states_the_normalisation_and_the_lens_reads_back(tmp_path):
    obj, img = facade_points(lambda p: brown(p, -0.1), n=20, seed=7)
    names = [f"P{i}" for i in range(20)]
    fit = fit_distortion(obj, img, (W, H), names=names)
    data = json.loads(json.dumps(fit.to_dict()))
    assert data["normalisation"] == {"principal_point": [999.5, 749.5],
                                     "radius_px": [1250.0, 1250.0],
                                     "source": "image centre, half diagonal"}
    assert set(data["terms"]) == {"k1"} and data["k1_k2_correlation"] is None
    assert data["terms"]["k1"]["value"] == fit.terms[0].value
    assert data["mapping"]["report"]["redundancy"] == 40 - 9
    assert data["mapping"]["report"]["points"][3]["name"] == "P3"
    (tmp_path / "lens.json").write_text(json.dumps(data["lens"]))
    assert read_lens(tmp_path / "lens.json") == fit.lens


def test_weights_scale_sigma0_not_the_solution():
    obj, img = facade_points(lambda p: brown(p, -0.1), n=20, seed=8)
    plain = fit_distortion(obj, img, (W, H))
    weighted = fit_distortion(obj, img, (W, H), weights=np.full(20, 4.0))
    assert weighted.terms[0].value == pytest.approx(plain.terms[0].value, rel=1e-8)
    assert weighted.mapping.sigma0 == pytest.approx(2 * plain.mapping.sigma0, rel=1e-8)
    assert weighted.terms[0].sigma == pytest.approx(plain.terms[0].sigma, rel=1e-8)


# -- Refusals --------------------------------------------------------------------------


@pytest.mark.parametrize(("terms", "needed"), [("k1", 8), ("k1,k2", 8)])
def test_too_few_points_are_refused(terms, needed):
    obj, img = facade_points(lambda p: brown(p, -0.1), n=needed, seed=9)
    fit = fit_distortion(obj, img, (W, H), terms=terms)  # the minimum is enough
    assert fit.mapping.redundancy in (MIN_REDUNDANCY, MIN_REDUNDANCY + 1)
    with pytest.raises(DegenerateError, match=f"{terms} with the 8-parameter mapping needs a "
                       f"redundancy .* at least {needed} control points; got {needed - 1}"):
        fit_distortion(obj[1:], img[1:], (W, H), terms=terms)


def test_points_near_the_centre_are_refused():
    obj, img = facade_points(lambda p: brown(p, -0.1), n=20, seed=10, reach=0.1)
    names = [f"P{i}" for i in range(20)]
    far = names[int(np.argmax(np.hypot(*(img - CENTRE).T)))]
    with pytest.raises(DegenerateError, match=rf"k1 cannot be determined: the control points "
                       rf"reach only [0-9.]+% .*\(999.5, 749.5\) \(the farthest, point {far}, "):
        fit_distortion(obj, img, (W, H), names=names)


@pytest.mark.parametrize(("jitter", "message"), [
    (0.0, r"the normal equations of the mapping with k1 are singular \(Cholesky pivot 8, "
          r"parameter k1\): points 0, 1, .* do not determine them"),
    (10.0, r"k1 cannot be determined: its multiple correlation with the mapping's 8 "
           r"parameters is 0.999[0-9]+ \(above 0.995\)"),
])
def test_points_on_a_circle_about_the_centre_leave_k1_undetermined(jitter, message):
    # on a circle about the principal point radial distortion is a scale, which the
    # mapping has: singular; ±10 px off the circle, a correlation of 0.9994
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    radii = 600 + jitter * np.where(np.arange(16) % 2, 1, -1)
    ideal = CENTRE + radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
    with pytest.raises(DegenerateError, match=message):
        fit_distortion(FACADE.inverse(ideal), brown(ideal, -0.1), (W, H))


def test_points_beyond_the_given_lens_valid_radius_are_refused():
    # k2 = −0.5 held fixed folds the model back at r = 0.4^¼ ≈ 0.795, which distorts to
    # 0.636: observed points beyond that have no undistorted position
    lens = Lens(fx=HALF_DIAGONAL, fy=HALF_DIAGONAL, cx=CENTRE[0], cy=CENTRE[1], width=W,
                height=H, k2=-0.5)
    obj, img = facade_points(lambda p: brown(p, -0.05), n=20, seed=11)
    with pytest.raises(DegenerateError, match="undistort: point .* valid radius"):
        fit_distortion(obj, img, (W, H), lens=lens)


@pytest.mark.parametrize("terms", ["k2", "k1,k3", (), "p1"])
def test_unknown_terms_are_an_option_error(terms):
    obj, img = facade_points(lambda p: brown(p, -0.1), n=10, seed=12)
    with pytest.raises(OptionError, match="terms: expected k1 or k1,k2") as info:
        fit_distortion(obj, img, (W, H), terms=terms)
    assert info.value.names == ("terms",)


def test_bad_image_size_and_lens_are_input_errors():
    obj, img = facade_points(lambda p: brown(p, -0.1), n=10, seed=12)
    with pytest.raises(InputError, match="image_size: expected"):
        fit_distortion(obj, img, 2000)
    with pytest.raises(InputError, match="lens: expected a rectify.lens.Lens"):
        fit_distortion(obj, img, (W, H), lens={"fx": 1})
    with pytest.raises(InputError, match="another aspect"):
        fit_distortion(obj, img, (W, H), lens=Lens(fx=1, fy=1, cx=0, cy=0, width=10, height=10))
