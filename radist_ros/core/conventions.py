"""
Distortion models, coordinate frames and angle conventions: every sign of the project.

Image coordinates
    Pixels ``(u, v)``: OpenCV / ROS, origin at the top-left pixel centre, v down.
    Normalized ``(x, y) = ((u - cx) / fx, (v - cy) / fy)``: origin at the principal point, which is
    taken as the distortion centre (Duan et al. 2017, assumption 1). ``f = 1`` there, so every
    baseline in normalized units is base / height ("image-scale baseline").
    Photogrammetric ``(x, -y)``: the paper's image frame, x right, y up, camera looking along -z.

Radial distortion, paper convention (``kappa1``)
    Correction model, Duan eq. (1)-(2): ``x_ideal = x_dist * (1 + kappa1 * r_dist**2)`` with
    ``r_dist`` in normalized units. Positive kappa1 = barrel. Dimensionless.

Radial distortion, OpenCV / ROS ``plumb_bob`` / COLMAP convention (``k1``)
    Forward model: ``x_dist = x_ideal * (1 + k1 * r_ideal**2 + ...)``. To first order
    ``k1 ~= -kappa1``; :func:`opencv_k1_from_kappa1` fits one model to the other over the image.

Frames
    ROS (REP-103): ``map`` is ENU (z up); a camera optical frame is x right, y down, z forward.
    Photogrammetric camera frame: x right, y up, z backwards, so
    ``photo_from_optical = diag(1, -1, -1)``.

Angles phi, omega, kappa (relative orientation)
    ``R = R_phi(y) @ R_omega(x) @ R_kappa(z)`` with phi turning clockwise about y and omega,
    kappa anticlockwise about x and z (Duan Sec. II-B). ``R`` maps vectors of the right camera's
    photogrammetric frame into the left camera's.
"""

import numpy as np
from scipy.spatial.transform import Rotation

PHOTO_FROM_OPTICAL = np.diag([1.0, -1.0, -1.0])

# The conventions of every number the product publishes, in words: written into summaries,
# reports, truth files and the command-line help from here, and nowhere else.
CONVENTIONS = {
    'kappa1': 'paper (Duan 2017) correction model x_ideal = x_dist (1 + kappa1 r_dist^2), '
              'normalized coordinates (f = 1, origin at the principal point), dimensionless, '
              'positive = barrel',
    'k1_opencv': 'OpenCV / ROS plumb_bob forward model x_dist = x_ideal (1 + k1 r_ideal^2), '
                 'fitted to kappa1 over the image (about -kappa1, not a sign flip)',
    'corner_distortion_px': 'kappa1 r^3 f at the farthest image corner, px, positive = barrel',
    'radial_profile': 'r_ideal - r_dist in px at distorted radii, positive = barrel, '
                      '(negative = pincushion: imaged points lie outside their ideal position)',
    'phi_rad, bz': 'continuous relative orientation of each strip against its first image '
                   '(Duan Table I): angles in rad, baselines in image scale (base / height of '
                   'the strip\'s first pair)',
}


