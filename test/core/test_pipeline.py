"""
The ROS-free pipeline, frame by frame.

Frames wait for poses, every rejection reason, events, whole strips, and a lens that changes in
flight.
"""

import heapq

import numpy as np
import pytest
from conftest import SMALL, TOL

from radist_ros.core.adjustment import _Problem, _similarity
from radist_ros.core.conventions import (
    camera_matrix,
    corner_radius_norm,
    kappa1_from_corner_px,
    quaternion_xyzw_from_matrix,
)
from radist_ros.core.params import make_params
from radist_ros.core.pipeline import Pipeline
from radist_ros.core.records import (
    Camera,
    Estimate,
    LensChangeRecord,
    PairData,
    PairRecord,
    Rejection,
)
from radist_ros.offline.simulate import NADIR_NORTH_UP, Flight, FlightSpec

S = 1_000_000_000
K = camera_matrix(550.0, 550.0, 319.5, 239.5)
CAMERA = Camera(640, 480, K)
NADIR_XYZW = quaternion_xyzw_from_matrix(NADIR_NORTH_UP)


def noise_image(seed=0, shape=(480, 640)):
    return np.random.default_rng(seed).integers(0, 255, shape, dtype=np.uint8)


def reasons(events):
    return [e.reason for e in events if isinstance(e, Rejection)]


