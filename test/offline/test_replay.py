"""
Simulated strips written as real bags and replayed end to end through `radist replay`.

One case per storage (rosbag2 mcap and sqlite3, ROS 1) and per transport (Image, CompressedImage);
every encoding is covered by the fast message round trips of ``test/bags/test_messages.py``.
"""

import csv
import json
import sqlite3

import numpy as np
import pytest
from conftest import TOL
from rosbags.highlevel import AnyReader, AnyReaderError

from radist_ros.bags import io as bagio
from radist_ros.cli import main
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag


@pytest.fixture(scope='module')
def default_truth():
    return Flight(FlightSpec(corner_px=15.0, seed=11)).truth()['kappa1']


pytestmark = pytest.mark.slow
CASES = [('mcap', 'mono8'), ('sqlite3', 'jpeg'), ('ros1', 'png')]


@pytest.mark.parametrize('storage,encoding', CASES)
def test_default_strip_within_5_percent(tmp_path, capsys, storage, encoding, default_truth):
    bag = tmp_path / ('flight.bag' if storage == 'ros1' else 'flight')
    args = ['simulate', '--out', str(bag), '--corner-px', '15', '--seed', '11',
            '--storage', storage, '--encoding', encoding]
    assert main(args) == 0
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--quiet']) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['kappa1'] == pytest.approx(default_truth, rel=TOL['strip_rel'])
    assert summary['detected'] is True
    assert summary['k1_opencv'] < 0  # barrel in OpenCV's forward convention
    # frames at 85 % overlap, keyframes at 70 %: every other frame, one strip
    keyframes = (FlightSpec().frames + 1) // 2
    assert summary['frames_used'] == keyframes and summary['frames_rejected'] == {}
    assert abs(summary['kappa1'] - default_truth) < TOL['sigma_cover'] * summary['kappa1_std']
    # after the flight: the self-calibrating adjustment, trusted, agreeing with the trends and
    # within its sigma, is published, and the calibration files hold it
    refined, flight = summary['refined_estimate'], summary['flight_estimate']
    assert refined['trusted'] and refined['agrees']
    assert refined['reason'].startswith('priors hold') and 'the images hold it' in \
        refined['reason']
    assert abs(refined['kappa1'] - default_truth) < TOL['sigma_cover'] * refined['kappa1_std']
    published = summary['published']
    assert published['source'] == 'adjustment' and published['method'] == refined['method']
    assert published['coefficients'] == refined['coefficients']
    assert published['reason'].startswith('the adjustment is trusted and agrees')
    assert flight['method'].startswith('phi_trend') and flight['test_passed']
    assert {'calibration.yaml', 'calibration_opencv.yaml', 'colmap_cameras.txt'} <= \
        set(summary['outputs'])
    assert all((tmp_path / 'out' / name).exists() for name in summary['outputs'])
    out = capsys.readouterr().out
    assert 'truth:' in out and 'kappa1 =' in out
    assert 'adjustment, refined/kappa1/attitude_reference' in out
    assert 'published: the adjustment, kappa1' in out
    assert 'truth:  corner 15.00 px; the published adjustment errs' in out
    with open(tmp_path / 'out' / 'estimates.csv') as f:
        rows = list(csv.DictReader(f))
    assert [int(r['index_in_strip']) for r in rows] == list(range(1, keyframes))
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
    flight = summary['flight_estimate']  # the adjustment, if trusted: no false flag either
    assert not flight['test_passed'] and abs(flight['corner_distortion_px']) < 1.0


