"""
Keyframe selection: near-vertical frames, spaced for a forward overlap, in straight strips.

Overlap is predicted from the pose: the camera displacement since the last keyframe, expressed in
that keyframe's optical frame and divided by the height above ground, is the image shift in
normalized units; the footprint is the image's chord through the principal point along it.

The height above ground comes from the images once a pair is oriented: its image-scale baseline
``b_x`` (base / height) and the pose baseline ``B`` in metres give ``H = B / b_x``
(:meth:`KeyframeSelector.observe_height`). Until then it is the pose's ``z`` above
``ground_altitude_m``, when that is positive; a pose frame whose origin is anywhere (VIO odometry
starting at the camera, GPS altitude above the ellipsoid) then only delays the first estimate of
the height, it loses no frame: with no height at all, overlap is not predicted and the pipeline
measures it on the images.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from .conventions import tilt_from_nadir_rad
from .poses import CameraPose

HEIGHT_PAIRS = 5  # pairs whose H = B / b_x give the height: a few, as the terrain changes


@dataclass(frozen=True)
class KeyframeDecision:
    """
    ``action`` is 'keyframe', 'skip' (too close to the last one) or 'reject' (``reason``).

    A new strip is asked for by ``reason`` 'heading' (the flight direction turned), 'yaw' (the
    pose's camera yaw turned) or 'gap' (overlap below ``min_overlap``). The last two rest on
    the pose attitude, which real flights publish degrees off, so the pipeline lets the images
    decide them (:meth:`radist_ros.core.pipeline.Pipeline`).
    """

    action: str
    reason: str = ''
    new_strip: bool = False
    overlap: float = float('nan')


def chord_norm(direction_xy: np.ndarray, width: int, height: int, K: np.ndarray) -> float:
    """
    Return the length of the image's chord through the principal point along a direction.

    Length (normalized units) of the image's chord through the principal point along a
    unit direction of the image plane (optical x right, y down).
    """
    dx, dy = np.abs(direction_xy)
    half_w = min(K[0, 2], width - 1 - K[0, 2]) / K[0, 0]
    half_h = min(K[1, 2], height - 1 - K[1, 2]) / K[1, 1]
    along_x = half_w / dx if dx > 1e-12 else np.inf
    along_y = half_h / dy if dy > 1e-12 else np.inf
    return float(2.0 * min(along_x, along_y))


def forward_overlap(displacement_m: np.ndarray, reference: CameraPose, height_m: float,
                    width: int, height: int, K: np.ndarray) -> float:
    """Predicted overlap (1 - shift / chord) of a camera displaced from ``reference``."""
    d_cam = reference.map_from_optical.T @ displacement_m
    shift = np.linalg.norm(d_cam[:2]) / height_m
    if shift < 1e-12:
        return 1.0
    return 1.0 - shift / chord_norm(d_cam[:2] / np.linalg.norm(d_cam[:2]), width, height, K)


def _yaw_axis(pose: CameraPose) -> np.ndarray:
    x_axis = pose.map_from_optical[:2, 0]
    return x_axis / max(np.linalg.norm(x_axis), 1e-12)


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


class KeyframeSelector:
    """Decides per frame; remembers the last keyframe and the direction of the current strip."""

    def __init__(self, width: int, height: int, K: np.ndarray, max_tilt_deg: float,
                 target_overlap: float, min_overlap: float, max_heading_change_deg: float,
                 ground_altitude_m: float):
        self.width, self.height, self.K = width, height, K
        self.max_tilt_deg = max_tilt_deg
        self.target_overlap, self.min_overlap = target_overlap, min_overlap
        self.max_heading_change_deg = max_heading_change_deg
        self.ground_altitude_m = ground_altitude_m
        self._heights_m: deque[float] = deque(maxlen=HEIGHT_PAIRS)
        self.last: CameraPose | None = None
        self._strip_first: CameraPose | None = None
        self._strip_direction: np.ndarray | None = None

    def decide(self, pose: CameraPose, tilt_margin_deg: float = 0.0) -> KeyframeDecision:
        """
        Classify one frame by its pose; does not change state (see :meth:`accept`).

        ``tilt_margin_deg`` widens the tilt gate by the pose attitude's own error, when the
        images have shown it to be worse than stated (the published tilt is then that uncertain).
        """
        if pose.attitude_known and np.degrees(tilt_from_nadir_rad(pose.map_from_optical)) > \
                self.max_tilt_deg + tilt_margin_deg:
            return KeyframeDecision('reject', 'tilt')
        if self.last is None:
            return KeyframeDecision('keyframe', new_strip=True)
        if pose.attitude_known and self._strip_first.attitude_known and \
                _angle_between(_yaw_axis(pose), _yaw_axis(self._strip_first)) > \
                self.max_heading_change_deg:
            return KeyframeDecision('keyframe', 'yaw', new_strip=True)
        displacement = pose.position_m - self.last.position_m
        height_m = self.height_m(pose)
        if height_m is None:  # measured on the images instead (see the module docstring)
            return KeyframeDecision('keyframe', 'unknown_height')
        overlap = forward_overlap(displacement, self.last, height_m, self.width, self.height,
                                  self.K)
        if overlap > self.target_overlap + 1e-3:
            return KeyframeDecision('skip', 'overlap', overlap=overlap)
        if overlap < self.min_overlap:
            return KeyframeDecision('keyframe', 'gap', new_strip=True, overlap=overlap)
        if self._strip_direction is not None:
            travel = displacement[:2] / max(np.linalg.norm(displacement[:2]), 1e-12)
            if _angle_between(travel, self._strip_direction) > self.max_heading_change_deg:
                return KeyframeDecision('keyframe', 'heading', new_strip=True, overlap=overlap)
        return KeyframeDecision('keyframe', overlap=overlap)

    def height_m(self, pose: CameraPose) -> float | None:
        """
        Return the height above ground (m).

        From the images when a pair has given it, else from the pose above ``ground_altitude_m``
        when positive, else unknown (None).
        """
        if self._heights_m:
            return float(np.median(self._heights_m))
        height = float(pose.position_m[2] - self.ground_altitude_m)
        return height if height > 0 else None

    def observe_height(self, pose_baseline_m: float, image_baseline: float) -> None:
        """
        Take ``H = B / b_x`` from an oriented pair (B in m, b_x = base / height).

        The height used is the median of the last :data:`HEIGHT_PAIRS` pairs (GPS noise on B).
        """
        if pose_baseline_m > 0 and image_baseline > 0:
            self._heights_m.append(pose_baseline_m / image_baseline)

    def accept(self, pose: CameraPose, new_strip: bool) -> None:
        """Record ``pose`` as the newest keyframe (of a new strip if ``new_strip``)."""
        if new_strip or self.last is None:
            self._strip_first, self._strip_direction = pose, None
        elif self._strip_direction is None:
            travel = pose.position_m[:2] - self._strip_first.position_m[:2]
            self._strip_direction = travel / max(np.linalg.norm(travel), 1e-12)
        self.last = pose

    def reset(self) -> None:
        self.last = self._strip_first = self._strip_direction = None
        self._heights_m.clear()