def test_a_frame_waits_for_a_pose_after_its_stamp():
    pipe = Pipeline(make_params(), CAMERA)
    assert pipe.add_image(1 * S, noise_image()) == []          # no pose yet: it waits
    assert pipe.add_pose(S - S // 10, [0, 0, 80], NADIR_XYZW) == []  # before it: still waits
    events = pipe.add_pose(S + S // 10, [0, 0, 80], NADIR_XYZW)      # after: processed
    assert events == [] and pipe.keyframes == 1                # the first keyframe of a strip


def test_frames_waiting_beyond_the_bound_are_dropped_oldest_first():
    pipe = Pipeline(make_params({'max_pending_frames': 3}), CAMERA)
    for i in range(10):
        pipe.add_image(i * S, noise_image(i))
    assert pipe.frames_dropped == 7 and pipe.frames_received == 10
    pipe.add_pose(20 * S, [0, 0, 80], NADIR_XYZW)
    assert pipe.frames_rejected['stale_pose'] == 3   # frames 7-9, poses 13 s away


@pytest.mark.parametrize('case,reason', [
    ('out_of_order', 'out_of_order'), ('no_camera', 'no_camera_info'),
    ('size', 'size_mismatch'), ('tilt', 'tilt'), ('flat', 'textureless'),
    ('no_pose', 'no_pose')])
def test_each_rejection_reason(case, reason):
    pipe = Pipeline(make_params(), None if case == 'no_camera' else CAMERA)
    a = np.radians(make_params().max_tilt_deg + 5.0)  # beyond the tilt gate
    tilted = quaternion_xyzw_from_matrix(
        NADIR_NORTH_UP @ np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)],
                                   [0, np.sin(a), np.cos(a)]]))
    if case != 'no_pose':
        for stamp in (5 * S - S // 10, 5 * S + S // 10):  # around the frame, within 0.5 s
            pipe.add_pose(stamp, [0, 0, 80], tilted if case == 'tilt' else NADIR_XYZW)
    image = {'size': noise_image(shape=(240, 320)), 'flat': np.full((480, 640), 90, np.uint8)
             }.get(case, noise_image())
    events = pipe.add_image(5 * S, image)
    if case == 'out_of_order':
        events = pipe.add_image(5 * S, image)
    events += pipe.flush()
    assert reasons(events) == [reason] and pipe.frames_rejected == {reason: 1}


def test_intrinsics_fall_back_to_the_parameters():
    pipe = Pipeline(make_params({'fx': 550.0, 'fy': 550.0, 'cx': 319.5, 'cy': 239.5}))
    pipe.add_pose(5 * S + S // 10, [0, 0, 80], NADIR_XYZW)
    assert pipe.add_image(5 * S, noise_image()) == []
    assert pipe.camera.width == 640 and np.array_equal(pipe.camera.K, K)


def test_a_new_calibration_restarts_the_window(small_flight):
    pipe = Pipeline(make_params(), CAMERA)
    pipe.window.append('a pair')
    pipe.set_camera(Camera(640, 480, K.copy()))       # the same camera again: kept
    assert len(pipe.window) == 1
    pipe.set_camera(Camera(640, 480, K, np.array([-0.01, 0, 0, 0, 0])))
    assert len(pipe.window) == 0 and pipe.latest_estimate is None


def run_in_memory(spec, params=None, on_pair=None, published_rotation=None, pipes=None,
                  attitude_known=True, lost_frames=()):
    """
    Feed a simulated flight to a Pipeline without a bag: (flight, events).

    ``published_rotation(t_s, map_from_optical)`` replaces the published attitude; the
    pipeline is appended to ``pipes`` when given; ``attitude_known`` false publishes
    positions only (the attitude marked unknown, a nadir placeholder in its place); the
    images of ``lost_frames`` (indices) are not fed, as if lost before the pipeline.
    """
    flight = Flight(spec)
    pipe = Pipeline(params or make_params(), Camera(spec.width, spec.height, spec.K),
                    on_pair=on_pair)
    if pipes is not None:
        pipes.append(pipe)
    events = []

    def poses():
        for (stamp, position, rot), t_s in zip(flight.poses(), flight.pose_times_s,
                                               strict=True):
            if published_rotation is not None:
                rot = published_rotation(t_s, rot)
            yield stamp, 0, (position, NADIR_NORTH_UP if not attitude_known else rot)

    # in stamp order, as a bag plays them (the pose buffer spans POSE_SPAN_S)
    images = ((stamp, 1, gray) for i, (stamp, gray) in enumerate(flight.images())
              if i not in lost_frames)
    for stamp, kind, item in heapq.merge(poses(), images, key=lambda e: e[:2]):
        if kind == 0:
            events += pipe.add_pose(stamp, item[0], quaternion_xyzw_from_matrix(item[1]),
                                    attitude_known)
        else:
            events += pipe.add_image(stamp, item)
    return flight, events + pipe.flush()


def test_events_of_a_strip_and_every_pair_handed_out(small_flight):
    kept, pipes = [], []
    flight, events = run_in_memory(small_flight.spec, on_pair=kept.append, pipes=pipes)
    assert not pipes[0].photo_rate  # 85 % overlap: every other frame, the video-rate budget
    records = [e for e in events if isinstance(e, PairRecord)]
    estimates = [e for e in events if isinstance(e, Estimate)]
    # 13 frames at 85 % overlap, keyframes at 70 %: every other frame is a keyframe
    assert len(records) == len(estimates) == len(kept) == 6
    assert all(isinstance(p, PairData) for p in kept)
    assert [r.index_in_strip for r in records] == list(range(1, 7))
    assert [e.stamp_ns for e in estimates] == [r.stamp_right_ns for r in records]
    last = estimates[-1]
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected
    assert last.kappa1_total == last.kappa1 and last.prior_kappa1 == 0.0  # D = 0
    assert last.pairs_in_window == 6 and last.frames_in_window == 7


def test_implausible_orientations_are_told_apart():
    """
    Refuse the mirror solution and a crabbing pair; pass a real one.

    The mirror solution of near-planar ground (seed 30 at heading 45, 1 deg wander, before
    the look-back keyframes: a 9.9 deg relative tilt where the cameras tilt ~4 deg together) is
    refused; so is a pair crabbing by more than half its base; a real one passes.
    """
    from radist_ros.core.poses import CameraPose
    from radist_ros.core.records import RelativeOrientation

    pipe = Pipeline(make_params(), CAMERA)

    def tilted(deg):
        a = np.radians(deg)
        return CameraPose(np.zeros(3), NADIR_NORTH_UP @ np.array(
            [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]))

    def ro(phi_deg, omega_deg, by=0.0):
        return RelativeOrientation(0.3, by, 0.0, np.radians(phi_deg), np.radians(omega_deg),
                                   0.0, 200, 0.5, 1e-4, 1e-4, True)

    left, right = tilted(2.0), tilted(2.0)
    assert pipe._plausible(ro(2.0, 2.0), left, right)
    assert not pipe._plausible(ro(5.8, 7.4), left, right)      # 9.4 deg: the mirror
    assert not pipe._plausible(ro(0.5, 0.5, by=0.16), left, right)  # crabbing: |b_y| > 0.5 b_x
    # a fixed wing tilted 12 deg may turn by the two tilts (and the attitude slack) together
    assert pipe._plausible(ro(5.8, 7.4), tilted(12.0), tilted(12.0))


@pytest.mark.slow
def test_a_wandering_strip_over_planar_ground_at_45_deg():
    """
    Seed 30, heading 45, 1 deg wander.

    Where a mirror orientation once sank the attitude check (kappa1 55 % off), the estimate is
    within 10 % with the attitude reference kept.
    """
    flight, events = run_in_memory(FlightSpec(corner_px=10.0, heading_deg=45.0,
                                              attitude_noise_deg=1.0, attitude_error_deg=0.05,
                                              seed=30))
    last = [e for e in events if isinstance(e, Estimate)][-1]
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['degraded_rel'])
    assert last.method == 'phi_trend+bz_trend/attitude_reference/level_flight' and last.detected


@pytest.mark.slow
@pytest.mark.parametrize('corner_px,seed', [(5.0, 41), (5.0, 42), (0.0, 43)])
def test_wandering_badly_published_attitude(corner_px, seed):
    """
    1 deg of real wander, published 3 deg off.

    The attitude is dropped and the phi trend drowns in the wander (std 30-80 % of a 5 px signal),
    but the chained b_z cancels the real rotations, so 5 px is found within 5 % and 0 px is not
    flagged.
    """
    spec = FlightSpec(corner_px=corner_px, attitude_noise_deg=1.0, attitude_error_deg=3.0,
                      seed=seed, **dict(SMALL, frames=17))   # 6-7 pairs
    flight, events = run_in_memory(spec)
    last = [e for e in events if isinstance(e, Estimate)][-1]
    assert last.method == 'phi_trend+bz_trend/straight_flight/level_flight'
    five_px = kappa1_from_corner_px(5.0, spec.width, spec.height, spec.K)
    assert last.kappa1_phi_std > 0.2 * five_px
    assert last.kappa1_bz_std < 0.05 * five_px
    assert abs(last.kappa1 - flight.kappa1) < TOL['sigma_cover'] * last.kappa1_std
    if corner_px:
        assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['wander_rel'])
        assert last.detected
    else:
        assert abs(last.corner_distortion_px) < 0.5 and not last.detected


