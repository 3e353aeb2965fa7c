"""
Plain records of the core: inputs, intermediate pairs and the events the pipeline emits.

Behaviour lives elsewhere; these hold values. Stamps are int nanoseconds; baselines are
normalized (f = 1, base / height); angles are radians; kappa1 values are in the paper's
convention (:data:`radist_ros.core.conventions.CONVENTIONS`). The ROS and bag adapters
translate the events (:class:`Rejection`, :class:`PairRecord`, :class:`Estimate`) to messages.
"""

from dataclasses import asdict, dataclass, field

import numpy as np

from .conventions import kappa1_from_opencv_k1


@dataclass(frozen=True)
class Camera:
    """
    Image size, pinhole matrix K and a prior plumb_bob calibration D.

    Image size (px), pinhole matrix K (px) and a prior plumb_bob calibration D (OpenCV k1,
    k2, p1, p2, k3; zeros when the camera is uncalibrated).
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))

    @property
    def has_prior(self) -> bool:
        return bool(np.any(np.asarray(self.D) != 0))

    def prior_kappa1(self) -> float:
        """Return the prior's k1 expressed in the paper's convention (fitted over the image)."""
        if not self.has_prior:
            return 0.0
        return kappa1_from_opencv_k1(float(self.D[0]), self.width, self.height, self.K)


@dataclass(frozen=True)
class RelativeOrientation:
    """Result of one pair: baseline in normalized units (base / height), angles in radians."""

    bx: float
    by: float
    bz: float
    phi_rad: float
    omega_rad: float
    kappa_rad: float
    inliers: int
    residual_rms_px: float
    phi_std_rad: float
    bz_std: float
    converged: bool

    @property
    def params(self) -> np.ndarray:
        """(by, bz, phi, omega, kappa): the solved unknowns."""
        return np.array([self.by, self.bz, self.phi_rad, self.omega_rad, self.kappa_rad])


@dataclass
class PairObservation:
    """What the estimator needs from one oriented pair (angles in rad, lengths normalized)."""

    strip_id: int
    b: float                 # image-scale baseline of the pair (its bx), base / height
    phi_rad: float           # relative phi after correcting the points with kappa1_applied
    phi_std_rad: float
    bz: float                # relative b_z (pair model units) after the same correction
    bz_std: float
    omega_rad: float
    kappa_rad: float
    kappa1_applied: float = 0.0  # kappa1 (paper convention) the points were corrected with
    pose_phi_rad: float | None = None     # same angles from the pose topic, if any
    pose_omega_rad: float | None = None
    pose_kappa_rad: float | None = None
    by: float = 0.0          # relative b_y, same units as bz
    pose_heights_m: tuple[float, float] | None = None  # pose z (up) of left and right, m
    pose_base_m: float | None = None  # distance between the two pose positions, m


@dataclass(frozen=True)
class SideMatch:
    """
    Matches of a keyframe with one of another strip whose footprint it overlaps.

    Parallel strips of a survey see the same ground from the side (60 % side overlap): these
    matches tie the strips into one block for the adjustment. ``own`` / ``other`` are the
    points as imaged (normalized, prior calibration removed), each aligned in its own
    strip's frame (:func:`~radist_ros.core.orientation.align_points`), ``idx_*`` index the two
    keyframes' keypoints as :class:`PairData`'s do.
    """

    own_stamp_ns: int
    other_stamp_ns: int
    idx_own: np.ndarray
    idx_other: np.ndarray
    own: np.ndarray
    other: np.ndarray


@dataclass
class PairData:
    """
    One keyframe pair with its points in the aligned photogrammetric frame.

    One keyframe pair with its points in the aligned photogrammetric frame (see
    :mod:`radist_ros.core.orientation`), as the window keeps it.

    ``left`` / ``right`` are the points as imaged, after any prior calibration from CameraInfo
    and before ``kappa1_applied``; ``idx_*`` index the keyframes' keypoints (tie points of
    three keyframes share them); ``pose_angles`` are (phi, omega, kappa) of the pose topic's
    relative rotation in the same frame; ``pose_heights_m`` the pose z (up, m, any origin) of
    the left and right cameras and ``pose_base_m`` the distance between them (m), when the
    pair has poses; ``scale`` carries the strip's model scale.
    ``skip_*`` are matches of the keyframe before ``left``'s with ``right``'s (indices into
    their keypoints, points as imaged in the same frame), when the pipeline made them: they
    tie three keyframes together for the adjustment. ``side`` holds the matches of the pair's
    new keyframes with keyframes of earlier strips beside them (:class:`SideMatch`).
    """

    strip_id: int
    stamp_left_ns: int
    stamp_right_ns: int
    left: np.ndarray
    right: np.ndarray
    idx_left: np.ndarray
    idx_right: np.ndarray
    pose_angles: tuple[float, float, float] | None
    kappa1_applied: float = 0.0
    ro: RelativeOrientation | None = None
    depth_left: np.ndarray | None = None
    depth_right: np.ndarray | None = None
    scale: float = 1.0
    index_in_strip: int = 1
    skip_idx_left: np.ndarray | None = None
    skip_idx_right: np.ndarray | None = None
    skip_left: np.ndarray | None = None
    skip_right: np.ndarray | None = None
    pose_heights_m: tuple[float, float] | None = None
    pose_base_m: float | None = None
    side: tuple[SideMatch, ...] = ()

    def observation(self) -> PairObservation:
        pose = self.pose_angles or (None, None, None)
        return PairObservation(
            strip_id=self.strip_id, b=self.ro.bx, phi_rad=self.ro.phi_rad,
            phi_std_rad=self.ro.phi_std_rad, bz=self.ro.bz, bz_std=self.ro.bz_std,
            omega_rad=self.ro.omega_rad, kappa_rad=self.ro.kappa_rad,
            kappa1_applied=self.kappa1_applied, pose_phi_rad=pose[0], pose_omega_rad=pose[1],
            pose_kappa_rad=pose[2], by=self.ro.by, pose_heights_m=self.pose_heights_m,
            pose_base_m=self.pose_base_m)


@dataclass(frozen=True)
class Rejection:
    """A frame the pipeline did not use, and why (a short reason key, see README)."""

    stamp_ns: int
    reason: str


@dataclass(frozen=True)
class PairRecord:
    """
    One oriented keyframe pair and the strip's continuous orientation up to its right image.

    ``b*`` are normalized (base / height of the strip's first pair), angles in radians;
    ``cum_*`` are the right camera's values relative to the strip's first image.
    """

    stamp_left_ns: int
    stamp_right_ns: int
    strip_id: int
    index_in_strip: int
    bx: float
    by: float
    bz: float
    phi_rad: float
    omega_rad: float
    kappa_rad: float
    inliers: int
    residual_rms_px: float
    kappa1_applied: float
    cum_bx: float
    cum_bz: float
    cum_phi_rad: float

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class LensChangeRecord:
    """
    A lens change found in flight (:mod:`radist_ros.core.change`).

    At keyframe ``stamp_ns`` the test alarmed; the change lies between the keyframes ``before_ns``
    and ``after_ns`` and the window restarted at ``after_ns``. kappa1 in the paper convention,
    per-pair means; the corner values are px at the farthest image corner (positive = barrel).
    """

    stamp_ns: int
    before_ns: int
    after_ns: int
    kappa1_before: float
    kappa1_after: float
    corner_before_px: float
    corner_after_px: float
    statistic: float

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Estimate:
    """
    kappa1 over a window of pairs, with its uncertainty, the method and the verdict.

    ``test_passed`` is the detection test of this window alone; ``detected`` is the flag after
    the hysteresis of the running window (the same as ``test_passed`` for a window estimated
    on its own, e.g. one strip after a replay).
    """

    stamp_ns: int
    kappa1: float
    kappa1_std: float
    kappa1_phi: float
    kappa1_phi_std: float
    kappa1_bz: float
    kappa1_bz_std: float
    k1_opencv: float
    corner_distortion_px: float
    corner_distortion_std_px: float
    method: str
    attitude_reason: str
    pairs_in_window: int
    frames_in_window: int
    phi_slope: float
    p_value: float
    trend_r2: float
    bz_agrees: bool
    test_passed: bool
    test_failed: tuple[str, ...]
    detected: bool
    prior_kappa1: float
    kappa1_total: float
    altitude_reason: str = ''  # why the pose altitude was or was not the b_z reference

    def as_dict(self) -> dict:
        d = asdict(self)
        d['test_failed'] = list(self.test_failed)
        return d
