"""Keyframe selection: predicted overlap, tilt gate, strips ended by turns and gaps."""

import numpy as np
import pytest

from radist_ros.core.conventions import camera_matrix
from radist_ros.core.keyframes import KeyframeSelector, chord_norm, forward_overlap
from radist_ros.core.poses import CameraPose

NADIR = np.diag([1.0, -1.0, -1.0])
K = camera_matrix(1100.0, 1100.0, 639.5, 479.5)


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
    assert sel.decide(yawed).reason == 'yaw'  # the pose's camera yaw turned: images decide


def test_tilt_gate_widens_by_the_measured_attitude_error():
    sel = selector()
    tilt = np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    pose = CameraPose(np.array([0, 0, 80.0]), tilt @ NADIR)  # 5.7 deg from nadir
    assert sel.decide(pose).reason == 'tilt'
    assert sel.decide(pose, tilt_margin_deg=2.0).action == 'keyframe'


def test_height_comes_from_the_images_once_a_pair_gives_it():
    sel = KeyframeSelector(1280, 960, K, 15.0, 0.7, 0.45, 10.0, 0.0)
    at_camera = CameraPose(np.zeros(3), NADIR)  # a pose origin at the camera: z = 0
    assert sel.height_m(at_camera) is None
    sel.accept(at_camera, new_strip=True)
    assert sel.decide(CameraPose(np.array([0.0, 20.0, 0.0]), NADIR)).reason == 'unknown_height'
    for b_x in (0.25, 0.26, 0.24):  # H = B / b_x for B = 20 m
        sel.observe_height(20.0, b_x)
    assert sel.height_m(at_camera) == pytest.approx(20.0 / 0.25)  # the median
    assert sel.decide(CameraPose(np.array([0.0, 5.0, 0.0]), NADIR)).action == 'skip'