@pytest.mark.slow
def test_lens_of_r5_only_keeps_the_trends_together():
    """
    A 15 px corner made wholly of an r^5 term, which the kappa1 model lacks.

    The phi and b_z trends still agree (so the Brighton disagreement is not explained by the lens
    shape) and the corner comes out within 10 %.
    """
    base = FlightSpec(seed=44, **dict(SMALL, frames=17))
    r_c = corner_radius_norm(base.width, base.height, base.K)
    spec = FlightSpec(seed=44, kappa1=0.0, kappa2=15.0 / base.focal_px / r_c**5,
                      **dict(SMALL, frames=17))
    flight, events = run_in_memory(spec)
    assert flight.truth()['corner_distortion_px'] == pytest.approx(15.0)
    last = [e for e in events if isinstance(e, Estimate)][-1]
    assert abs(last.kappa1_phi - last.kappa1_bz) < 3 * np.hypot(last.kappa1_phi_std,
                                                                last.kappa1_bz_std)
    assert last.corner_distortion_px == pytest.approx(15.0, rel=TOL['degraded_rel'])
    assert last.detected


REALISTIC = dict(corner_px=15.0, attitude_noise_deg=0.3, frame_overlap=0.7, gps_noise_m=1.0)


def strips_and_last(events):
    records = [e for e in events if isinstance(e, PairRecord)]
    return len({r.strip_id for r in records}), len(records), \
        [e for e in events if isinstance(e, Estimate)][-1]


