"""
Dependent relative orientation of one image pair (Duan et al. 2017, Sec. II-B and II-C).

All points are in the *aligned photogrammetric* frame of the pair: normalized (f = 1), y up,
rotated about the principal point so that the baseline runs along +x. The left camera is fixed
(identity, origin); the right camera sits at ``B = (bx, by, bz)`` with rotation
``R(phi, omega, kappa)`` (see :mod:`radist_ros.core.conventions`). ``bx`` is fixed, the others
solved.
"""

import cv2
import numpy as np
from scipy.optimize import least_squares

from .conventions import (
    phi_omega_kappa_factors,
    phi_omega_kappa_from_rotation,
    rotation_about_z,
    rotation_from_phi_omega_kappa,
)
from .records import RelativeOrientation

GROSS_ERROR_SIGMAS = 5.0
# photogrammetric (x right, y up, looking along -z) <-> OpenCV (x right, y down, along +z)
PHOTO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
ESSENTIAL_THRESHOLD_PX = 2.0  # RANSAC bound of the essential-matrix start
CHEIRALITY_VOTERS = 300  # inliers that choose among the essential matrix's four poses
SOLVE_TOLERANCE = 1e-14  # converged to rounding: the estimate is a trend of these angles


def mad_sigma(values: np.ndarray) -> float:
    """Robust standard deviation of ``values``: 1.4826 x the median absolute deviation."""
    return 1.4826 * float(np.median(np.abs(values - np.median(values))))


def _check_pairs(left: np.ndarray, right: np.ndarray) -> None:
    if left.ndim != 2 or left.shape[1] != 2 or left.shape != right.shape:
        raise ValueError(f'left and right must both have shape (N, 2), got {left.shape} and '
                         f'{right.shape}')


def baseline_angle_rad(left_photo: np.ndarray, right_photo: np.ndarray) -> float:
    """
    Direction of the baseline in the photogrammetric image plane, from the median parallax.

    A ground point moves against the flight in the next image (``x' = x - b``), so the flight
    direction is that of ``left - right``.
    """
    _check_pairs(left_photo, right_photo)
    parallax = np.median(left_photo - right_photo, axis=0)
    return float(np.arctan2(parallax[1], parallax[0]))


def align_points(points_photo: np.ndarray, baseline_angle: float) -> np.ndarray:
    """Rotate photogrammetric points by ``-baseline_angle`` so the baseline lies along +x."""
    rot = rotation_about_z(-baseline_angle)[:2, :2]
    return points_photo @ rot.T