def test_the_model_comparison_is_in_the_summary_and_the_report(tmp_path, small_flight):
    """
    Compare the correction models after the flight when ``compare_models`` is set.

    The small strip's lens is the paper's kappa1 alone: the comparison keeps it (BIC), and
    the report shows the table.
    """
    write_flight_bag(small_flight, tmp_path / 'bag')
    params = tmp_path / 'models.yaml'
    params.write_text('/**:\n  ros__parameters:\n    compare_models: true\n')
    assert main(['replay', str(tmp_path / 'bag'), '--params', str(params), '--out',
                 str(tmp_path / 'out'), '--quiet']) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    comparison = summary['model_comparison']
    assert [f['model'] for f in comparison['fits']] == ['kappa1', 'kappa1+kappa2',
                                                        'hyperbolic', 'division']
    assert comparison['chosen'] == 'kappa1'
    best = min(f['bic'] for f in comparison['fits'])
    assert comparison['tied'] == [f['model'] for f in sorted(comparison['fits'],
                                                             key=lambda f: f['bic'])
                                  if f['bic'] - best < 2.0]
    assert comparison['tied'][0] == 'kappa1'
    corner = {f['model']: f['corner_px'] for f in comparison['fits']}
    assert corner['kappa1'] == pytest.approx(8.0, abs=0.5)  # the strip's 8 px lens
    html = (tmp_path / 'out' / 'report.html').read_text()
    assert '<h2>Correction models</h2>' in html and '<th>kappa1</th>' in html
    plain = tmp_path / 'plain'
    assert main(['replay', str(tmp_path / 'bag'), '--out', str(plain), '--quiet']) == 0
    assert json.loads((plain / 'summary.json').read_text())['model_comparison'] is None


def test_a_bag_without_message_definitions_is_read_with_jazzys(tmp_path, small_flight):
    """
    Replay a sqlite3 bag that carries no message definitions, as Humble's recorder writes them.

    Read with the bag's own definitions when it has them; without, with ROS 2 Jazzy's.
    """
    write_flight_bag(small_flight, tmp_path / 'humble', storage='sqlite3')
    (db,) = (tmp_path / 'humble').glob('*.db3')
    with sqlite3.connect(db) as con:
        assert con.execute('DELETE FROM message_definitions').rowcount >= 3
    with pytest.raises(AnyReaderError, match=bagio.NO_DEFINITIONS):  # rosbags alone refuses it
        AnyReader([tmp_path / 'humble']).open()
    write_flight_bag(small_flight, tmp_path / 'iron', storage='sqlite3')
    for name in ('humble', 'iron'):
        assert main(['replay', str(tmp_path / name), '--out', str(tmp_path / f'{name}_out'),
                     '--quiet']) == 0
    humble, iron = (json.loads((tmp_path / f'{name}_out' / 'summary.json').read_text())
                    for name in ('humble', 'iron'))
    assert humble['frames_used'] == iron['frames_used'] > 0
    assert humble['kappa1'] == iron['kappa1'] and humble['detected'] is True


def test_bad_attitude_is_dropped_with_reason(tmp_path, small_flight):
    spec = FlightSpec(corner_px=8.0, seed=6, attitude_error_deg=3.0, attitude_noise_deg=0.05,
                      width=640, height=480, focal_px=550.0, frames=13)
    flight = Flight(spec)
    write_flight_bag(flight, tmp_path / 'bag')
    assert main(['replay', str(tmp_path / 'bag'), '--out', str(tmp_path / 'out')]) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['method'] == 'phi_trend+bz_trend/straight_flight/level_flight'
    assert 'disagrees' in summary['last_estimate']['attitude_reason']
    assert summary['kappa1'] == pytest.approx(flight.kappa1, rel=TOL['degraded_rel'])


@pytest.mark.parametrize('pose_type', ['geometry_msgs/msg/PoseWithCovarianceStamped',
                                       'nav_msgs/msg/Odometry'])