@pytest.mark.slow
def test_a_photo_lawnmower_matches_its_strips_side_by_side_into_one_block():
    """
    Three strips of photos flown back and forth are matched side by side and joined.

    Every keyframe of a later strip is matched with keyframes of the strip beside it. Joined
    by the points they share, the chained cameras of all three strips lie where the flight
    put them, up to one similarity (within 5 % of the base between photos).
    """
    spec = FlightSpec(corner_px=0.0, seed=3, strips=3, frames=6, frame_overlap=0.65,
                      frame_period_s=2.0, **{k: v for k, v in SMALL.items() if k != 'frames'})
    pairs = []
    pipes = []
    flight, events = run_in_memory(spec, on_pair=pairs.append, pipes=pipes)
    assert pipes[0].photo_rate and strips_and_last(events)[0] == 3
    strip_of = {s: p.strip_id for p in pairs for s in (p.stamp_left_ns, p.stamp_right_ns)}
    for pair in pairs:
        assert bool(pair.side) == (pair.strip_id > 1)
        assert all(strip_of[m.other_stamp_ns] < pair.strip_id and len(m.idx_own) >= 30
                   for m in pair.side)
    problem = _Problem(pairs, spec.K[0, 0], 1e-3, False, 0.01, 'kappa1', 1500)
    assert problem.root == [0, 0, 0]
    stamps = [s for chain, _ in problem.chains for s in chain.stamps]
    truth = flight.position((np.array(stamps) - spec.start_ns) / 1e9)
    _, _, _, inlier = _similarity(problem.C0, truth)
    scale, rot, shift, _ = _similarity(problem.C0, truth, rounds=1)
    base_m = np.median(np.linalg.norm(np.diff(truth[:6], axis=0), axis=1))
    error_m = np.linalg.norm(scale * problem.C0 @ rot.T + shift - truth, axis=1)
    assert inlier.all() and error_m.max() < 0.05 * base_m


@pytest.mark.slow
def test_a_video_lawnmower_stays_at_the_video_rate_through_its_turns():
    """
    The frames of a banked turn are refused (tilt).

    The next strip's first keyframe follows the last one taken before the turn, not a keyframe the
    frame before. It used to switch the whole flight to photo-rate SIFT (3000 keypoints, 4x the
    time per keyframe).
    """
    spec = FlightSpec(corner_px=10.0, seed=31, strips=2, frames=16, turn_bank_deg=35.0,
                      **{k: v for k, v in SMALL.items() if k != 'frames'})
    pipes = []
    _, events = run_in_memory(spec, pipes=pipes)
    assert 'tilt' in reasons(events)
    assert not pipes[0].photo_rate and pipes[0].tracker is not None
    strips, _, _ = strips_and_last(events)
    assert strips >= 2


@pytest.mark.slow
@pytest.mark.parametrize('seed', [1, 2])
def test_a_strip_at_the_target_overlap_with_gps_noise_stays_one_strip(seed):
    """
    12 photos at exactly the 70 % target overlap, 1 m of GPS noise.

    A frame skipped at a predicted 0.71 used to leave the next one below min_overlap and split the
    strip (4 strips, no b_z fit, flag down). The skipped frame is kept and taken when it is nearer
    the target.
    """
    spec = FlightSpec(frames=12, seed=seed, **REALISTIC)
    pipes = []
    flight, events = run_in_memory(spec, pipes=pipes)
    assert pipes[0].regime_chosen  # every frame a keyframe: photos, a second apart
    strips, pairs, last = strips_and_last(events)
    assert strips == 1 and pairs >= spec.frames - 2
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected


@pytest.mark.slow
def test_photos_a_second_apart_stay_tracked_after_a_lost_frame():
    """
    12 photos a second apart at 70 % overlap are tracked (KLT), not described (SIFT).

    Their keyframes are as far apart in the image as video-rate ones. A frame lost upstream
    later leaves two keyframes 2 s apart: that must not switch the rest of the flight to
    full-resolution SIFT (0.9 s per keyframe); the strip goes on across the loss.
    """
    spec = FlightSpec(frames=12, seed=1, **REALISTIC)
    pipes = []
    flight, events = run_in_memory(spec, pipes=pipes, lost_frames=(8,))
    pipe = pipes[0]
    assert pipe.regime_chosen and not pipe.photo_rate and not pipe.photo_seconds_apart
    assert pipe.tracker is not None and pipe.matcher.max_features == make_params().max_features
    strips, pairs, last = strips_and_last(events)  # the 40 % overlap across the loss pairs
    assert (strips, pairs) == (1, spec.frames - 2) and not reasons(events)
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected


@pytest.mark.slow
@pytest.mark.parametrize('frames,overlap,period_s,seed', [(12, 0.7, 1.0, 4), (60, 0.95, 0.2, 3)])
def test_farmland_is_tracked_to_the_strip_tolerance(frames, overlap, period_s, seed):
    """
    Fields with faint stripes (``terrain='fields'``): photos a second apart, and 5 Hz video.

    With the corners' bar at 1 % of the strongest corner (a field's corner), a tilled field
    kept few corners to track: these strips gave one pair, and kappa1 21 % off. Every pair is
    oriented now, on one strip, kappa1 within the strip tolerance.
    """
    spec = FlightSpec(frames=frames, frame_overlap=overlap, frame_period_s=period_s,
                      corner_px=15.0, seed=seed, terrain='fields')
    flight, events = run_in_memory(spec)
    strips, pairs, last = strips_and_last(events)
    assert strips == 1 and not reasons(events)
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel'])


