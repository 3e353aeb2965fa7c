"""
Latency benchmark: time per keyframe at 1280x960 on one core (decode -> estimate).

Rows: the default (KLT tracks) and each option tried for it, on a video-rate strip (every other
frame a keyframe) and on 20 seeded strips of photos a second apart (every frame a keyframe, as
the live test's 1 Hz camera). Frames are rendered first, wrapped in real sensor_msgs/Image
(mono8) or CompressedImage (jpeg) rosbags messages, then decoded and fed to the Pipeline like
the replay does. Per keyframe it times decode, feature extraction (KLT: tracking included),
matching and the rest (orientation, chaining, estimate, refinement). Writes the latency section
of docs/benchmarks.md.

    python scripts/bench_latency.py
"""

import os

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402

from radist_ros.bags import io as bagio  # noqa: E402
from radist_ros.bags.messages import compressed_to_gray, image_to_gray  # noqa: E402
from radist_ros.core.conventions import quaternion_xyzw_from_matrix  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.pipeline import Pipeline  # noqa: E402
from radist_ros.core.records import Camera  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec  # noqa: E402


def timed(fn, bucket):
    def wrapper(*args):
        t = time.perf_counter()
        out = fn(*args)
        bucket.append(time.perf_counter() - t)
        return out
    return wrapper


def run(overrides: dict, compressed: bool, frames) -> dict:
    spec = frames['spec']
    pipe = Pipeline(make_params(overrides), Camera(spec.width, spec.height, spec.K))
    extract, match = [], []
    matcher = pipe.tracker or pipe.matcher
    matcher.extract = timed(matcher.extract, extract)
    matcher.match = timed(matcher.match, match)
    rows = []
    poses, pose_i = frames['poses'], 0
    for stamp, msg in frames['compressed' if compressed else 'raw']:
        while pose_i < len(poses) and poses[pose_i][0] <= stamp + 30_000_000:
            s, position, rot = poses[pose_i]
            pipe.add_pose(s, position, quaternion_xyzw_from_matrix(rot))
            pose_i += 1
        n_extract, n_match, keyframes = len(extract), len(match), pipe.keyframes
        t0 = time.perf_counter()
        gray = compressed_to_gray(msg) if compressed else image_to_gray(msg)
        t1 = time.perf_counter()
        pipe.add_image(stamp, gray)
        t2 = time.perf_counter()
        if pipe.keyframes > keyframes and len(match) > n_match:  # a keyframe that made a pair
            e, m = sum(extract[n_extract:]), sum(match[n_match:])
            rows.append((t1 - t0, e, m, t2 - t1 - e - m, t2 - t0))
    return {'rows': np.array(rows), 'kappa1': pipe.latest_estimate.kappa1,
            'truth': frames['truth']}


# (label, parameter overrides, images): the default first, then each option tried
OPTIONS = (
    ('**klt (default): 800 corners at 0.5 scale, tracked**', {}, ('mono8', 'jpeg')),
    ('sift, 800 keypoints at 0.35 scale (the old default)', {'feature_method': 'sift'},
     ('mono8', 'jpeg')),
    ('sift, 500 keypoints at 0.25 scale', {'feature_method': 'sift', 'max_features': 500,
                                           'feature_scale': 0.25}, ('mono8',)),
    ('orb, 800 keypoints at full scale', {'feature_method': 'orb'}, ('mono8',)),
    ('akaze, 800 keypoints at 0.5 scale', {'feature_method': 'akaze'}, ('mono8',)),
)


# 1 Hz photos at 70 % overlap: the live test's strip (seeds 1-10) and with the attitude and GPS
# noise of test_pipeline's REALISTIC strips (seeds 1-10)
PHOTO_SPECS = tuple(FlightSpec(frames=12, frame_overlap=0.7, corner_px=15.0, seed=seed, **extra)
                    for extra in ({}, {'attitude_noise_deg': 0.3, 'gps_noise_m': 1.0})
                    for seed in range(1, 11))
