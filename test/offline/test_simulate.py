"""The simulator's realism switches each do what they say, and are off by default."""

import cv2
import numpy as np
import pytest
from conftest import SMALL, TOL

from radist_ros.core.conventions import corner_distortion_px, tilt_from_nadir_rad
from radist_ros.offline.simulate import T0_NS, Flight, FlightSpec


def spec(**kw):
    return FlightSpec(**{'corner_px': 8.0, 'seed': 5, **SMALL, **kw})


def test_defaults_publish_the_true_path():
    flight = Flight(spec())
    assert np.array_equal(flight.published_positions(), flight.position(flight.pose_times_s))


def test_steady_pitch_and_roll_tilt_the_camera():
    pitched = Flight(spec(pitch_deg=12.0))
    tilt = np.degrees(tilt_from_nadir_rad(pitched.true_rotation(1.0, np.zeros(3))))
    assert tilt == pytest.approx(12.0)
    rolling = Flight(spec(roll_amplitude_deg=8.0, roll_period_s=8.0))
    tilts = [np.degrees(tilt_from_nadir_rad(rolling.true_rotation(t, np.zeros(3))))
             for t in np.linspace(0.0, 8.0, 33)]
    assert max(tilts) == pytest.approx(8.0, abs=TOL['angle_deg'])
    assert min(tilts) < TOL['angle_deg']


def test_gps_noise_drift_and_origin_reach_the_published_poses_only():
    truth = Flight(spec()).position
    flight = Flight(spec(gps_noise_m=1.0, gps_alt_drift_m=30.0, pose_origin='first_camera'))
    published = flight.published_positions()
    first_camera = truth(flight.image_times_s[0])
    error = published - (truth(flight.pose_times_s) - first_camera)
    drift = 30.0 * flight.pose_times_s / flight.pose_times_s[-1]
    assert np.std(error[:, :2]) == pytest.approx(1.0, rel=TOL['noise_std_rel'])  # ~1 m per axis
    assert np.mean(error[:, 2] - drift) == pytest.approx(0.0, abs=TOL['gps_noise_m'])
    # the climb the GPS saw, within the noise at both ends
    assert error[-1, 2] - error[0, 2] == pytest.approx(30.0, abs=3 * TOL['gps_noise_m'])
    assert np.abs(published[:, 2]).min() < 3.0  # heights near 0 m: the origin is the camera


def test_low_contrast_texture():
    plain, faint = Flight(spec()), Flight(spec(texture_contrast=0.3))
    assert np.std(faint.texture) == pytest.approx(0.3 * np.std(plain.texture),
                                                  rel=TOL['texture_rel'])


def test_a_lens_that_changes_at_a_frame():
    """
    Image the frames before ``change_at_frame`` through the first lens, the rest the second.

    Frames before ``change_at_frame`` are imaged through the first lens, the rest through
    the second; the truth gives both and where the change is.
    """
    plain = Flight(spec(corner_px=10.0))
    changed = Flight(spec(corner_px=10.0, change_at_frame=5, corner_px_after=15.0))
    rng_a, rng_b = np.random.default_rng(0), np.random.default_rng(0)
    assert np.array_equal(plain.render(4, rng_a), changed.render(4, rng_b))
    assert not np.array_equal(plain.render(5, rng_a), changed.render(5, rng_b))
    truth = changed.truth()['change']
    assert truth['at_frame'] == 5 and truth['corner_distortion_px_after'] == 15.0
    assert truth['stamp_ns'] == T0_NS + int(round(changed.image_times_s[5] * 1e9))
    assert corner_distortion_px(truth['kappa1_after'], 640, 480, changed.spec.K) == \
        pytest.approx(15.0, abs=TOL['geometry'])
    assert plain.truth()['change'] is None


@pytest.mark.parametrize('lens,correction', [
    ('kappa', lambda k1, k2, r2: 1 + k1 * r2 + k2 * r2**2),
    ('division', lambda k1, k2, r2: 1 / (1 - k1 * r2 - k2 * r2**2)),
    ('hyperbolic', lambda k1, k2, r2: np.exp(k1 * r2 + k2 * r2**2))])
def test_the_lens_can_follow_another_correction_model(lens, correction):
    """The truth's corner is the chosen model's (closed form), and it reaches the images."""
    kappa1, kappa2 = 0.05, -0.02
    flight = Flight(spec(kappa1=kappa1, corner_px=None, kappa2=kappa2, lens=lens))
    K = flight.spec.K
    radius = np.hypot(K[0, 2], K[1, 2]) / K[0, 0]
    expected = (correction(kappa1, kappa2, radius**2) - 1.0) * radius * K[0, 0]
    assert flight.truth()['corner_distortion_px'] == pytest.approx(expected, rel=1e-12)
    assert flight.truth()['lens'] == lens
    if lens != 'kappa':
        plain = Flight(spec(kappa1=kappa1, corner_px=None, kappa2=kappa2))
        rng_a, rng_b = np.random.default_rng(0), np.random.default_rng(0)
        assert not np.array_equal(plain.render(0, rng_a), flight.render(0, rng_b))


def test_farmland_holds_few_strong_corners():
    """
    ``terrain='fields'``: few corners that stand out, as on the Seneca survey's fields.

    Shi-Tomasi corners of one frame at a tenth of a percent and at one percent of the
    strongest: the mixed terrain fills the budget at either, farmland at the first only.
    """
    def corners(flight, quality):
        frame = next(iter(flight.images()))[1]
        found = cv2.goodFeaturesToTrack(frame, 800, quality, 10)
        return 0 if found is None else len(found)

    mixed, farmland = Flight(spec()), Flight(spec(terrain='fields'))
    assert corners(mixed, 0.01) == corners(mixed, 0.001) == 800
    assert corners(farmland, 0.01) < 0.3 * corners(farmland, 0.001)
    with pytest.raises(ValueError, match='moon'):
        Flight(spec(terrain='moon'))


def test_an_unknown_lens_model_is_refused():
    with pytest.raises(ValueError, match='fisheye'):
        Flight(spec(lens='fisheye'))
