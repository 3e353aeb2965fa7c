"""
The corrected calibration a replay writes.

Each form loads back and undistorts as the published estimate says (camera_info_manager YAML,
OpenCV FileStorage, COLMAP cameras.txt), the trends' kappa1 or the adjustment's kappa1+kappa2.
"""

import cv2
import numpy as np
import pytest
import yaml
from conftest import TOL

from radist_ros.core.conventions import (
    camera_matrix,
    corner_distortion_px,
    correct_points,
    norm_from_px,
    opencv_k1_from_kappa1,
)
from radist_ros.core.lens_models import Kappa, from_camera_info, image_grid_norm
from radist_ros.core.params import make_params
from radist_ros.core.publish import Published, choose_published
from radist_ros.core.records import Camera, Estimate
from radist_ros.offline.calibration import calibration_files

K = camera_matrix(1100.0, 1100.0, 639.5, 479.5)
KAPPA1 = 0.0355  # 15 px at the corner of the default simulated camera


def published(kappa1, camera):
    """Publish the trends' estimate of ``kappa1`` as a flight without an adjustment does."""
    return choose_published(estimate(kappa1, camera), None, make_params())


def estimate(kappa1, camera):
    k1 = opencv_k1_from_kappa1(kappa1, camera.width, camera.height, camera.K)
    corner = corner_distortion_px(kappa1, camera.width, camera.height, camera.K)
    return Estimate(stamp_ns=1, kappa1=kappa1, kappa1_std=1e-4, kappa1_phi=kappa1,
                    kappa1_phi_std=1e-4, kappa1_bz=kappa1, kappa1_bz_std=1e-4, k1_opencv=k1,
                    corner_distortion_px=corner, corner_distortion_std_px=0.05,
                    method='phi_trend+bz_trend/attitude_reference', attitude_reason='',
                    pairs_in_window=12, frames_in_window=13, phi_slope=-2 * kappa1, p_value=0.0,
                    trend_r2=0.99, bz_agrees=True, test_passed=True, test_failed=(),
                    detected=True, prior_kappa1=0.0, kappa1_total=kappa1)


def grid_px(camera, n=15):
    u, v = np.meshgrid(np.linspace(0, camera.width - 1, n), np.linspace(0, camera.height - 1, n))
    return np.column_stack([u.ravel(), v.ravel()])


def test_the_camera_info_yaml_undistorts_as_the_estimate_says():
    """
    Undistort with the loaded K and D as the paper-convention kappa1 says.

    Distorted pixels through cv2.undistortPoints with the loaded K and D land where the
    paper-convention kappa1 puts them, within the model fit over the image.
    """
    camera = Camera(1280, 960, K)
    files = calibration_files(camera, published(KAPPA1, camera), 'nadir_cam')
    doc = yaml.safe_load(files['calibration.yaml'])
    assert doc['camera_name'] == 'nadir_cam' and doc['distortion_model'] == 'plumb_bob'
    assert (doc['image_width'], doc['image_height']) == (1280, 960)
    K_loaded = np.array(doc['camera_matrix']['data']).reshape(3, 3)
    D_loaded = np.array(doc['distortion_coefficients']['data'])
    assert np.array_equal(K_loaded, K) and D_loaded.size == 5 and D_loaded[2:4].tolist() == [0, 0]
    distorted = grid_px(camera)
    undistorted = cv2.undistortPoints(distorted.reshape(-1, 1, 2), K_loaded, D_loaded,
                                      P=K_loaded).reshape(-1, 2)
    ideal = correct_points(norm_from_px(distorted, K), KAPPA1) * 1100.0 + K[:2, 2]
    assert np.max(np.linalg.norm(undistorted - ideal, axis=1)) < TOL['opencv_px']


def test_the_opencv_and_colmap_forms_carry_the_same_numbers():
    camera = Camera(1280, 960, K)
    est = estimate(KAPPA1, camera)
    files = calibration_files(camera, published(KAPPA1, camera), 'cam')
    D = yaml.safe_load(files['calibration.yaml'])['distortion_coefficients']['data']
    assert D[0] == pytest.approx(est.k1_opencv, rel=TOL['first_order_k1_rel'])
    fs = cv2.FileStorage(files['calibration_opencv.yaml'],
                         cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    assert np.array_equal(fs.getNode('camera_matrix').mat(), K)
    assert fs.getNode('distortion_coefficients').mat().ravel() == pytest.approx(D)
    line = files['colmap_cameras.txt'].strip().splitlines()[-1].split()
    assert line[:4] == ['1', 'FULL_OPENCV', '1280', '960']  # k3 is set: FULL_OPENCV
    assert [float(v) for v in line[4:]] == pytest.approx([1100, 1100, 639.5, 479.5, *D[:4],
                                                          D[4], 0, 0, 0], rel=1e-9)


@pytest.mark.parametrize('prior', [
    [-0.02, 0.003, 1e-4, -2e-4, 0.001, 0.01, 0.0, 0.0],  # a mild rational calibration
    [-0.1, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0],  # wide angle: five terms fall short
])
def test_a_prior_calibration_then_the_estimate_is_what_the_files_say(prior):
    """
    Undistort with the written D as the CameraInfo calibration followed by the estimate.

    The richest form needed: plumb_bob when its five terms stay within 0.05 px over the
    image, else rational_polynomial (the wide-angle prior).
    """
    prior = np.array(prior)
    camera = Camera(1280, 960, K, prior)
    files = calibration_files(camera, published(KAPPA1, camera), 'cam')
    doc = yaml.safe_load(files['calibration.yaml'])
    D = np.array(doc['distortion_coefficients']['data'])
    assert doc['distortion_model'] == ('rational_polynomial' if D.size == 8 else 'plumb_bob')
    if prior[5] > 0.1:
        assert doc['distortion_model'] == 'rational_polynomial'
    grid = image_grid_norm(1280, 960, K, 15)
    expected = Kappa(KAPPA1).undistort(from_camera_info('rational_polynomial', prior)
                                       .undistort(grid))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    got = cv2.undistortPointsIter(grid.reshape(-1, 1, 2), np.eye(3), D, None, None,
                                  criteria).reshape(-1, 2)
    assert np.max(np.linalg.norm(got - expected, axis=1)) * K[0, 0] < TOL['opencv_px']
    line = files['colmap_cameras.txt'].strip().splitlines()[-1].split()
    assert line[1] == 'FULL_OPENCV' and len(line) == 4 + 12  # fx fy cx cy, 8 coefficients


def test_a_published_adjustment_with_kappa2_is_what_the_files_say():
    """A lens with kappa2 (Seneca's) goes into the files as the adjustment fitted it."""
    camera = Camera(1280, 960, K)
    adjusted = Published('adjustment', 'trusted and agrees', 'refined/kappa1+kappa2/x',
                         'kappa1+kappa2', (0.03, 0.02), 16.0, 0.5, True)
    files = calibration_files(camera, adjusted, 'cam')
    assert 'the adjustment' in files['calibration.yaml'].splitlines()[0]
    D = np.array(yaml.safe_load(files['calibration.yaml'])['distortion_coefficients']['data'])
    grid = image_grid_norm(1280, 960, K, 15)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    got = cv2.undistortPointsIter(grid.reshape(-1, 1, 2), np.eye(3), D, None, None,
                                  criteria).reshape(-1, 2)
    expected = Kappa(0.03, 0.02).undistort(grid)
    assert np.max(np.linalg.norm(got - expected, axis=1)) * K[0, 0] < TOL['opencv_px']
