"""
Shared fixtures and the one table of test tolerances.

Bags are written by the product's own writer (:func:`radist_ros.offline.simulate.
write_flight_bag`), real rosbag2 / ROS 1 files; tests that inject bad input pass it message
hooks. Tests under ``test/ros/`` are marked ``ros``, the end-to-end ones ``slow``; ``make check``
runs the rest.
"""

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest

from radist_ros.core.conventions import rotation_from_phi_omega_kappa
from radist_ros.offline.simulate import Flight, FlightSpec

SMALL = dict(width=640, height=480, focal_px=550.0, frames=13)
ROOT = Path(__file__).resolve().parents[1]  # the repository
DATA = ROOT.parent / 'shared' / 'data'  # real surveys beside it, absent on a bare clone

# Tolerances, each with the claim it stands for. Relative errors are |kappa1 - truth| / truth.
TOL = {
    'strip_rel': 0.05,          # one default strip (replay or live) against the truth
    'degraded_rel': 0.10,       # a strip the method is not made for: attitude dropped, r^5 lens
    'gap_rel': 0.15,            # the small strip with a keyframe lost (blank, undecodable)
    'truncated_rel': 0.25,      # the small strip cut off at 80 %: two or three pairs left
    'wander_rel': 0.05,         # 5 px strip under 1 deg wander and 3 deg published error
    'lawnmower_strip_rel': 0.10,  # one strip of the two-strip lawnmower on its own
    'bag_round_trip': 1e-12,    # a float written into a results bag and read back
    'sigma_cover': 2.0,         # the error lies within this many of the stated sigmas
    'live_vs_replay': 1e-9,     # the node and a replay of the same frames agree (kappa1)
    'mount_rel': 1e-6,          # body pose + mount == camera pose (kappa1)
    'geometry': 1e-9,           # closed forms and round trips in normalized units
    'orientation_exact': 1e-6,  # relative orientation of exact, distortion-free points
    'orientation_noisy': 5e-4,  # the same with 0.2 px of noise on 800 points (scatter 1e-4)
    'eq9_rel': 0.05,            # phi' = -2 b kappa1, b_z = -b^2 kappa1 to first order
    'table2_rel': 5e-4,         # Duan Table II to four significant digits
    'bz_wander_rel': 0.01,      # the b_z fit over exact geometry with 1 deg of wander
    'opencv_px': 0.05,          # fitted OpenCV k1 against cv2 over the image, px
    'round_trip': 1e-13,        # correct(distort(x)) in normalized units
    'linear_exact': 1e-15,      # eq. (6) on parallaxes made by its own linear model eq. (5)
    'eq6_first_order': 2e-5,    # eq. (6) on exact parallaxes: first order, O(param^2) off
    'first_order_k1_rel': 0.15,  # OpenCV k1 ~ -kappa1 to first order only
    'model_fit_rel': 0.02,      # kappa1 -> OpenCV k1 -> kappa1 through two model fits
    'scale_transfer_rel': 1e-4,  # cumulative b_x ratio of an exact strip, rough ground
    'distortion_shows_rad': 1e-4,  # the angles of a distorted pair differ at least this much
    'bz_tilt_kappa1': 2e-4,     # a distortion-free wandering strip: the tilt is not kappa1
    'angle_deg': 1e-6,          # simulated tilts against their closed form
    'noise_std_rel': 0.5,       # the std of a slowly varying noise over one short flight
    'gps_noise_m': 1.0,         # the simulated 1 m GPS noise
    'texture_rel': 0.05,        # texture contrast scaling (clipping at 0 and 255)
    'enu_m': 1e-6,              # ENU closed forms, m
    'enu_mm': 1e-3,             # ENU of a written photo (EXIF rationals), m
    'enu_rel': 1e-6,            # an arc of the meridian against its closed form
    'rotation_deg_rounding': 1e-6,  # image-top direction of a gimbal rotation
    'exif_deg': 1e-7,           # EXIF degrees-minutes-seconds rationals
    'map_m': 0.5,               # the report map's image centres against the truth, m
    'bz_first_order_rel': 2e-3,  # the b_z fit is first order in the accumulated angle
    'exif_position_rel': 2e-3,  # 10 m steps through EXIF degrees-minutes-seconds
    'adjustment_exact_rel': 1e-3,  # the adjustment of exact points (solver tolerance)
    'closed_jacobian_rel': 2e-6,  # closed form vs central differences (intrinsics: forward)
    'klt_median_px': 0.02,      # a Lanczos-resampled image motion tracked by LK (resampling error)
    'klt_max_px': 0.06,         # ... the worst point of it
    'klt_rotated_px': 0.08,     # median under 1 deg of roll: LK's window only translates
}


def project_pair(ground, bx, params):
    """Exact photogrammetric image points of ground points (left camera at origin, looking -z)."""
    by, bz, phi, omega, kappa = params
    left = ground[:, :2] / -ground[:, 2:3]
    R = rotation_from_phi_omega_kappa(phi, omega, kappa)
    local = (ground - np.array([bx, by, bz])) @ R  # R^T (X - B)
    right = local[:, :2] / -local[:, 2:3]
    return left, right


def random_ground(rng, n, bx):
    xy = rng.uniform([-0.5 + bx, -0.45], [0.5, 0.45], (n, 2))
    z = -1.0 + rng.uniform(-0.05, 0.05, (n, 1))
    return np.hstack([xy * -z, z])


def svg_texts(svg: bytes) -> list[str]:
    """Return the text of an SVG's text elements; fails unless it parses as an SVG."""
    namespace = '{http://www.w3.org/2000/svg}'
    root = ElementTree.fromstring(svg)
    assert root.tag == f'{namespace}svg'
    return [''.join(t.itertext()) for t in root.iter(f'{namespace}text')]


@pytest.fixture(scope='session')
def small_flight():
    """Simulate a quick 640x480 strip with 8 px of corner distortion (paper convention)."""
    return Flight(FlightSpec(corner_px=8.0, seed=5, **SMALL))


def pytest_collection_modifyitems(items):
    """Everything under ``test/ros/`` needs the ROS 2 wheels and radist_msgs: marked ``ros``."""
    ros_dir = Path(__file__).parent / 'ros'
    for item in items:
        if ros_dir in Path(item.fspath).parents:
            item.add_marker(pytest.mark.ros)
