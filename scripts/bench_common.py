"""Helpers shared by the benchmark scripts: machine facts and feeding a flight in memory."""

import os
import platform
from datetime import date

import cv2
import numpy as np

from radist_ros.core.conventions import quaternion_xyzw_from_matrix
from radist_ros.core.records import Estimate


def machine() -> str:
    """One line: date, CPU model, cores, Python and library versions."""
    cpu = 'unknown CPU'
    try:
        for line in open('/proc/cpuinfo'):
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    cores = os.cpu_count()
    return (f'{date.today().isoformat()}, {cpu}, {cores} cores, Python '
            f'{platform.python_version()}, numpy {np.__version__}, OpenCV {cv2.__version__}')


def feed_flight(pipeline, flight, on_image=None, events=None):
    """
    Feed a simulated flight's poses and images in time order; return the last Estimate.

    ``on_image(stamp, gray)`` replaces ``pipeline.add_image`` (for timing), if given; every
    event is appended to ``events`` when it is a list.
    """
    poses = list(flight.poses())
    pose_i, last = 0, None
    collected = events if events is not None else []
    for stamp, gray in flight.images():
        while pose_i < len(poses) and poses[pose_i][0] <= stamp + 30_000_000:
            s, position, rot = poses[pose_i]
            collected += pipeline.add_pose(s, position, quaternion_xyzw_from_matrix(rot))
            pose_i += 1
        collected += on_image(stamp, gray) if on_image else pipeline.add_image(stamp, gray)
        if events is None:
            last = next((e for e in reversed(collected) if isinstance(e, Estimate)), last)
            collected.clear()
    collected += pipeline.flush()
    return next((e for e in reversed(collected) if isinstance(e, Estimate)), last)
