"""The pose buffer: interpolation, rejections, bounded memory, the camera mount."""

import numpy as np

from radist_ros.core.conventions import quaternion_xyzw_from_matrix
from radist_ros.core.poses import PoseBuffer

NADIR = np.diag([1.0, -1.0, -1.0])


def q(R):
    return quaternion_xyzw_from_matrix(R)


def test_pose_interpolation_and_rejections():
    buf = PoseBuffer(max_gap_s=0.5)
    rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 deg about z
    assert buf.add(0, [0, 0, 0], q(np.eye(3))) == ''
    assert buf.add(10**8, [1, 0, 0], q(rz)) == ''
    assert buf.add(10**8, [1, 0, 0], q(rz)) == 'old_pose'
    assert buf.add(2 * 10**8, [np.nan, 0, 0], q(rz)) == 'bad_pose'
    assert buf.add(2 * 10**8, [0, 0, 0], [0, 0, 0, 0]) == 'bad_pose'
    mid = buf.at(5 * 10**7)
    assert np.allclose(mid.position_m, [0.5, 0, 0])
    half = np.radians(45)
    assert np.allclose(mid.map_from_optical[:2, 0], [np.cos(half), np.sin(half)])
    assert buf.at(10**9) == 'stale_pose'
    assert PoseBuffer().at(0) == 'no_pose'


def test_pose_buffer_memory_is_bounded():
    buf = PoseBuffer(span_s=2.0)
    for i in range(5000):
        buf.add(i * 20_000_000, [i, 0, 80], q(NADIR))
    assert len(buf) == 101  # 2 s at 50 Hz, both ends


def test_mount_composes_camera_in_pose_frame():
    # a body frame (FLU) whose camera looks down: body_from_optical maps optical z to body -z
    body_from_optical = np.array([[0.0, -1, 0], [-1, 0, 0], [0, 0, -1]])
    buf = PoseBuffer(mount_xyzw=q(body_from_optical), mount_xyz_m=[0.1, 0, -0.05])
    buf.add(0, [0, 0, 80], q(np.eye(3)))
    pose = buf.at(0)
    assert np.allclose(pose.map_from_optical[:, 2], [0, 0, -1])
    assert np.allclose(pose.position_m, [0.1, 0, 79.95])