def test_replay_body_pose_types_with_the_px4_mount(tmp_path, small_flight, pose_type):
    """
    Give body poses with the PX4 mount the same estimate as camera-frame poses.

    base_link poses (FLU in ENU) with the README's PX4 nadir mount in the parameter file give
    the same estimate as the camera-frame PoseStamped bag of the same flight.
    """
    from radist_ros.core.conventions import matrix_from_quaternion_xyzw

    mount = [0.70710678, -0.70710678, 0.0, 0.0]
    body_from_optical = matrix_from_quaternion_xyzw(mount)
    t = bagio.ros2_typestore().types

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

    reference = write_flight_bag(small_flight, tmp_path / 'camera_pose')
    bag = write_flight_bag(small_flight, tmp_path / 'body_pose', pose_msg=body_pose,
                           pose_type=pose_type)
    params = tmp_path / 'px4.yaml'
    params.write_text('/**:\n  ros__parameters:\n    mount_xyzw: [0.70710678, -0.70710678, 0.0, '
                      '0.0]\n')
    assert main(['replay', str(reference), '--out', str(tmp_path / 'ref'), '--quiet']) == 0
    assert main(['replay', str(bag), '--params', str(params), '--out', str(tmp_path / 'out'),
                 '--quiet']) == 0
    ref = json.loads((tmp_path / 'ref' / 'summary.json').read_text())
    got = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert got['kappa1'] == pytest.approx(ref['kappa1'], rel=TOL['mount_rel'])
    assert got['kappa1'] == pytest.approx(small_flight.kappa1, rel=TOL['degraded_rel'])
    assert got['method'] == ref['method'] and got['frames_used'] == ref['frames_used']


def test_a_lens_change_in_the_summary_report_and_estimate(tmp_path, capsys):
    """
    A knock from 10 to 15 px at frame 26 of 50.

    The summary lists the change (seconds from the start), the estimate and the truth are of the
    new lens, the report shows it.
    """
    bag = tmp_path / 'knock'
    assert main(['simulate', '--out', str(bag), '--frames', '50', '--corner-px', '10',
                 '--change-at-frame', '26', '--corner-px-after', '15', '--seed', '5',
                 '--storage', 'sqlite3']) == 0
    truth = json.loads((tmp_path / 'knock.truth.json').read_text())['change']
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--quiet']) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    (change,) = summary['lens_changes']
    assert change['before_s'] <= 26.5 <= change['after_s'] < change['found_s']  # within a pair
    assert summary['truth_kappa1'] == truth['kappa1_after']
    assert summary['kappa1'] == pytest.approx(truth['kappa1_after'], rel=TOL['strip_rel'])
    assert summary['flight_estimate']['kappa1'] == pytest.approx(truth['kappa1_after'],
                                                                 rel=TOL['strip_rel'])
    assert summary['method'].endswith('/since_change')
    assert 'lens change between' in capsys.readouterr().out
    assert 'lens change</th>' in (tmp_path / 'out' / 'report.html').read_text()


def test_ned_poses_give_the_enu_estimate(tmp_path, small_flight):
    """The same flight with its poses in PX4's NED (frame map_ned) and in ENU: one estimate."""
    from radist_ros.bags.messages import ENU_FROM_NED

    def ned_pose(i, stamp, position, rot):  # ENU_FROM_NED is its own inverse
        return bagio.pose_msg(stamp, ENU_FROM_NED @ position, ENU_FROM_NED @ rot,
                              frame_id='map_ned')

    for name, hook in (('enu', None), ('ned', ned_pose)):
        bag = write_flight_bag(small_flight, tmp_path / name, pose_msg=hook)
        assert main(['replay', str(bag), '--out', str(tmp_path / f'{name}_out'),
                     '--quiet']) == 0
    enu, ned = (json.loads((tmp_path / f'{n}_out' / 'summary.json').read_text())
                for n in ('enu', 'ned'))
    assert ned['kappa1'] == pytest.approx(enu['kappa1'], rel=TOL['mount_rel'])
    assert ned['frames_rejected'] == enu['frames_rejected'] == {}


def test_outputs_follow_the_umask(tmp_path):
    """
    Replay outputs are written through temporary files.

    Their mode is what the umask asks (0644 under 022), not mkstemp's owner-only 0600.
    """
    import os
    import stat

    from radist_ros.offline.replay import write_atomic

    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / 'summary.json', '{}')
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / 'summary.json').stat().st_mode) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ['summary.json']
