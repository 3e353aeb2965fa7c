"""Re-correct the points with the estimate (eq. 2) and re-orient until the trend is gone.

Each pair keeps its matched points and remembers the ``kappa_c`` it was last corrected with.
The estimator uses ``phi_j = -2 b_j (kappa1 - kappa_c_j)``, which is exact to first order in
``kappa1 - kappa_c``; re-orienting the pairs whose ``kappa_c`` lags the estimate removes the
second-order shortfall of the linear formula (2-5 % at 8-21 px, NOTES.md). Once the estimate has
settled, only the newest pair is oriented per keyframe, which keeps the latency flat.
"""

from dataclasses import dataclass

import numpy as np

from .conventions import correct_points
from .estimation import PairObservation
from .orientation import RelativeOrientation, solve_relative_orientation, triangulate_depths


@dataclass
class PairData:
    """One keyframe pair with its points in the aligned photogrammetric frame (see orientation).

    The points are as imaged, after any prior calibration from CameraInfo, before kappa_c.
    """

    strip_id: int
    stamp_left_ns: int
    stamp_right_ns: int
    left: np.ndarray
    right: np.ndarray
    idx_left: np.ndarray
    idx_right: np.ndarray
    pose_angles: tuple[float, float, float] | None
    kappa_c: float = 0.0
    ro: RelativeOrientation | None = None
    depth_left: np.ndarray | None = None
    depth_right: np.ndarray | None = None
    scale: float = 1.0
    index_in_strip: int = 1

    def observation(self) -> PairObservation:
        pose = self.pose_angles or (None, None, None)
        return PairObservation(
            strip_id=self.strip_id, b=self.ro.bx, phi_rad=self.ro.phi_rad,
            phi_std_rad=self.ro.phi_std_rad, bz=self.ro.bz, bz_std=self.ro.bz_std,
            omega_rad=self.ro.omega_rad, kappa_rad=self.ro.kappa_rad, kappa_c=self.kappa_c,
            pose_phi_rad=pose[0], pose_omega_rad=pose[1], pose_kappa_rad=pose[2], by=self.ro.by)


def image_scale_baseline(left: np.ndarray, right: np.ndarray) -> float:
    """Median x-parallax ``x - x'`` (normalized): base / height for the median ground point."""
    return float(np.median(left[:, 0] - right[:, 0]))


def orient_pair(pair: PairData, kappa_c: float, focal_px: float, robust_scale_px: float) -> None:
    """Correct the pair's points with ``kappa_c`` and solve its relative orientation in place."""
    left = correct_points(pair.left, kappa_c)
    right = correct_points(pair.right, kappa_c)
    bx = image_scale_baseline(left, right)
    initial = pair.ro.params if pair.ro is not None else None
    pair.ro = solve_relative_orientation(left, right, bx, focal_px=focal_px,
                                         robust_scale_px=robust_scale_px, initial=initial)
    pair.kappa_c = kappa_c
    pair.depth_left, pair.depth_right = triangulate_depths(left, right, pair.ro)


def is_stale(pair: PairData, kappa1: float, tolerance: float, kappa_floor: float) -> bool:
    """True when ``pair.kappa_c`` differs from ``kappa1`` by more than the tolerance.

    ``kappa_floor`` (the kappa1 of a negligible corner shift) stops endless re-orienting of
    distortion-free pairs whose estimate only wanders in the noise.
    """
    return abs(pair.kappa_c - kappa1) > tolerance * max(abs(kappa1), kappa_floor)


def refine(pairs: list[PairData], estimate, focal_px: float, robust_scale_px: float,
           tolerance: float, kappa_floor: float, max_iterations: int):
    """Alternate ``estimate(pairs)`` and re-orientation of stale pairs; return (estimate, rounds).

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
