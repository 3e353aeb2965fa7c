"""The fleet summary's arithmetic (``radist_ros/offline/fleet.py``) on rows made by hand."""

import math

import numpy as np
import pytest
from conftest import TOL

from radist_ros.offline.fleet import camera_group, drift, fleet_csv, fleet_rows


def _entry(camera, day, corner_px, std_px=0.5, ok=True, bag=None):
    return {'bag': bag or f'/archive/{camera}/day{day}', 'out': f'/out/{camera}{day}', 'ok': ok,
            'camera_frame': camera, 'start_utc': f'2026-05-{day:02d}T09:00:00.000Z',
            'corner_distortion_px': corner_px, 'corner_distortion_std_px': std_px,
            'kappa1': 0.0, 'kappa1_std': 0.0, 'detected': ok, 'error': '' if ok else 'x'}


def test_an_exact_line_gives_its_slope_and_the_sigma_of_the_stated_errors():
    entries = [_entry('A', d, 10.0 + 0.5 * (d - 1)) for d in (1, 2, 4, 8)]
    [(camera, result)] = drift(fleet_rows(entries, camera_group('frame_id'))).items()
    assert camera == 'A' and result['flights'] == 4 and result['span_days'] == 7.0
    assert result['drift_px_per_day'] == pytest.approx(0.5, abs=TOL['geometry'])
    t = np.array([0.0, 1.0, 3.0, 7.0])  # closed form of a straight line's slope sigma
    expected = 0.5 / math.sqrt(np.sum((t - t.mean()) ** 2))
    assert result['drift_std_px_per_day'] == pytest.approx(expected, rel=TOL['geometry'])


def test_flights_scattered_beyond_their_sigmas_widen_the_drift_sigma():
    tight = [_entry('A', d, 10.0 + (0.3 if d % 2 else -0.3), std_px=0.01) for d in (1, 2, 3, 4)]
    result = drift(fleet_rows(tight, camera_group('frame_id')))['A']
    t = np.array([0.0, 1.0, 2.0, 3.0])
    stated = 0.01 / math.sqrt(np.sum((t - t.mean()) ** 2))
    assert result['drift_std_px_per_day'] > 10 * stated  # Birge ratio, not the 0.01 px


def test_fewer_than_three_good_flights_give_no_drift_and_failures_are_left_out():
    entries = [_entry('A', 1, 10.0), _entry('A', 2, 11.0), _entry('A', 3, float('nan'), ok=False)]
    result = drift(fleet_rows(entries, camera_group('frame_id')))['A']
    assert result['flights'] == 2 and result['drift_px_per_day'] is None
    text = fleet_csv(fleet_rows(entries, camera_group('frame_id')))
    assert text.splitlines()[-1].startswith('A,2026-05-03T09:00:00.000Z,/archive/A/day3,False')
    assert 'nan' in text.splitlines()[-1]


def test_camera_keys():
    entry = _entry('', 1, 1.0, bag='/archive/UAV07/2026-05-01/flight')
    assert camera_group('frame_id')(entry) == '(no CameraInfo frame id)'
    assert camera_group('folder')(entry) == '2026-05-01'
    assert camera_group(r'regex:(UAV\d+)')(entry) == 'UAV07'
    assert camera_group(r'regex:UAV\d+')(entry) == 'UAV07'
    assert camera_group(r'regex:(DRONE\d+)')(entry) == '(no match)'
    for bad in ('serial', 'regex:(unclosed'):
        with pytest.raises(ValueError, match='camera key'):
            camera_group(bad)
