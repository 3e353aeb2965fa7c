"""
Re-correct the points with the estimate (eq. 2) and re-orient until the trend is gone.

Each pair keeps its matched points and remembers the ``kappa1_applied`` it was last corrected
with. The estimator uses ``phi_j = -2 b_j (kappa1 - kappa1_applied_j)``, which is exact to first
order in ``kappa1 - kappa1_applied``; re-orienting the pairs whose ``kappa1_applied`` lags the
estimate removes the second-order shortfall of the linear formula (2-5 % at 8-21 px,
docs/facts.md). Once the estimate has settled, only the newest pair is oriented per keyframe,
which keeps the latency flat.
"""

import numpy as np

from .conventions import correct_points, rotation_from_phi_omega_kappa
from .orientation import SOLVE_TOLERANCE, solve_relative_orientation, triangulate_depths
from .records import PairData


def image_scale_baseline(left: np.ndarray, right: np.ndarray,
                         rotation: np.ndarray | None = None) -> float:
    """
    Median x-parallax ``x - x'`` (normalized): base / height for the median ground point.

    With ``rotation`` (the right camera's, mapping its rays into the left camera's frame) the
    right points are first turned back into the left camera, so that only the base moves them:
    a fixed wing's photos pitch and yaw by 10-20 deg, which shifts every point by as much as a
    short base does (Seneca strip B: the median parallax of one pair pointed backwards).
    """
    if rotation is not None:
        rays = np.hstack([right, -np.ones((right.shape[0], 1))]) @ rotation.T
        right = rays[:, :2] / -rays[:, 2:]
    return float(np.median(left[:, 0] - right[:, 0]))


def orient_pair(pair: PairData, kappa1_applied: float, focal_px: float,
                robust_scale_px: float, initial: np.ndarray | None = None,
                tolerance: float = SOLVE_TOLERANCE) -> None:
    """
    Correct the pair's points with ``kappa1_applied`` and solve its orientation in place.

    Correct the pair's points with ``kappa1_applied`` (paper convention) and solve its
    relative orientation in place, from ``initial`` (by, bz, phi, omega, kappa), else from
    its orientation so far, else from vertical photography, to ``tolerance``
    (:func:`~radist_ros.core.orientation.solve_relative_orientation`).

    The fixed ``bx`` sets the model's scale (the gauge). A new start measures it, the
    image-scale base with the start's rotation taken out (:func:`image_scale_baseline`); a
    re-orientation of an oriented pair keeps it, since the pair's scale was transferred in it
    (:func:`~radist_ros.core.chaining.scale_transfer`): re-measured at each re-orientation, the
    gauge moved against that scale and the Brighton Beach block by 1.2 px at the corner
    (docs/benchmarks.md).
    """
    left = correct_points(pair.left, kappa1_applied)
    right = correct_points(pair.right, kappa1_applied)
    if initial is None and pair.ro is not None:
        initial, bx = pair.ro.params, pair.ro.bx
    else:
        rotation = None if initial is None else rotation_from_phi_omega_kappa(*initial[2:])
        bx = image_scale_baseline(left, right, rotation)
    pair.ro = solve_relative_orientation(left, right, bx, focal_px=focal_px,
                                         robust_scale_px=robust_scale_px, initial=initial,
                                         tolerance=tolerance)
    pair.kappa1_applied = kappa1_applied
    pair.depth_left, pair.depth_right = triangulate_depths(left, right, pair.ro)


def is_stale(pair: PairData, kappa1: float, tolerance: float, kappa_floor: float) -> bool:
    """
    Tell whether ``pair.kappa1_applied`` differs from ``kappa1`` beyond the tolerance.

    ``kappa_floor`` (the kappa1 of a negligible corner shift) stops endless re-orienting of
    distortion-free pairs whose estimate only wanders in the noise.
    """
    return abs(pair.kappa1_applied - kappa1) > tolerance * max(abs(kappa1), kappa_floor)


def refine(pairs: list[PairData], estimate, focal_px: float, robust_scale_px: float,
           tolerance: float, kappa_floor: float, max_iterations: int):
    """
    Alternate ``estimate(pairs)`` and re-orientation of stale pairs; return (estimate, rounds).

    ``estimate`` returns an object with a ``kappa1`` attribute.
    """
    result = estimate(pairs)
    for rounds in range(max_iterations):
        stale = [p for p in pairs if is_stale(p, result.kappa1, tolerance, kappa_floor)]
        if not stale:
            return result, rounds
        for pair in stale:
            orient_pair(pair, result.kappa1, focal_px, robust_scale_px)
        result = estimate(pairs)
    return result, max_iterations
