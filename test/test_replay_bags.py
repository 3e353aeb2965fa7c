"""Simulated strips written as real bags (every storage, every image encoding) and replayed."""

import csv
import json

import numpy as np
import pytest

from rosbags.highlevel import AnyReader

from radist_ros import bagio
from radist_ros.cli import main
from radist_ros.conventions import (
    corner_radius_norm, kappa1_from_corner_px, quaternion_xyzw_from_matrix)
from radist_ros.params import make_params
from radist_ros.pipeline import Camera, Pipeline
from radist_ros.records import Estimate, Rejection
from radist_ros.simulate import Flight, FlightSpec, write_flight_bag

from conftest import SMALL


@pytest.fixture(scope='module')
def default_truth():
    return Flight(FlightSpec(corner_px=15.0, seed=11)).truth()['kappa1']


CASES = ([('mcap', 'mono8'), ('sqlite3', 'jpeg'), ('ros1', 'mono8'), ('ros1', 'png')]
         + [('mcap', enc) for enc in bagio.IMAGE_ENCODINGS[1:] + bagio.COMPRESSED_FORMATS])


@pytest.mark.parametrize('storage,encoding', CASES)
def test_default_strip_within_5_percent(tmp_path, capsys, storage, encoding, default_truth):
    bag = tmp_path / ('flight.bag' if storage == 'ros1' else 'flight')
    args = ['simulate', '--out', str(bag), '--corner-px', '15', '--seed', '11',
            '--storage', storage, '--encoding', encoding]
    assert main(args) == 0
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--quiet']) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['kappa1'] == pytest.approx(default_truth, rel=0.05)
    assert summary['detected'] is True
    assert summary['k1_opencv'] < 0  # barrel in OpenCV's forward convention
    assert summary['frames_used'] == 13 and summary['frames_rejected'] == {}
    assert abs(summary['kappa1'] - default_truth) < 3 * summary['kappa1_std']
    out = capsys.readouterr().out
    assert 'truth:' in out and 'kappa1 =' in out
    with open(tmp_path / 'out' / 'estimates.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 and [int(r['index_in_strip']) for r in rows] == list(range(1, 13))
    assert float(rows[-1]['kappa1']) == pytest.approx(summary['kappa1'])
    assert float(rows[-1]['cum_bx']) > 11 * float(rows[0]['bx'])  # the chained strip
    assert main(['inspect', str(bag)]) == 0
    out = capsys.readouterr().out
    assert 'replay would use: image /camera/image_raw' in out and '50.0' in out
    with AnyReader([bag]) as reader:  # the encoding and the storage are what was asked for
        conn = next(c for c in reader.connections if 'image_raw' in c.topic)
        msg = reader.deserialize(next(reader.messages([conn]))[2], conn.msgtype)
        assert getattr(msg, 'encoding', None) or msg.format == encoding
        if hasattr(msg, 'encoding'):
            assert msg.encoding == encoding
        if storage == 'ros1':
            info = next(c for c in reader.connections if c.topic == '/camera/camera_info')
            assert 'float64[9] K' in info.msgdef.data  # a real Noetic definition


def test_distortion_free_strip_is_not_detected(tmp_path):
    bag = tmp_path / 'flat'
    assert main(['simulate', '--out', str(bag), '--corner-px', '0', '--seed', '12',
                 '--frames', '17', '--heading-deg', '90']) == 0
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out')]) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['detected'] is False
    assert abs(summary['corner_distortion_px']) < 1.0


def test_bad_attitude_is_dropped_with_reason(tmp_path, small_flight):
    spec = FlightSpec(corner_px=8.0, seed=6, attitude_error_deg=3.0, attitude_noise_deg=0.05,
                      width=640, height=480, focal_px=550.0, frames=13)
    flight = Flight(spec)
    write_flight_bag(flight, tmp_path / 'bag')
    assert main(['replay', str(tmp_path / 'bag'), '--out', str(tmp_path / 'out')]) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['method'] == 'phi_trend+bz_trend/straight_flight'
    assert 'disagrees' in summary['last_estimate']['attitude_reason']
    assert summary['kappa1'] == pytest.approx(flight.kappa1, rel=0.1)


def run_in_memory(spec):
    """Feed a simulated flight to a default Pipeline without a bag: (flight, events)."""
    flight = Flight(spec)
    pipe = Pipeline(make_params(), Camera(spec.width, spec.height, spec.K))
    events = []
    for stamp, position, rot in flight.poses():
        events += pipe.add_pose(stamp, position, quaternion_xyzw_from_matrix(rot))
    for stamp, gray in flight.images():
        events += pipe.add_image(stamp, gray)
    return flight, events + pipe.flush()


def test_false_orientation_of_a_pair_is_rejected():
    """Seed 30, heading 45, 1 deg wander: one pair solves to the mirror orientation of the
    near-planar ground (9.9 deg relative tilt where the cameras tilt ~4 deg together). Kept,
    it sank the attitude check and put kappa1 55 % off; rejected, the estimate is within 10 %."""
    flight, events = run_in_memory(FlightSpec(corner_px=10.0, heading_deg=45.0,
                                              attitude_noise_deg=1.0, attitude_error_deg=0.05,
                                              seed=30))
    rejected = [e.reason for e in events if isinstance(e, Rejection)]
    assert rejected == ['implausible_orientation']
    last = [e for e in events if isinstance(e, Estimate)][-1]
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=0.1)
    assert last.method == 'phi_trend+bz_trend/attitude_reference' and last.detected