def _check_points(points: np.ndarray, name: str = 'points') -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f'{name} must have shape (N, 2), got {points.shape}')
    return points


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Return the 3x3 pinhole matrix K (pixels)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def norm_from_px(points_px: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Map pixel coordinates (N, 2) to normalized coordinates (no distortion model applied)."""
    points_px = _check_points(points_px, 'points_px')
    return (points_px - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])


def correct_points(points_dist_norm: np.ndarray, kappa1: float) -> np.ndarray:
    """Return ideal points from distorted ones, Duan eq. (2): ``x (1 + kappa1 r_dist^2)``."""
    points = _check_points(points_dist_norm, 'points_dist_norm')
    r2 = np.sum(points**2, axis=1, keepdims=True)
    return points * (1.0 + kappa1 * r2)


def distort_points(points_ideal_norm: np.ndarray, kappa1: float,
                   iterations: int = 20) -> np.ndarray:
    """Invert :func:`correct_points` by Newton on the radius (exact for |kappa1 r^2| < 0.3)."""
    points = _check_points(points_ideal_norm, 'points_ideal_norm')
    r_ideal = np.linalg.norm(points, axis=1)
    r_dist = r_ideal.copy()
    for _ in range(iterations):
        residual = r_dist * (1.0 + kappa1 * r_dist**2) - r_ideal
        r_dist = r_dist - residual / (1.0 + 3.0 * kappa1 * r_dist**2)
    scale = np.divide(r_dist, r_ideal, out=np.ones_like(r_ideal), where=r_ideal > 0)
    return points * scale[:, None]


def corner_radius_norm(width: int, height: int, K: np.ndarray) -> float:
    """Largest normalized radius of the image: the corner farthest from the principal point."""
    corners_px = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]],
                          float)
    return float(np.max(np.linalg.norm(norm_from_px(corners_px, K), axis=1)))


def corner_distortion_px(kappa1: float, width: int, height: int, K: np.ndarray) -> float:
    """
    Radial correction at the farthest image corner in pixels, ``kappa1 r^3 f`` (eq. 2).

    Signed like kappa1: positive = barrel (the ideal point lies farther out than the imaged one).
    """
    r_corner = corner_radius_norm(width, height, K)
    return float(kappa1 * r_corner**3 * K[0, 0])


def kappa1_from_corner_px(corner_px: float, width: int, height: int, K: np.ndarray) -> float:
    """Inverse of :func:`corner_distortion_px`."""
    r_corner = corner_radius_norm(width, height, K)
    return float(corner_px / (r_corner**3 * K[0, 0]))


def radial_profile_px(kappa1: float, radii_px: np.ndarray, focal_px: float) -> np.ndarray:
    """Radial correction ``r_ideal - r_dist`` in pixels at distorted radii given in pixels."""
    r_norm = np.asarray(radii_px, float) / focal_px
    return kappa1 * r_norm**3 * focal_px


def polynomial_profile_px(coefficients, radii_px: np.ndarray, focal_px: float,
                          kappa1_after: float = 0.0) -> np.ndarray:
    """
    Return the radial correction (px) of a forward polynomial model at distorted radii.

    Radial correction ``r_ideal - r_dist`` (px) of a forward polynomial model at distorted
    radii (px), signed like :func:`radial_profile_px` (positive = barrel).

    ``coefficients`` (k1, k2, k3) of ``r_dist = r_ideal (1 + k1 r^2 + k2 r^4 + k3 r^6)``, r the
    normalized ideal radius: OpenCV / ROS plumb_bob (k1, k2, p1, p2, k3 -> pass D[0], D[1], D[4])
    or COLMAP RADIAL (k1, k2). ``kappa1_after`` is a paper-convention correction applied after
    this model (a residual estimated on points the model had already corrected). The forward
    model is inverted by interpolation over a dense sampling where it is monotonic.
    """
    k = np.zeros(3)
    k[:len(coefficients)] = coefficients
    r_dist_norm = np.asarray(radii_px, float) / focal_px
    r_ideal = np.linspace(0.0, 2.0 * max(float(np.max(r_dist_norm, initial=0.0)), 1e-6), 4001)
    r2 = r_ideal**2
    forward = r_ideal * (1.0 + k[0] * r2 + k[1] * r2**2 + k[2] * r2**3)
    monotonic = np.concatenate([[True], np.diff(forward) > 0])
    stop = int(np.argmin(monotonic)) if not monotonic.all() else len(forward)
    ideal = np.interp(r_dist_norm, forward[:stop], r_ideal[:stop], right=np.nan)
    ideal = ideal * (1.0 + kappa1_after * ideal**2)
    return (ideal - r_dist_norm) * focal_px


def kappa1_per_px2(kappa1: float, focal_px: float) -> float:
    """Express kappa1 for pixel coordinates about the principal point (1/px^2)."""
    return kappa1 / focal_px**2


def kappa1_per_mm2(kappa1: float, focal_mm: float) -> float:
    """Express kappa1 for sensor coordinates in millimetres (1/mm^2), as lab reports give it."""
    return kappa1 / focal_mm**2


def _grid_radii_norm(width: int, height: int, K: np.ndarray, grid: int) -> np.ndarray:
    """Return the normalized radii of a regular lattice of pixels covering the image."""
    u = np.linspace(0, width - 1, grid)
    v = np.linspace(0, height - 1, grid)
    grid_px = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    return np.linalg.norm(norm_from_px(grid_px, K), axis=1)


def opencv_k1_from_kappa1(kappa1: float, width: int, height: int, K: np.ndarray,
                          grid: int = 41) -> float:
    """
    Fit the OpenCV/plumb_bob forward model ``x_d = x_i (1 + k1 r_i^2)`` to the paper's model.

    The fit minimises the squared image displacement over a regular grid covering the image
    (so corners count as much as they cover), rather than flipping the sign of kappa1.
    """
    r_dist = _grid_radii_norm(width, height, K, grid)
    r_ideal = r_dist * (1.0 + kappa1 * r_dist**2)
    # minimise sum (r_i (1 + k1 r_i^2) - r_d)^2 over k1: linear least squares
    return float(np.sum(r_ideal**3 * (r_dist - r_ideal)) / np.sum(r_ideal**6))


def kappa1_from_opencv_k1(k1: float, width: int, height: int, K: np.ndarray,
                          grid: int = 41) -> float:
    """Fit the paper's correction model to an OpenCV/plumb_bob ``k1`` (inverse of the above)."""
    r_ideal = _grid_radii_norm(width, height, K, grid)
    r_dist = r_ideal * (1.0 + k1 * r_ideal**2)
    # minimise sum (r_d (1 + kappa1 r_d^2) - r_i)^2 over kappa1
    return float(np.sum(r_dist**3 * (r_ideal - r_dist)) / np.sum(r_dist**6))


def phi_omega_kappa_factors(phi_rad: float, omega_rad: float, kappa_rad: float
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``R_phi`` (about y), ``R_omega`` (x) and ``R_kappa`` (z), the paper's factors."""
    cp, sp = np.cos(phi_rad), np.sin(phi_rad)
    co, so = np.cos(omega_rad), np.sin(omega_rad)
    ck, sk = np.cos(kappa_rad), np.sin(kappa_rad)
    return (np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]]),
            np.array([[1.0, 0.0, 0.0], [0.0, co, -so], [0.0, so, co]]),
            np.array([[ck, -sk, 0.0], [sk, ck, 0.0], [0.0, 0.0, 1.0]]))


