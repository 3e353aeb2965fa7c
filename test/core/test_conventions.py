"""Distortion models, conversions and frames against closed forms and OpenCV."""

import cv2
import numpy as np
import pytest
from conftest import TOL

from radist_ros.core import conventions as cv

K = cv.camera_matrix(1100.0, 1100.0, 639.5, 479.5)
W, H = 1280, 960


def test_correct_distort_round_trip():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.6, 0.6, (200, 2))
    for kappa1 in (-0.05, 0.0, 0.03):
        assert np.allclose(cv.correct_points(cv.distort_points(pts, kappa1), kappa1), pts,
                           atol=TOL['round_trip'])


def test_correction_is_eq2():
    # eq. (2): delta x = x r^2 kappa1 at the distorted point
    pts = np.array([[0.3, -0.4]])
    assert np.allclose(cv.correct_points(pts, 0.02) - pts, pts * 0.25 * 0.02)


def test_shape_errors_name_the_shape():
    with pytest.raises(ValueError, match=r'\(3,\)'):
        cv.correct_points(np.zeros(3), 0.1)


def test_corner_px_round_trip_and_sign():
    kappa1 = cv.kappa1_from_corner_px(15.0, W, H, K)
    assert kappa1 > 0  # positive corner correction = barrel = positive kappa1
    assert cv.corner_distortion_px(kappa1, W, H, K) == pytest.approx(15.0)
    r = cv.corner_radius_norm(W, H, K)
    assert r == pytest.approx(np.hypot(639.5, 479.5) / 1100.0)


def test_opencv_k1_fit_matches_cv2_within_a_pixel_fraction():
    kappa1 = cv.kappa1_from_corner_px(15.0, W, H, K)
    k1 = cv.opencv_k1_from_kappa1(kappa1, W, H, K)
    assert k1 == pytest.approx(-kappa1, rel=TOL['first_order_k1_rel'])  # k1 ~ -kappa1
    # distorted pixels -> ideal by cv2.undistortPoints with the fitted k1, vs eq. (2)
    rng = np.random.default_rng(1)
    px = rng.uniform([0, 0], [W - 1, H - 1], (500, 2))
    ideal_cv = cv2.undistortPoints(px.reshape(-1, 1, 2), K, np.array([k1, 0, 0, 0, 0.0]))
    ideal_paper = cv.correct_points(cv.norm_from_px(px, K), kappa1)
    err_px = np.abs(ideal_cv.reshape(-1, 2) - ideal_paper) * 1100.0
    assert err_px.max() < 0.25 * 15.0  # one-term models differ in shape, not in size
    assert np.median(err_px) < 0.5


def test_opencv_conversion_round_trip():
    kappa1 = 0.02
    k1 = cv.opencv_k1_from_kappa1(kappa1, W, H, K)
    assert cv.kappa1_from_opencv_k1(k1, W, H, K) == pytest.approx(kappa1, rel=TOL['model_fit_rel'])


def test_unit_conversions():
    assert cv.kappa1_per_px2(0.02, 1000.0) == pytest.approx(2e-8)
    assert cv.kappa1_per_mm2(0.02, 4.0) == pytest.approx(0.00125)
    assert cv.radial_profile_px(0.02, np.array([1000.0]), 1000.0)[0] == pytest.approx(20.0)


def test_phi_omega_kappa_round_trip_and_axes():
    for angles in [(0.1, -0.2, 0.3), (-0.01, 0.02, 3.0), (0.0, 0.0, 0.0)]:
        R = cv.rotation_from_phi_omega_kappa(*angles)
        assert np.allclose(R @ R.T, np.eye(3))
        assert np.allclose(cv.phi_omega_kappa_from_rotation(R), angles)
    # phi turns clockwise about y: +x goes towards -z
    R = cv.rotation_from_phi_omega_kappa(0.1, 0, 0)
    assert np.allclose(R @ [1, 0, 0], [np.cos(0.1), 0, np.sin(0.1)])


def test_quaternion_order_is_xyzw():
    R = cv.matrix_from_quaternion_xyzw([0, 0, np.sin(0.25), np.cos(0.25)])
    assert np.allclose(R, cv.rotation_about_z(0.5))
    with pytest.raises(ValueError):
        cv.matrix_from_quaternion_xyzw([np.nan, 0, 0, 1])


def test_nadir_camera_tilt_and_photo_frame():
    nadir = np.diag([1.0, -1.0, -1.0])  # optical x east, y south, z down
    assert cv.tilt_from_nadir_rad(nadir) == pytest.approx(0.0)
    tilted = cv.matrix_from_quaternion_xyzw([np.sin(0.05), 0, 0, np.cos(0.05)]) @ nadir
    assert np.degrees(cv.tilt_from_nadir_rad(tilted)) == pytest.approx(np.degrees(0.1))
    assert np.allclose(cv.photo_relative_rotation(nadir, nadir), np.eye(3))