@pytest.mark.parametrize('corner_px,seed', [(5.0, 41), (5.0, 42), (0.0, 43)])
def test_wandering_badly_published_attitude(corner_px, seed):
    """1 deg of real wander, published 3 deg off: the attitude is dropped and the phi trend
    drowns in the wander (std 30-80 % of a 5 px signal), but the chained b_z
    cancels the real rotations, so 5 px is found within 5 % and 0 px is not flagged."""
    spec = FlightSpec(corner_px=corner_px, attitude_noise_deg=1.0, attitude_error_deg=3.0,
                      seed=seed, **dict(SMALL, frames=17))   # 6-7 pairs
    flight, events = run_in_memory(spec)
    last = [e for e in events if isinstance(e, Estimate)][-1]
    assert last.method == 'phi_trend+bz_trend/straight_flight'
    five_px = kappa1_from_corner_px(5.0, spec.width, spec.height, spec.K)
    assert last.kappa1_phi_std > 0.2 * five_px
    assert last.kappa1_bz_std < 0.05 * five_px
    assert abs(last.kappa1 - flight.kappa1) < 2 * last.kappa1_std
    if corner_px:
        assert last.kappa1 == pytest.approx(flight.kappa1, rel=0.05) and last.detected
    else:
        assert abs(last.corner_distortion_px) < 0.5 and not last.detected


def test_lens_of_r5_only_keeps_the_trends_together():
    """A 15 px corner made wholly of an r^5 term, which the kappa1 model lacks: the phi and b_z
    trends still agree (so the Brighton disagreement is not explained by the lens shape) and
    the corner comes out within 10 %."""
    base = FlightSpec(seed=44, **dict(SMALL, frames=17))
    r_c = corner_radius_norm(base.width, base.height, base.K)
    spec = FlightSpec(seed=44, kappa1=0.0, kappa2=15.0 / base.focal_px / r_c**5,
                      **dict(SMALL, frames=17))
    flight, events = run_in_memory(spec)
    assert flight.truth()['corner_distortion_px'] == pytest.approx(15.0)
    last = [e for e in events if isinstance(e, Estimate)][-1]
    assert abs(last.kappa1_phi - last.kappa1_bz) < 3 * np.hypot(last.kappa1_phi_std,
                                                                last.kappa1_bz_std)
    assert last.corner_distortion_px == pytest.approx(15.0, rel=0.1) and last.detected


@pytest.mark.parametrize('pose_type', ['geometry_msgs/msg/PoseWithCovarianceStamped',
                                       'nav_msgs/msg/Odometry'])
def test_replay_body_pose_types_with_the_px4_mount(tmp_path, small_flight, pose_type):
    """base_link poses (FLU in ENU) with the README's PX4 nadir mount in the parameter file give
    the same estimate as the camera-frame PoseStamped bag of the same flight."""
    from conftest import write_custom_bag
    from radist_ros.conventions import matrix_from_quaternion_xyzw

    mount = [0.70710678, -0.70710678, 0.0, 0.0]
    body_from_optical = matrix_from_quaternion_xyzw(mount)
    t = bagio.TYPESTORE.types

    def body_pose(i, stamp, position, rot):
        pose = bagio.pose_msg(stamp, position, rot @ body_from_optical.T)
        cov = t['geometry_msgs/msg/PoseWithCovariance'](pose=pose.pose, covariance=np.zeros(36))
        if pose_type.endswith('PoseWithCovarianceStamped'):
            return t[pose_type](header=pose.header, pose=cov)
        zero = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
        return t[pose_type](header=pose.header, child_frame_id='base_link', pose=cov,
                            twist=t['geometry_msgs/msg/TwistWithCovariance'](
                                twist=t['geometry_msgs/msg/Twist'](linear=zero, angular=zero),
                                covariance=np.zeros(36)))

    reference = write_custom_bag(tmp_path / 'camera_pose', small_flight)
    bag = write_custom_bag(tmp_path / 'body_pose', small_flight, pose_msg=body_pose,
                           pose_type=pose_type)
    params = tmp_path / 'px4.yaml'
    params.write_text('/**:\n  ros__parameters:\n    mount_xyzw: [0.70710678, -0.70710678, 0.0, '
                      '0.0]\n')
    assert main(['replay', str(reference), '--out', str(tmp_path / 'ref'), '--quiet']) == 0
    assert main(['replay', str(bag), '--params', str(params), '--out', str(tmp_path / 'out'),
                 '--quiet']) == 0
    ref = json.loads((tmp_path / 'ref' / 'summary.json').read_text())
    got = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert got['kappa1'] == pytest.approx(ref['kappa1'], rel=1e-6)
    assert got['kappa1'] == pytest.approx(small_flight.kappa1, rel=0.1)
    assert got['method'] == ref['method'] and got['frames_used'] == ref['frames_used']
