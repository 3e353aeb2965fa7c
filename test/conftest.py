"""Shared fixtures: simulated flights written as real rosbag2 files."""

import numpy as np
import pytest

from radist_ros import bagio
from radist_ros.simulate import CAMERA_INFO_TOPIC, IMAGE_TOPIC, POSE_TOPIC, Flight, FlightSpec

SMALL = dict(width=640, height=480, focal_px=550.0, frames=13)


def write_custom_bag(path, flight, image_msg=None, pose_msg=None, with_pose=True,
                     with_images=True, storage='mcap', D=(0.0, 0.0, 0.0, 0.0, 0.0),
                     pose_type=bagio.POSE_TYPES[0]):
    """Write ``flight`` with optional per-message replacements (to inject bad input).

    ``image_msg(i, stamp, gray)`` and ``pose_msg(i, stamp, position, rot)`` return a message;
    ``D`` is the plumb_bob calibration written into every CameraInfo; ``pose_type`` the type
    ``pose_msg`` returns.
    """
    spec = flight.spec
    with bagio.BagWriter(path, storage) as writer:
        if with_pose:
            for i, (stamp, pos, rot) in enumerate(flight.poses()):
                msg = pose_msg(i, stamp, pos, rot) if pose_msg else bagio.pose_msg(stamp, pos, rot)
                writer.write(POSE_TOPIC, pose_type, stamp, msg)
        if with_images:
            for i, (stamp, gray) in enumerate(flight.images()):
                writer.write(CAMERA_INFO_TOPIC, bagio.CAMERA_INFO_TYPE, stamp - 1,
                             bagio.camera_info_msg(stamp - 1, spec.width, spec.height, spec.K,
                                                   D))
                msg = image_msg(i, stamp, gray) if image_msg else bagio.image_msg(stamp, gray)
                writer.write(IMAGE_TOPIC, bagio.IMAGE_TYPE, stamp, msg)
    return path


@pytest.fixture(scope='session')
def small_flight():
    """A quick 640x480 strip with 8 px of corner distortion (paper convention)."""
    return Flight(FlightSpec(corner_px=8.0, seed=5, **SMALL))


@pytest.fixture(scope='session')
def rng():
    return np.random.default_rng(1234)