class Coplanarity:
    """
    The coplanarity condition of one set of point pairs: its residuals and their Jacobian.

    The rays ``u = (x, y, -1)`` of both images are built once, and each evaluation is three
    small matrix products: the orientation solves it a dozen times per solve and hundreds of
    times per flight, and rebuilding the rays took half of each evaluation.
    """

    def __init__(self, bx: float, left: np.ndarray, right: np.ndarray, focal_px: float = 1.0):
        self.bx = bx
        self.to_px = focal_px / bx  # F / bx is the vertical parallax; times f, in pixels
        self.rays_left = np.column_stack([left, -np.ones(left.shape[0])])
        self.rays_right = np.column_stack([right, -np.ones(right.shape[0])])

    def residuals_px(self, params: np.ndarray) -> np.ndarray:
        """
        Coplanarity condition, Duan eq. (3), scaled to a vertical parallax in pixels.

        ``F = B . (u x R u') = u'^T R^T [B]x u`` divided by ``bx`` is, for near-vertical images,
        ``y' - y``: the vertical parallax ``-q`` of eq. (5). Multiplying by ``focal_px``
        expresses it in pixels.
        """
        by, bz, phi, omega, kappa = params
        rot = rotation_from_phi_omega_kappa(phi, omega, kappa)
        form = _cross_matrix(self.bx, by, bz).T @ rot  # u . (form u') = u'^T R^T [B]x u
        return np.einsum('ij,ij->i', self.rays_left @ form, self.rays_right) * self.to_px

    def jacobian_px(self, params: np.ndarray) -> np.ndarray:
        """
        Return the derivatives of :meth:`residuals_px` by ``(by, bz, phi, omega, kappa)``.

        ``F = B . (u x R u') = (R u') . (B x u)``: by the base, the components of ``u x R u'``;
        by an angle, ``(dR/d angle u') . (B x u)``, with ``R = R_phi R_omega R_kappa``
        differentiated factor by factor. Closed form: forward differences cost five more
        evaluations each.
        """
        by, bz, phi, omega, kappa = params
        cp, sp, co, so = np.cos(phi), np.sin(phi), np.cos(omega), np.sin(omega)
        ck, sk = np.cos(kappa), np.sin(kappa)
        r_phi, r_omega, r_kappa = phi_omega_kappa_factors(phi, omega, kappa)
        d_phi = np.array([[-sp, 0.0, -cp], [0.0, 0.0, 0.0], [cp, 0.0, -sp]])
        d_omega = np.array([[0.0, 0.0, 0.0], [0.0, -so, -co], [0.0, co, -so]])
        d_kappa = np.array([[-sk, -ck, 0.0], [ck, -sk, 0.0], [0.0, 0.0, 0.0]])
        left, right = self.rays_left, self.rays_right
        rotated = right @ (r_phi @ r_omega @ r_kappa).T
        # (dR u') . (B x u) = u'^T dR^T [B]x u, the three angles in one product
        forms = np.hstack([_cross_matrix(self.bx, by, bz).T @ d_rot for d_rot in (
            d_phi @ r_omega @ r_kappa, r_phi @ d_omega @ r_kappa, r_phi @ r_omega @ d_kappa)])
        jac = np.empty((left.shape[0], 5))
        # components y and z of u x R u'
        jac[:, 0] = left[:, 2] * rotated[:, 0] - left[:, 0] * rotated[:, 2]
        jac[:, 1] = left[:, 0] * rotated[:, 1] - left[:, 1] * rotated[:, 0]
        jac[:, 2:] = np.einsum('iaj,ij->ia', (left @ forms).reshape(-1, 3, 3), right)
        return jac * self.to_px


def coplanarity_residuals_px(params: np.ndarray, bx: float, left: np.ndarray, right: np.ndarray,
                             focal_px: float = 1.0) -> np.ndarray:
    """Residuals of :class:`Coplanarity` (vertical parallax, px) of one point set, once."""
    return Coplanarity(bx, left, right, focal_px).residuals_px(params)


def _cross_matrix(bx: float, by: float, bz: float) -> np.ndarray:
    """Return ``[B]x``, the matrix with ``[B]x u = B x u``."""
    return np.array([[0.0, -bz, by], [bz, 0.0, -bx], [-by, bx, 0.0]])


def coplanarity_jacobian_px(params: np.ndarray, bx: float, left: np.ndarray, right: np.ndarray,
                            focal_px: float = 1.0) -> np.ndarray:
    """Jacobian of :class:`Coplanarity` (by, bz, phi, omega, kappa) of one point set, once."""
    return Coplanarity(bx, left, right, focal_px).jacobian_px(params)