PHOTO_OPTIONS = (
    ('**klt (default): 800 corners at 0.5 scale, tracked**', {}),
    ('sift, 3000 keypoints at 0.35 scale (the photo regime klt switched to before)',
     {'feature_method': 'sift'}),
)
# the same 1 Hz photos over farmland (terrain='fields', seeds 1-10), where few corners stand out
FARMLAND_SPECS = tuple(FlightSpec(frames=12, frame_overlap=0.7, corner_px=15.0, seed=seed,
                                  terrain='fields') for seed in range(1, 11))


def rendered(spec: FlightSpec) -> dict:
    """Render the flight: its frames as Image and CompressedImage messages, poses, truth."""
    flight = Flight(spec)
    images = list(flight.images())
    return {'spec': spec, 'poses': list(flight.poses()), 'truth': flight.kappa1,
            'raw': [(s, bagio.image_msg(s, g)) for s, g in images],
            'compressed': [(s, bagio.compressed_msg(s, g)) for s, g in images]}


def photo_rate_lines(specs: tuple[FlightSpec, ...], title: str, strips: str) -> list[str]:
    """Time and score 1 Hz photo strips: times over all their keyframes, errors per strip."""
    lines = ['', f'#### {title}', '',
             f'{len(specs)} simulated strips of 12 frames 1 s apart at 70 % overlap '
             f'(15 px at the corner): {strips}. Times over all their '
             'keyframes that made a pair, median (90th percentile); the absolute kappa1 error '
             "of each strip's last estimate, median and worst.", '',
             '| features | decode | features | matching | orientation + estimate | total | '
             'kappa1 error, absolute: median (worst) |', '|---|---|---|---|---|---|---|']
    for label, overrides in PHOTO_OPTIONS:
        rows, errors = [], []
        for spec in specs:
            r = run(overrides, False, rendered(spec))
            rows.append(r['rows'])
            errors.append(abs(r['kappa1'] - r['truth']) / r['truth'])
        rows = np.concatenate(rows)
        med, p90 = 1000 * np.median(rows, axis=0), 1000 * np.percentile(rows, 90, axis=0)
        cells = ' | '.join(f'{m:.0f} ({p:.0f})' for m, p in zip(med, p90, strict=True))
        lines.append(f'| {label} | {cells} | {100 * np.median(errors):.2f} % '
                     f'({100 * max(errors):.2f} %) |')
        print(lines[-1], flush=True)
    return lines


def main():
    cv2.setNumThreads(1)
    frames = rendered(FlightSpec(corner_px=15.0, frames=41, seed=21))
    lines = ['### Latency per keyframe (1280x960, one core)', '',
             f'Machine: {machine()}; `cv2.setNumThreads(1)`, OMP/OpenBLAS 1 thread.', '',
             'Command: `python scripts/bench_latency.py`. A 41-frame simulated strip (15 px '
             'at the corner, frames 1 s apart at 85 % overlap: every other frame a keyframe), '
             '20 keyframe pairs per row; times in ms, median (90th '
             'percentile); kappa1 error of the strip\'s last estimate. For klt the '
             'features column holds the tracking (the matching is the epipolar RANSAC).', '',
             '| features | image | decode | features | matching | orientation + estimate | '
             'total | kappa1 error |', '|---|---|---|---|---|---|---|---|']
    for label, overrides, images in OPTIONS:
        for image in images:
            r = run(overrides, image == 'jpeg', frames)
            med = 1000 * np.median(r['rows'], axis=0)
            p90 = 1000 * np.percentile(r['rows'], 90, axis=0)
            cells = ' | '.join(f'{m:.0f} ({p:.0f})' for m, p in zip(med, p90, strict=True))
            error = 100 * (r['kappa1'] - r['truth']) / r['truth']
            lines.append(f'| {label} | {image} | {cells} | {error:+.2f} % |')
            print(lines[-1], flush=True)
    lines += photo_rate_lines(PHOTO_SPECS, 'Photos a second apart (every frame a keyframe)',
                              "seeds 1-10 as the loaded-CPU live test's strip, seeds 1-10 "
                              'with 0.3 deg attitude noise and 1 m GPS noise')
    lines += photo_rate_lines(FARMLAND_SPECS, 'The same over farmland',
                              "seeds 1-10 over terrain='fields' (fields with faint stripes "
                              'between dark tracks, few strong corners)')
    section = '\n'.join(lines) + '\n'
    update_benchmarks_md(section, 'latency')
    print(section)


if __name__ == '__main__':
    main()
