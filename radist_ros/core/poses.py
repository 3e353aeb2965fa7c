"""
A bounded buffer of camera poses, interpolated to image stamps.

Poses are ``map_from_pose`` (ENU map, REP-103). The camera optical frame sits in the pose frame
at the mount (rotation + lever arm), so ``map_from_optical = map_from_pose @ pose_from_optical``.
Stamps are int nanoseconds.
"""

from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .conventions import checked_quaternion_xyzw, matrix_from_quaternion_xyzw


@dataclass(frozen=True)
class CameraPose:
    """
    Camera optical centre (m, map frame) and ``map_from_optical`` rotation.

    With ``attitude_known`` false the rotation is a placeholder (nadir or whatever the source
    wrote) and nothing may rest on it.
    """

    position_m: np.ndarray
    map_from_optical: np.ndarray
    attitude_known: bool = True
    attitude_sigma_deg: float | None = None  # stated by the pose topic (None: not stated)


class PoseBuffer:
    """
    Keeps the last ``span_s`` seconds of poses; rejects NaN and out-of-order poses.

    Poses are kept as they came (position, quaternion) and turned into camera poses only where
    an image asks: a 100 Hz pose topic would otherwise pay a rotation matrix for every message
    (15000 of them, 0.6 s of a 301-image replay) to use one in fifty.
    """

    def __init__(self, span_s: float = 30.0, max_gap_s: float = 0.5,
                 mount_xyzw=(0.0, 0.0, 0.0, 1.0), mount_xyz_m=(0.0, 0.0, 0.0)):
        self.span_ns = int(span_s * 1e9)
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.pose_from_optical = matrix_from_quaternion_xyzw(mount_xyzw)
        self.mount_xyz_m = np.asarray(mount_xyz_m, float)
        self._stamps: deque[int] = deque()
        self._positions: deque[np.ndarray] = deque()  # of the pose frame, map frame (m)
        self._quaternions: deque[np.ndarray] = deque()  # map_from_pose, (x, y, z, w)
        self._known: deque[bool] = deque()
        self._sigma_deg: deque[float | None] = deque()

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, position_m, quaternion_xyzw, attitude_known: bool = True,
            attitude_sigma_deg: float | None = None) -> str:
        """Insert one pose; return '' or the reason it was refused ('bad_pose', 'old_pose')."""
        position = np.asarray(position_m, float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            return 'bad_pose'
        try:
            quaternion = checked_quaternion_xyzw(quaternion_xyzw)
        except ValueError:
            return 'bad_pose'
        if self._stamps and stamp_ns <= self._stamps[-1]:
            return 'old_pose'
        self._stamps.append(int(stamp_ns))
        self._positions.append(position)
        self._quaternions.append(quaternion)
        self._known.append(bool(attitude_known))
        self._sigma_deg.append(attitude_sigma_deg)
        while self._stamps and self._stamps[-1] - self._stamps[0] > self.span_ns:
            self._stamps.popleft()
            self._positions.popleft()
            self._quaternions.popleft()
            self._known.popleft()
            self._sigma_deg.popleft()
        return ''

    def covers(self, stamp_ns: int) -> bool:
        """Tell whether a pose at or after ``stamp_ns`` has arrived (interpolation possible)."""
        return bool(self._stamps) and self._stamps[-1] >= stamp_ns

    def at(self, stamp_ns: int) -> CameraPose | str:
        """Interpolated camera pose at ``stamp_ns``, or the reason there is none."""
        if not self._stamps:
            return 'no_pose'
        stamps = self._stamps
        i = bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            return CameraPose(*self._camera(i), self._known[i], self._sigma_deg[i])
        if i == 0 or i == len(stamps):
            nearest = 0 if i == 0 else len(stamps) - 1
            if abs(stamps[nearest] - stamp_ns) > self.max_gap_ns:
                return 'stale_pose'
            return CameraPose(*self._camera(nearest), self._known[nearest],
                              self._sigma_deg[nearest])
        t0, t1 = stamps[i - 1], stamps[i]
        if t1 - t0 > self.max_gap_ns:
            return 'stale_pose'
        alpha = (stamp_ns - t0) / (t1 - t0)
        (p0, r0), (p1, r1) = self._camera(i - 1), self._camera(i)
        p = (1 - alpha) * p0 + alpha * p1
        delta = Rotation.from_matrix(r0.T @ r1).as_rotvec()
        rot = r0 @ Rotation.from_rotvec(alpha * delta).as_matrix()
        stated = [s for s in (self._sigma_deg[i - 1], self._sigma_deg[i]) if s is not None]
        return CameraPose(p, rot, self._known[i - 1] and self._known[i],
                          max(stated) if stated else None)

    def _camera(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Return pose ``i``'s optical centre (m) and ``map_from_optical``, through the mount."""
        map_from_pose = matrix_from_quaternion_xyzw(self._quaternions[i])
        return (self._positions[i] + map_from_pose @ self.mount_xyz_m,
                map_from_pose @ self.pose_from_optical)