FARMLAND = {  # a fixed wing's photos 2 s apart over farmland (seeds of the farmland block)
    'seed 504, 5 px': dict(frame_overlap=0.62, pitch_deg=5.2, roll_amplitude_deg=4.75,
                           gps_alt_drift_m=21.5, texture_contrast=0.94, heading_deg=172.0,
                           corner_px=5.0, seed=504),
    'seed 502, 10 px, fainter': dict(frame_overlap=0.634, pitch_deg=7.65,
                                     roll_amplitude_deg=6.52, gps_alt_drift_m=14.0,
                                     texture_contrast=0.699, heading_deg=12.05,
                                     corner_px=10.0, seed=502),
}


@pytest.mark.slow
@pytest.mark.parametrize('strip', FARMLAND)
def test_farmland_photos_keep_their_keypoints_and_lose_their_false_matches(strip):
    """
    14 photos over farmland, 62-63 % overlap, the camera pitched 5-8 deg and rolling 5-6.5.

    Seed 504: another field's corner along the flight line passes the epipolar RANSAC (SIFT,
    5-11 % of a pair's matches); with them the strip came out at 2.2 px; the relief bound
    drops them. Seed 502, fainter (contrast 0.7): at OpenCV's SIFT contrast threshold a photo
    gave 1100-1400 keypoints of its 16000, and the neighbours' test alone left the strip at
    12.2 px; with more keypoints, the false matches that slid less than the relief bound
    (10-300 px, 0.2-7 % of a pair) took it to 5.1 px, undetected. Now both: every pair kept,
    kappa1 within the strip tolerance (502: 3 %) and detected.
    """
    spec = FlightSpec(frames=14, frame_period_s=2.0, gps_noise_m=1.0, attitude_noise_deg=0.3,
                      attitude_error_deg=1.0, terrain='fields', **FARMLAND[strip])
    flight, events = run_in_memory(spec)
    strips, pairs, last = strips_and_last(events)
    assert (strips, pairs) == (1, spec.frames - 1) and not reasons(events)
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected


@pytest.mark.slow
def test_a_pose_origin_at_the_camera_loses_no_frame():
    """
    Poses relative to the first camera (z = 0 there, as VIO starts).

    The height above ground comes from the first pair's images (H = B / b_x), so no frame is
    rejected and the keyframes are those of the same flight with poses above the ground.
    """
    spec = FlightSpec(corner_px=8.0, seed=2, pose_origin='first_camera', **SMALL)
    flight, events = run_in_memory(spec)
    _, reference = run_in_memory(FlightSpec(corner_px=8.0, seed=2, **SMALL))
    assert reasons(events) == []
    strips, pairs, last = strips_and_last(events)
    assert (strips, pairs) == strips_and_last(reference)[:2]
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected


@pytest.mark.slow
@pytest.mark.parametrize('pitch_deg,roll_deg', [(12.0, 0.0), (8.0, 8.0)])
def test_a_tilted_fixed_wing_strip_is_estimated(pitch_deg, roll_deg):
    """
    Nose 12 deg up (or 8 deg up and rolling +-8 deg).

    Within the 15 deg gate, and the linear trends hold on the tilted pairs (the b_z tilt nuisance
    takes the steady pitch).
    """
    spec = FlightSpec(corner_px=8.0, seed=3, pitch_deg=pitch_deg, roll_amplitude_deg=roll_deg,
                      **SMALL)
    flight, events = run_in_memory(spec)
    assert reasons(events) == []
    _, _, last = strips_and_last(events)
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected
    assert abs(last.kappa1 - flight.kappa1) < TOL['sigma_cover'] * last.kappa1_std


