"""
The lens models (``radist_ros/core/lens_models.py``) against closed forms and OpenCV.

Round trips of every model over an image, OpenCV's projectPoints and undistortPoints for the
two CameraInfo forms, exact fits from exact pairs, conversions between models with their
residual, and a model driven past its fold.
"""

import cv2
import numpy as np
import pytest
from conftest import TOL

from radist_ros.core.conventions import camera_matrix, correct_points, distort_points
from radist_ros.core.lens_models import (
    MODELS,
    DistortionError,
    Division,
    Hyperbolic,
    Kappa,
    Polynomial,
    Rational,
    convert,
    from_camera_info,
    image_grid_norm,
    to_camera_info,
)

W, H = 1280, 960
K = camera_matrix(1100.0, 1100.0, (W - 1) / 2, (H - 1) / 2)
GRID = image_grid_norm(W, H, K, 25)  # corners at r = 0.73
# about 15 px of barrel or pincushion at the corner, as the simulator's lenses
EXAMPLES = {
    'polynomial': Polynomial(-0.04, 0.01, -0.002, 3e-4, -2e-4),
    'rational': Rational(-0.05, 0.02, 0.0, 0.01, 0.005, 0.0, 2e-4, 1e-4),
    'kappa': Kappa(0.035, 0.004),
    'division': Division(-0.035, -0.003),
    'hyperbolic': Hyperbolic(0.034, 0.002),
}


def _project(points_norm, D):
    """Project normalized ideal points with OpenCV (K = I)."""
    objects = np.column_stack([points_norm, np.ones(len(points_norm))]).reshape(-1, 1, 3)
    image, _ = cv2.projectPoints(objects, np.zeros(3), np.zeros(3), np.eye(3), np.asarray(D))
    return image.reshape(-1, 2)


def _undistort(points_norm, D):
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    return cv2.undistortPointsIter(points_norm.reshape(-1, 1, 2), np.eye(3), np.asarray(D),
                                   None, None, criteria).reshape(-1, 2)


@pytest.mark.parametrize('name', sorted(EXAMPLES))
def test_distort_and_undistort_are_inverse_over_the_image(name):
    model = EXAMPLES[name]
    assert isinstance(model, MODELS[name])
    ideal = model.undistort(GRID)
    shift_px = np.max(np.linalg.norm(ideal - GRID, axis=1)) * K[0, 0]
    assert 5.0 < shift_px < 40.0  # a real lens, not the identity
    assert np.max(np.abs(model.distort(ideal) - GRID)) < TOL['geometry']
    assert np.max(np.abs(model.undistort(model.distort(GRID)) - GRID)) < TOL['geometry']


@pytest.mark.parametrize('name', ['polynomial', 'rational'])
def test_the_camera_info_forms_agree_with_opencv(name):
    model = EXAMPLES[name]
    ideal = GRID * 0.9
    assert np.max(np.abs(model.distort(ideal) - _project(ideal, model.opencv()))) < 1e-12
    # undistortPoints iterates a fixed point; to its own tolerance
    assert np.max(np.abs(model.undistort(GRID) - _undistort(GRID, model.opencv()))) < 1e-9
    kind = 'plumb_bob' if name == 'polynomial' else 'rational_polynomial'
    assert from_camera_info(kind, model.opencv()) == model


def test_the_kappa_model_is_the_conventions_one():
    model = Kappa(0.03)
    assert np.allclose(model.undistort(GRID), correct_points(GRID, 0.03), atol=1e-15)
    assert np.allclose(model.distort(GRID), distort_points(GRID, 0.03), atol=TOL['geometry'])


def test_the_one_coefficient_division_model_has_its_closed_form_inverse():
    # r_u = r_d / (1 + l r_d^2)  <=>  r_d = (1 - sqrt(1 - 4 l r_u^2)) / (2 l r_u)
    l1 = -0.05
    ideal = GRID[np.linalg.norm(GRID, axis=1) > 0]
    r_u = np.linalg.norm(ideal, axis=1)
    r_d = (1 - np.sqrt(1 - 4 * l1 * r_u**2)) / (2 * l1 * r_u)
    expected = ideal * (r_d / r_u)[:, None]
    assert np.max(np.abs(Division(l1).distort(ideal) - expected)) < TOL['geometry']


@pytest.mark.parametrize('name', sorted(EXAMPLES))
def test_each_model_fits_its_own_exact_pairs_exactly(name):
    model = EXAMPLES[name]
    if name == 'rational':  # the algebraic fit is exact without tangential terms
        model = Rational(*model.params[:6])
    ideal = model.undistort(GRID)
    fitted = type(model).fit(GRID, ideal)
    if name == 'rational':  # numerator and denominator trade: the same lens, other numbers
        assert np.max(np.abs(fitted.undistort(GRID) - ideal)) < TOL['geometry']
    else:
        assert np.allclose(fitted.params, model.params, rtol=1e-7, atol=1e-10)


def test_the_hyperbolic_fit_is_log_linear_as_eq_23():
    r_d = np.linspace(0.05, 0.7, 30)
    ln_ratio = 0.02 * r_d**2 - 0.004 * r_d**4
    dist = np.column_stack([r_d, np.zeros_like(r_d)])
    ideal = dist * np.exp(ln_ratio)[:, None]
    fitted = Hyperbolic.fit(dist, ideal)
    assert (fitted.k1, fitted.k2) == pytest.approx((0.02, -0.004), abs=1e-12)


def test_converting_the_papers_model_to_plumb_bob_costs_hundredths_of_a_pixel():
    paper = Kappa(0.0355)  # the demo's 15 px lens
    one = convert(paper, Polynomial, W, H, K, k2=0.0, k3=0.0, p1=0.0, p2=0.0)
    three = convert(paper, Polynomial, W, H, K, p1=0.0, p2=0.0)
    assert one.model.k1 == pytest.approx(-0.0355, rel=TOL['first_order_k1_rel'])
    assert one.max_px > 0.05 > three.max_px  # one term leaves tenths, three hundredths
    assert three.rms_px <= three.max_px
    for target in (Division, Hyperbolic):  # one-parameter-family relatives of kappa1
        assert convert(paper, target, W, H, K).max_px < 0.05


def test_camera_info_carries_the_richest_form_that_is_needed():
    kind, d, fit = to_camera_info(Kappa(0.0355), W, H, K)
    assert kind == 'plumb_bob' and len(d) == 5 and fit.max_px < 0.05
    strong = Division(-0.25)  # a wide-angle lens: plumb_bob's five terms fall short
    kind, d, fit = to_camera_info(strong, W, H, K)
    assert kind == 'rational_polynomial' and len(d) == 8
    plumb = convert(strong, Polynomial, W, H, K)
    assert fit.max_px < plumb.max_px
    # the published vector undistorts as the model does, through OpenCV
    assert np.max(np.linalg.norm(_undistort(GRID, d) - strong.undistort(GRID), axis=1)) * \
        K[0, 0] <= fit.max_px + 1e-6
    with pytest.raises(DistortionError, match='equidistant'):
        from_camera_info('equidistant', [0.1, 0.0, 0.0, 0.0])


def test_a_model_past_its_fold_is_a_clear_error():
    folded = Polynomial(k1=-0.9)  # r_d = r (1 - 0.9 r^2) turns back at r = 0.61
    beyond = np.array([[0.45, 0.0], [0.2, 0.1]])  # 0.45 is past the fold's r_d = 0.41
    with pytest.raises(DistortionError, match='did not converge for 1 of 2 points'):
        folded.undistort(beyond)