def solve_relative_orientation(left: np.ndarray, right: np.ndarray, bx: float,
                               focal_px: float = 1.0, robust_scale_px: float = 1.0,
                               inlier_threshold_px: float = 3.0,
                               initial: np.ndarray | None = None,
                               tolerance: float = SOLVE_TOLERANCE) -> RelativeOrientation:
    """
    Robust least squares relative orientation on all correspondences.

    :param left: (N, 2) aligned photogrammetric points of the left image, N >= 6.
    :param right: (N, 2) the same points in the right image.
    :param bx: fixed baseline component, normalized (the image-scale baseline).
    :param focal_px: focal length in pixels; residuals and the robust scale are in pixels.
    :param robust_scale_px: soft-L1 scale; residuals well above it are down-weighted.
    :param inlier_threshold_px: after a first robust solve, points whose residual exceeds
        ``max(inlier_threshold_px, GROSS_ERROR_SIGMAS * MAD scale)`` are dropped and the
        orientation solved again on the rest (the inliers).
    :param initial: starting (by, bz, phi, omega, kappa); zeros (vertical photography) if None.
    :param tolerance: the solver's relative tolerances (step, cost and gradient).
    """
    _check_pairs(left, right)
    if left.shape[0] < 6:
        raise ValueError(f'relative orientation needs at least 6 points, got {left.shape[0]}')
    x0 = np.zeros(5) if initial is None else np.asarray(initial, float)

    def solve(start, keep):
        condition = Coplanarity(bx, left[keep], right[keep], focal_px)
        return least_squares(condition.residuals_px, start, jac=condition.jacobian_px,
                             loss='soft_l1', f_scale=robust_scale_px, method='trf',
                             x_scale=np.full(5, 1e-2), xtol=tolerance, ftol=tolerance,
                             gtol=tolerance, max_nfev=200)

    result = solve(x0, np.ones(left.shape[0], bool))
    # soft-L1 bounds an outlier's pull but does not remove it: one false match hundreds of
    # pixels off (planar ground lets them through the loose F-RANSAC) still tilts phi by tenths
    # of a degree, so solve again without the points beyond the gross-error bound
    sigma_px = mad_sigma(result.fun)
    bound_px = max(inlier_threshold_px, GROSS_ERROR_SIGMAS * sigma_px)
    inliers = np.abs(result.fun) < bound_px
    if 6 <= inliers.sum() < inliers.size:
        result = solve(result.x, inliers)
        residuals = result.fun
    else:
        residuals = result.fun[inliers]
    rms = float(np.sqrt(np.mean(residuals**2))) if inliers.any() else float('inf')
    # robust residual scale (MAD) for the covariance; (J^T J)^-1 of the loss-weighted Jacobian
    sigma_px = max(mad_sigma(residuals), 1e-12)
    try:
        cov = np.linalg.inv(result.jac.T @ result.jac) * sigma_px**2
        stds = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        stds = np.full(5, np.inf)
    by, bz, phi, omega, kappa = result.x
    return RelativeOrientation(bx=float(bx), by=float(by), bz=float(bz), phi_rad=float(phi),
                               omega_rad=float(omega), kappa_rad=float(kappa),
                               inliers=int(inliers.sum()), residual_rms_px=rms,
                               phi_std_rad=float(stds[2]), bz_std=float(stds[1]),
                               converged=bool(result.success))