@pytest.mark.slow
def test_positions_without_an_attitude_rest_on_the_images():
    """
    A compact camera with GPS and no attitude, nose 12 deg up.

    No frame is refused on a tilt it cannot know, the phi reference is the straight-flight
    assumption, and kappa1 is found (the b_z trend and the image rotations carry it).
    """
    spec = FlightSpec(corner_px=8.0, seed=3, pitch_deg=12.0, **SMALL)
    flight, events = run_in_memory(spec, attitude_known=False)
    assert reasons(events) == []
    _, _, last = strips_and_last(events)
    assert last.method.endswith('/straight_flight/level_flight')
    assert last.attitude_reason == 'no pose attitude for every pair'
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected


@pytest.mark.slow
def test_an_accurate_pose_altitude_takes_a_hunting_altitude_out_of_the_bz_trend():
    """
    The altitude swings 2 m at 80 m (an altitude hold hunting), no attitude published.

    Level flight reads the swing as distortion in b_z (78 % off here); an altitude stated to
    5 cm that agrees with the image scale becomes the b_z reference and takes it out. The same
    altitude drifting 30 m over the strip (a consumer GPS) is dropped with the reason.
    """
    spec = FlightSpec(corner_px=8.0, seed=2, altitude_wander_m=2.0, **dict(SMALL, frames=17))
    params = make_params({'altitude_accuracy_m': 0.05})
    flight, events = run_in_memory(spec, params, attitude_known=False)
    _, _, last = strips_and_last(events)
    assert last.method == 'phi_trend+bz_trend/straight_flight/altitude_reference'
    assert last.kappa1_bz == pytest.approx(flight.kappa1, rel=TOL['strip_rel'])
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel'])
    drifting = FlightSpec(**{**spec.__dict__, 'gps_alt_drift_m': 30.0})
    _, events = run_in_memory(drifting, params, attitude_known=False)
    _, _, last = strips_and_last(events)
    assert last.method.endswith('/level_flight')
    assert last.altitude_reason.startswith('pose altitude disagrees with the image scale')


@pytest.mark.slow
def test_a_yaw_jump_of_the_published_attitude_does_not_end_the_strip():
    """
    The autopilot's heading jumps 20 deg for two seconds (a senseFly 'Heading' is the GPS track).

    The pose says the camera turned, the images say it did not, the strip goes on.
    """
    from scipy.spatial.transform import Rotation

    jump = Rotation.from_euler('z', 20.0, degrees=True).as_matrix()

    def published(t_s, rot):
        return jump @ rot if 8.0 <= t_s <= 10.0 else rot

    spec = FlightSpec(corner_px=8.0, seed=7, **SMALL)
    flight, events = run_in_memory(spec, published_rotation=published)
    strips, pairs, last = strips_and_last(events)
    assert strips == 1 and pairs >= (spec.frames - 1) // 2  # every pair kept
    assert last.kappa1 == pytest.approx(flight.kappa1, rel=TOL['strip_rel']) and last.detected


@pytest.mark.slow
@pytest.mark.parametrize('corner_after_px', [None, 15.0])
def test_a_lens_change_is_found_where_it_happened(corner_after_px):
    """
    10 px, then a knock to 15 px at frame 26 of 50.

    One change, placed in the pair holding it or the next one (so the new window keeps no image of
    the old lens), found within 6 keyframes, and the estimate after it is of the new lens alone.
    The same flight without the knock raises no alarm.
    """
    change = {} if corner_after_px is None else dict(change_at_frame=26,
                                                     corner_px_after=corner_after_px)
    spec = FlightSpec(**{**SMALL, 'frames': 50}, corner_px=10.0, seed=5, **change)
    flight, events = run_in_memory(spec)
    changes = [e for e in events if isinstance(e, LensChangeRecord)]
    estimates = [e for e in events if isinstance(e, Estimate)]
    if corner_after_px is None:
        assert changes == [] and 'since_change' not in estimates[-1].method
        return
    truth = flight.truth()['change']
    assert len(changes) == 1
    found = changes[0]
    assert found.before_ns <= truth['stamp_ns'] <= found.after_ns
    keyframe_stamps = sorted({e.stamp_ns for e in estimates})
    delay = keyframe_stamps.index(found.stamp_ns) - keyframe_stamps.index(found.after_ns)
    assert 0 < delay <= 6
    assert found.corner_before_px == pytest.approx(10.0, rel=0.1)
    assert found.corner_after_px == pytest.approx(15.0, rel=0.1)
    last = estimates[-1]
    assert last.method.endswith('/since_change')
    assert last.kappa1 == pytest.approx(truth['kappa1_after'], rel=TOL['strip_rel'])
