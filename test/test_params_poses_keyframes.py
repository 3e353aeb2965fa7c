"""Parameters, pose buffer and keyframe selection."""

from pathlib import Path

import numpy as np
import pytest

from radist_ros.conventions import camera_matrix, quaternion_xyzw_from_matrix
from radist_ros.keyframes import KeyframeSelector, chord_norm, forward_overlap
from radist_ros.params import SPECS, ParamsError, load_params_file, make_params
from radist_ros.poses import CameraPose, PoseBuffer

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
NADIR = np.diag([1.0, -1.0, -1.0])
K = camera_matrix(1100.0, 1100.0, 639.5, 479.5)


def test_config_file_holds_every_parameter_at_its_default():
    params = load_params_file(CONFIG)
    assert params == make_params()
    text = CONFIG.read_text()
    assert all(f'    {name}:' in text for name in SPECS)


@pytest.mark.parametrize('override,message', [
    ({'max_tilt_deg': 99.0}, 'must be in'), ({'feature_method': 'surf'}, 'one of'),
    ({'window_pairs': 2.5}, 'must be like'), ({'nope': 1}, 'unknown parameter'),
    ({'min_overlap': 0.8}, 'below target_overlap'), ({'feature_scale': 0.05}, 'method default')])
def test_bad_parameters_are_refused(override, message):
    with pytest.raises(ParamsError, match=message):
        make_params(override)


def test_params_file_errors(tmp_path):
    with pytest.raises(ParamsError, match='cannot read'):
        load_params_file(tmp_path / 'missing.yaml')
    (tmp_path / 'p.yaml').write_text('other_node:\n  ros__parameters: {}\n')
    with pytest.raises(ParamsError, match='no ros__parameters'):
        load_params_file(tmp_path / 'p.yaml')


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


def selector():
    return KeyframeSelector(1280, 960, K, 5.0, 0.7, 0.45, 10.0, 0.0)


def test_overlap_prediction():
    chord = chord_norm(np.array([0.0, 1.0]), 1280, 960, K)
    assert chord == pytest.approx(959 / 1100)
    pose = CameraPose(np.array([0, 0, 80.0]), NADIR)
    # moving north = image -y: 30 % of the 960 px footprint
    step = 0.3 * chord * 80
    assert forward_overlap(np.array([0, step, 0]), pose, 80.0, 1280, 960, K) == \
        pytest.approx(0.7)


def test_tilted_frames_are_rejected_and_turns_start_a_strip():
    sel = selector()
    first = CameraPose(np.array([0, 0, 80.0]), NADIR)
    assert sel.decide(first).new_strip
    sel.accept(first, True)
    tilt = np.array([[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)], [0, np.sin(0.2), np.cos(0.2)]])
    assert sel.decide(CameraPose(np.array([0, 5, 80.0]), tilt @ NADIR)).reason == 'tilt'
    assert sel.decide(CameraPose(np.array([0, 5, 80.0]), NADIR)).action == 'skip'
    step = 0.3 * 959 / 1100 * 80
    second = CameraPose(np.array([0, step, 80.0]), NADIR)
    decision = sel.decide(second)
    assert decision.action == 'keyframe' and not decision.new_strip
    sel.accept(second, False)
    # the strip turns east: same overlap, direction 90 deg off
    turned = CameraPose(np.array([0.3 * 1279 / 1100 * 80, step, 80.0]), NADIR)
    decision = sel.decide(turned)
    assert decision.new_strip and decision.reason == 'heading'
    yawed = CameraPose(np.array([0, 2 * step, 80.0]),
                       np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]) @ NADIR)
    assert sel.decide(yawed).reason == 'heading'


def test_tilt_gate_widens_by_the_measured_attitude_error():
    sel = selector()
    tilt = np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    pose = CameraPose(np.array([0, 0, 80.0]), tilt @ NADIR)  # 5.7 deg from nadir
    assert sel.decide(pose).reason == 'tilt'
    assert sel.decide(pose, tilt_margin_deg=2.0).action == 'keyframe'