def essential_geometry(left: np.ndarray, right: np.ndarray, focal_px: float
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """
    Return the right camera's rotation and unit base from the essential matrix.

    ``(R, b)`` in the left camera's photogrammetric frame (R maps the right camera's rays into
    it, b points from the left camera to the right one), from OpenCV's five-point RANSAC and
    ``recoverPose`` on photogrammetric points; None when it cannot be found. Unlike the
    median parallax it does not mistake a rotation for a base.
    """
    _check_pairs(left, right)
    if left.shape[0] < 5:
        return None
    flip = PHOTO_TO_OPENCV[:2, :2]
    left_cv, right_cv = left @ flip, right @ flip
    essential, mask = cv2.findEssentialMat(left_cv, right_cv, np.eye(3), cv2.RANSAC, 0.999,
                                           ESSENTIAL_THRESHOLD_PX / focal_px)
    if essential is None or essential.shape != (3, 3):
        return None
    # recoverPose keeps the candidate (R, t) of the essential matrix that puts most points in
    # front of both cameras, triangulating each point four times: 110 ms for 2000 points. A
    # few hundred inliers cast the same vote (R and t come from the matrix, not the points)
    inliers = np.flatnonzero(mask.ravel())
    if inliers.size < 5:
        return None
    voters = inliers[np.linspace(0, inliers.size - 1, min(inliers.size, CHEIRALITY_VOTERS))
                     .astype(int)]
    _, rotation_cv, t_cv, _ = cv2.recoverPose(essential, left_cv[voters], right_cv[voters],
                                              np.eye(3))
    # x_right = R_cv x_left + t in OpenCV frames; here R = P R_cv^T P and B = -R P t
    rotation = PHOTO_TO_OPENCV @ rotation_cv.T @ PHOTO_TO_OPENCV
    return rotation, -rotation @ PHOTO_TO_OPENCV @ t_cv.ravel()


def essential_start(left: np.ndarray, right: np.ndarray, bx: float, focal_px: float
                    ) -> np.ndarray | None:
    """
    Return a start (by, bz, phi, omega, kappa) for a pair whose rotation is large.

    The start is read off the essential matrix (:func:`essential_geometry`), the base scaled
    to ``bx``; None when it cannot be found. The zero start (vertical photography) reaches the
    right solution from a few degrees, but a fixed wing's photos differ by 10-20 deg (Seneca
    strip B: from zero, one pair converged to a false minimum with b_z = 8.8 b_x and 4.3 px
    RMS; from this start, 0.43 px).
    """
    geometry = essential_geometry(left, right, focal_px)
    if geometry is None or abs(geometry[1][0]) < 1e-9:
        return None
    rotation, base = geometry
    base = base * bx / base[0]
    return np.array([base[1], base[2], *phi_omega_kappa_from_rotation(rotation)])


def triangulate_depths(left: np.ndarray, right: np.ndarray, ro: RelativeOrientation
                       ) -> tuple[np.ndarray, np.ndarray]:
    """
    Depths of each point below the left and the right camera, in the pair's model units.

    Mid-point triangulation of ``lambda u - mu R u' = B`` with rays ``(x, y, -1)``, so lambda
    and mu are the depths along each camera's -z axis.
    """
    _check_pairs(left, right)
    rot = rotation_from_phi_omega_kappa(ro.phi_rad, ro.omega_rad, ro.kappa_rad)
    ones = -np.ones((left.shape[0], 1))
    u = np.hstack([left, ones])
    v = np.hstack([right, ones]) @ rot.T
    base = np.array([ro.bx, ro.by, ro.bz])
    # normal equations of [u, -v] [lambda, mu]^T = B, per point
    uu = np.sum(u * u, axis=1)
    vv = np.sum(v * v, axis=1)
    uv = np.sum(u * v, axis=1)
    ub = u @ base
    vb = v @ base
    det = uu * vv - uv**2
    with np.errstate(divide='ignore', invalid='ignore'):
        lam = (vv * ub - uv * vb) / det
        mu = (uv * ub - uu * vb) / det
    return lam, mu


def six_point_orientation(q: np.ndarray, b: float, d: float, f: float = 1.0) -> dict[str, float]:
    """
    Solve the classic six-point orientation, Duan eq. (6), from the parallaxes q1..q6.

    Points (left image, Fig. 2): 1 at (0, 0), 2 at (b, 0), 3 at (0, d), 4 at (b, d),
    5 at (0, -d), 6 at (b, -d). The linear model is eq. (5),
    ``q = by + (y'/f) bz + (x' y'/f) phi + (f + y'^2/f) omega + x' kappa`` (the text's
    ``(x + y'^2/f)`` coefficient of omega is a typesetting slip for ``(f + y'^2/f)``).
    """
    q = np.asarray(q, float)
    if q.shape != (6,):
        raise ValueError(f'q must hold six vertical parallaxes, got shape {q.shape}')
    q1, q2, q3, q4, q5, q6 = q
    by = (q1 * (6 * f**2 + 4 * d**2) + q2 * (6 * f**2 + 8 * d**2)
          - (q3 + q5) * (3 * f**2 + 2 * d**2) - (q4 + q6) * (3 * f**2 - 2 * d**2)) / (12 * d**2)
    return {
        'by': float(by),
        'bz': float(f / (2 * d) * (q4 - q6)),
        'phi_rad': float(f / (2 * b * d) * (-q3 + q4 + q5 - q6)),
        'omega_rad': float(f / (4 * d**2) * (-2 * q1 - 2 * q2 + q3 + q4 + q5 + q6)),
        'kappa_rad': float((-q1 + q2 - q3 + q4 - q5 + q6) / (3 * b)),
    }
