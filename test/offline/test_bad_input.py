"""Bad input: one readable line and a non-zero exit, or the frame skipped and counted."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import TOL

from radist_ros.bags import io as bagio
from radist_ros.cli import main
from radist_ros.offline.simulate import write_flight_bag

pytestmark = pytest.mark.slow  # end to end: a CLI subprocess or a replay each


def run_cli(*args):
    """Run the real command in a subprocess: exit code and stderr (checks for no traceback)."""
    proc = subprocess.run([sys.executable, '-m', 'radist_ros', *args], capture_output=True,
                          text=True, timeout=300)
    assert 'Traceback' not in proc.stderr
    return proc.returncode, proc.stderr


def summary_of(out_dir):
    return json.loads((out_dir / 'summary.json').read_text())


def test_missing_bag(tmp_path):
    code, err = run_cli('replay', str(tmp_path / 'nope'))
    assert code == 1 and err.strip().count('\n') == 0 and 'no such bag' in err


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_bag_keeps_what_came_before(tmp_path, small_flight, storage):
    """
    A recording cut off at 80 %.

    One line and exit 1, yet the estimate from the first part is written (summary marked partial,
    table, report).
    """
    bag = write_flight_bag(small_flight, tmp_path / 'bag', storage)
    db = next(bag.glob('*.mcap' if storage == 'mcap' else '*.db3'))
    data = db.read_bytes()
    db.write_bytes(data[:int(len(data) * 0.8)])
    code, err = run_cli('replay', str(bag), '--out', str(tmp_path / 'out'))
    assert code == 1 and err.strip().count('\n') == 0, err
    assert 'radist: error: bag damaged ' in err and ' s after the first message' in err
    assert 'partial results' in err
    summary = summary_of(tmp_path / 'out')
    assert summary['partial'] is True and 'rosbags could not open' in summary['salvage']
    assert 5 <= summary['frames_received'] < len(small_flight.image_times_s)
    assert summary['pairs'] >= 2
    assert summary['kappa1'] == pytest.approx(small_flight.kappa1, rel=TOL['truncated_rel'])
    assert (tmp_path / 'out' / 'report.html').exists()
    assert (tmp_path / 'out' / 'estimates.csv').read_text().count('\n') == summary['pairs'] + 1
    code, err = run_cli('inspect', str(bag))
    assert code == 0


def test_recording_without_metadata_yaml(tmp_path, small_flight):
    """The recorder died before writing metadata.yaml: the storage file alone is read."""
    bag = write_flight_bag(small_flight, tmp_path / 'bag')
    (bag / 'metadata.yaml').unlink()
    code, err = run_cli('replay', str(bag), '--out', str(tmp_path / 'out'))
    assert code == 0, err
    summary = summary_of(tmp_path / 'out')
    assert summary['partial'] is False and 'metadata' in summary['salvage']
    assert summary['frames_received'] == len(small_flight.image_times_s)


def test_garbage_storage_file_is_one_line(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'bag_0.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 64)
    code, err = run_cli('replay', str(bag))
    assert code == 1 and err.strip().count('\n') == 0 and 'salvage' in err, err


def test_garbage_file_is_not_a_bag(tmp_path):
    bag = tmp_path / 'junk.bag'
    bag.write_bytes(b'\x00garbage' * 100)
    code, err = run_cli('replay', str(bag))
    assert code == 1 and 'cannot open bag' in err


@pytest.mark.parametrize('missing', ['pose', 'images'])
def test_bag_without_topic(tmp_path, small_flight, missing):
    bag = write_flight_bag(small_flight, tmp_path / 'bag', with_poses=missing != 'pose',
                           with_images=missing != 'images')
    code, err = run_cli('replay', str(bag))
    assert code == 1
    assert ('no pose topic' if missing == 'pose' else 'no sensor_msgs/Image') in err
    assert main(['inspect', str(bag)]) == 1  # lists the topics, says why replay would not run


def test_unknown_topic_option(tmp_path, small_flight):
    bag = write_flight_bag(small_flight, tmp_path / 'bag')
    code, err = run_cli('replay', str(bag), '--image-topic', '/nope')
    assert code == 1 and 'topic /nope not in bag' in err


def test_unknown_encoding_and_bad_step_are_counted(tmp_path, small_flight):
    def image(i, stamp, gray):
        msg = bagio.image_msg(stamp, gray)
        if i == 3:
            msg.encoding = 'nv24'  # a sensor_msgs encoding the monitor does not read
        if i == 5:
            msg.step = msg.width * 2  # says 2 bytes per pixel, data has 1
        return msg

    bag = write_flight_bag(small_flight, tmp_path / 'bag', image_msg=image)
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out')]) == 0
    summary = summary_of(tmp_path / 'out')
    assert summary['frames_rejected'] == {'unsupported_encoding': 1, 'size_mismatch': 1}
    # frames 3 and 5 are keyframes: the strip breaks at the gap and carries on
    assert summary['kappa1'] == pytest.approx(small_flight.kappa1, rel=TOL['gap_rel'])


def test_nan_poses_are_counted_and_bridged(tmp_path, small_flight):
    def pose(i, stamp, position, rot):
        if i % 10 == 3:
            position = np.array([np.nan, 0.0, 0.0])
        return bagio.pose_msg(stamp, position, rot)

    bag = write_flight_bag(small_flight, tmp_path / 'bag', pose_msg=pose)
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out')]) == 0
    summary = summary_of(tmp_path / 'out')
    assert summary['poses_rejected']['bad_pose'] > 10
    assert summary['frames_rejected'] == {}


def test_all_poses_nan_gives_one_line_error(tmp_path, small_flight):
    def pose(i, stamp, position, rot):
        return bagio.pose_msg(stamp, np.full(3, np.nan), rot)

    bag = write_flight_bag(small_flight, tmp_path / 'bag', pose_msg=pose)
    code, err = run_cli('replay', str(bag), '--out', str(tmp_path / 'out'))
    assert code == 1 and 'no estimate' in err and 'no_pose' in err
    summary = summary_of(tmp_path / 'out')
    # frames wait for a pose in a bounded queue: the overflow is dropped and counted too
    frames = len(small_flight.image_times_s)
    assert summary['frames_rejected']['no_pose'] + summary['frames_dropped'] == frames
    assert summary['poses_rejected']['bad_pose'] == len(list(small_flight.poses()))


def test_only_tilted_frames_gives_one_line_error(tmp_path, small_flight):
    """
    An oblique camera (5 deg beyond the tilt gate throughout).

    Every frame rejected as tilt, the reason on one line, the summary and report still written.
    """
    from scipy.spatial.transform import Rotation

    from radist_ros.core.params import make_params

    tilt = Rotation.from_euler('x', make_params().max_tilt_deg + 5.0, degrees=True).as_matrix()

    def pose(i, stamp, position, rot):
        return bagio.pose_msg(stamp, position, tilt @ rot)

    bag = write_flight_bag(small_flight, tmp_path / 'bag', pose_msg=pose)
    code, err = run_cli('replay', str(bag), '--out', str(tmp_path / 'out'))
    assert code == 1 and err.strip().count('\n') == 0
    frames = len(small_flight.image_times_s)
    assert 'no estimate: 0 keyframes' in err and f"'tilt': {frames}" in err
    summary = summary_of(tmp_path / 'out')
    assert summary['frames_rejected'] == {'tilt': frames} and summary['detected'] is False
    assert (tmp_path / 'out' / 'report.html').exists()


def test_empty_bag_is_one_line(tmp_path):
    bag = tmp_path / 'empty'
    with bagio.BagWriter(bag, 'mcap'):
        pass
    code, err = run_cli('replay', str(bag))
    assert code == 1 and err.strip().count('\n') == 0 and 'no sensor_msgs/Image' in err, err


def test_bad_params_file(tmp_path, small_flight):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    max_tilt_deg: 99.0\n')
    code, err = run_cli('replay', str(tmp_path / 'x'), '--params', str(params))
    assert code == 1 and 'max_tilt_deg must be in' in err


def test_textureless_and_out_of_order_frames_are_counted(tmp_path, small_flight):
    def image(i, stamp, gray):
        if i == 4:
            return bagio.image_msg(stamp, np.full_like(gray, 128))  # a blank keyframe
        if i == 7:
            return bagio.image_msg(stamp - 2_000_000_000, gray)  # header stamp goes back
        return bagio.image_msg(stamp, gray)

    bag = write_flight_bag(small_flight, tmp_path / 'bag', image_msg=image)
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out')]) == 0
    summary = summary_of(tmp_path / 'out')
    assert summary['frames_rejected'] == {'textureless': 1, 'out_of_order': 1}
    assert summary['strips'] == 1  # the strip carried on past the blank frame
    assert summary['kappa1'] == pytest.approx(small_flight.kappa1, rel=TOL['gap_rel'])


def test_intrinsics_fall_back_to_parameters(tmp_path, small_flight):
    spec = small_flight.spec

    bag = write_flight_bag(small_flight, tmp_path / 'bag', with_camera_info=False)
    code, err = run_cli('replay', str(bag), '--out', str(tmp_path / 'a'))
    assert code == 1 and 'no_camera_info' in err
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n'
                      f'    fx: {spec.focal_px}\n    fy: {spec.focal_px}\n'
                      f'    cx: {spec.K[0, 2]}\n    cy: {spec.K[1, 2]}\n')
    assert main(['replay', str(bag), '--params', str(params), '--out', str(tmp_path / 'b')]) == 0
    # the same K as CameraInfo would give, so the same estimate as the plain strip
    assert summary_of(tmp_path / 'b')['kappa1'] == pytest.approx(small_flight.kappa1,
                                                                 rel=TOL['strip_rel'])


def test_what_is_not_a_bag_is_named(tmp_path):
    """
    A folder of photos, an empty folder, a file of another kind.

    One line saying what the path is, and for photos the command that makes a bag of them.
    """
    photos = tmp_path / 'images'
    photos.mkdir()
    (photos / 'IMG_0001.JPG').write_bytes(b'\xff\xd8 a photo')
    code, err = run_cli('replay', str(photos), '--out', str(tmp_path / 'o'))
    assert code == 1 and err.strip().splitlines() == [
        f'radist: error: not a bag: no metadata.yaml, .mcap or .db3 in {photos}; it holds 1 '
        f'photos: make a bag of them with `radist import-images {photos} --out BAG`']
    (tmp_path / 'empty').mkdir()
    code, err = run_cli('inspect', str(tmp_path / 'empty'))
    assert code == 1 and 'not a bag: no metadata.yaml' in err
    (tmp_path / 'notes.txt').write_text('hello')
    code, err = run_cli('replay', str(tmp_path / 'notes.txt'), '--out', str(tmp_path / 'o'))
    assert code == 1 and 'is neither a .bag, .mcap or .db3 file nor a rosbag2 folder' in err
    assert not (tmp_path / 'o').exists()