def rotation_from_phi_omega_kappa(phi_rad: float, omega_rad: float,
                                  kappa_rad: float) -> np.ndarray:
    """Return ``R_phi(y) R_omega(x) R_kappa(z)`` in the paper's phi-omega-kappa convention."""
    r_phi, r_omega, r_kappa = phi_omega_kappa_factors(phi_rad, omega_rad, kappa_rad)
    return r_phi @ r_omega @ r_kappa


def phi_of_rotations(R: np.ndarray) -> np.ndarray:
    """Return the phi angle (rad) of rotation matrices ``R`` (..., 3, 3), paper convention."""
    return np.arctan2(-R[..., 0, 2], R[..., 2, 2])


def phi_omega_kappa_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_phi_omega_kappa` (valid for |omega| < 90 deg)."""
    omega = float(np.arcsin(np.clip(-R[1, 2], -1.0, 1.0)))
    phi = float(phi_of_rotations(R))
    kappa = float(np.arctan2(R[1, 0], R[1, 1]))
    return phi, omega, kappa


def rotation_about_z(angle_rad: float) -> np.ndarray:
    """Anticlockwise rotation by ``angle_rad`` about z (3x3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def checked_quaternion_xyzw(q_xyzw) -> np.ndarray:
    """Return a ROS quaternion (x, y, z, w) as 4 floats; ValueError unless finite and not 0."""
    q = np.asarray(q_xyzw, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or q @ q < 1e-18:
        raise ValueError(f'quaternion must be 4 finite numbers, not all zero, got {q_xyzw!r}')
    return q


def matrix_from_quaternion_xyzw(q_xyzw) -> np.ndarray:
    """Rotation matrix from a ROS quaternion in (x, y, z, w) order: the one place it is read."""
    return Rotation.from_quat(checked_quaternion_xyzw(q_xyzw)).as_matrix()


def quaternion_xyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    """ROS quaternion (x, y, z, w) from a rotation matrix."""
    return Rotation.from_matrix(R).as_quat()


def tilt_from_nadir_rad(map_from_optical: np.ndarray) -> float:
    """Angle between the camera's optical axis (optical +z) and the ENU nadir (map -z)."""
    axis = map_from_optical[:, 2]
    return float(np.arccos(np.clip(-axis[2] / np.linalg.norm(axis), -1.0, 1.0)))


def photo_relative_rotation(map_from_optical_left: np.ndarray,
                            map_from_optical_right: np.ndarray) -> np.ndarray:
    """
    Rotation of the right camera in the left camera's photogrammetric frame (left_from_right).

    Both inputs are ``map_from_optical``; the result is ``D (L^T R) D`` with ``D`` the
    photo_from_optical flip.
    """
    left_from_right_optical = map_from_optical_left.T @ map_from_optical_right
    return PHOTO_FROM_OPTICAL @ left_from_right_optical @ PHOTO_FROM_OPTICAL
