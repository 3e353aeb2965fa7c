"""
Benchmark the self-calibrating adjustment of a 9-keyframe window, on one core.

The refinement issue's budget: a window of 9 keyframes adjusted in at most 1 s on one core.
The windows are the first 8 pairs (9 keyframes) of strips of the realistic block
(``bench_realistic.realistic_spec``: tilted fixed wing, GPS drift, photo overlap), 10 and
20 px at the corner, as the default pipeline made them. Each window is refined as a replay
does (:func:`radist_ros.core.window.refine_window`, default parameters: kappa1, then
kappa1+kappa2 by BIC, the priors reweighted when contradicted, the phi-prior test), the best
of :data:`REPEATS` runs, with numpy's BLAS and OpenCV held to one thread.

    python scripts/bench_window.py [--jobs 2]

The strips are simulated in ``--jobs`` processes; the timing runs in this one, alone. Writes
the window section of docs/benchmarks.md.
"""

import os

for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'  # before numpy: one core

import argparse  # noqa: E402
import copy  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from multiprocessing import Pool  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import feed_flight, machine  # noqa: E402
from bench_realistic import SEEDS, realistic_spec  # noqa: E402

from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.pipeline import Pipeline  # noqa: E402
from radist_ros.core.records import Camera  # noqa: E402
from radist_ros.core.window import estimate_window, refine_window  # noqa: E402
from radist_ros.offline.analysis import FlightAnalysis  # noqa: E402
from radist_ros.offline.simulate import Flight  # noqa: E402

KEYFRAMES = 9
CORNERS = (10.0, 20.0)
REPEATS = 3


def window_of(case: tuple[int, float]) -> dict:
    """Simulate one realistic strip and return its first window of :data:`KEYFRAMES`."""
    import cv2
    cv2.setNumThreads(1)
    seed, corner = case
    spec = realistic_spec(seed, corner)
    flight = Flight(spec)
    params = make_params({'refine_adjustment': False})
    analysis = FlightAnalysis(params)
    pipeline = Pipeline(params, Camera(spec.width, spec.height, spec.K),
                        on_pair=analysis.keep_pair)
    feed_flight(pipeline, flight)
    pairs = analysis.current_lens_pairs()
    strip = [p for p in pairs if p.strip_id == pairs[0].strip_id][:KEYFRAMES - 1]
    return {'seed': seed, 'corner_px': corner, 'pairs': strip, 'camera': pipeline.camera}


def time_window(window: dict) -> dict:
    """Refine the window :data:`REPEATS` times; the best time and the (same) result."""
    params = make_params()
    camera = window['camera']
    linear = estimate_window(window['pairs'], camera, params, window['pairs'][-1].stamp_right_ns)
    best, refined = float('inf'), None
    for _ in range(REPEATS):
        pairs = copy.deepcopy(window['pairs'])  # the refinement re-orients pairs in place
        started = time.perf_counter()
        refined = refine_window(pairs, camera, params, linear.estimate, linear.attitude)
        best = min(best, time.perf_counter() - started)
    return {'seconds': best, 'refined': refined}


def all_windows(jobs: int) -> list[dict]:
    """Return the window of every strip (:data:`CORNERS` x the realistic seeds)."""
    cases = [(seed, corner) for corner in CORNERS for seed in SEEDS]
    with Pool(jobs) as pool:
        return pool.map(window_of, cases)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    windows = all_windows(parser.parse_args().jobs)
    rows = ['| strip | keyframes | corner, px (truth) | sigma, px | model | trusted | time, s |',
            '|---|---|---|---|---|---|---|']
    seconds, errors = [], []
    for window in windows:
        timed = time_window(window)
        refined = timed['refined']
        seconds.append(timed['seconds'])
        truth = window['corner_px']  # the simulated lens, at the same corner radius
        errors.append(abs(refined.corner_distortion_px - truth) / truth)
        rows.append(f'| seed {window["seed"]}, {window["corner_px"]:g} px | '
                    f'{len(window["pairs"]) + 1} | {refined.corner_distortion_px:.2f} '
                    f'({truth:.2f}) | {refined.corner_distortion_std_px:.2f} | {refined.model} '
                    f'| {refined.trusted} | {timed["seconds"]:.2f} |')
        print(rows[-1], flush=True)
    section = '\n'.join([
        '## Self-calibrating adjustment of a 9-keyframe window', '',
        'Command: `python scripts/bench_window.py`. The first 9 keyframes of each strip of the '
        f'realistic block at {" and ".join(f"{c:g}" for c in CORNERS)} px (seeds '
        f'{SEEDS.start}-{SEEDS.stop - 1}), refined as a replay does (default parameters), on '
        f'one core (BLAS and OpenCV one thread); the best of {REPEATS} runs.',
        f'Machine: {machine()}.', '',
        f'- Time per window: median {np.median(seconds):.2f} s, worst {np.max(seconds):.2f} s '
        '(budget 1 s on one core).',
        f'- |corner error|: median {100 * np.median(errors):.1f} %, worst '
        f'{100 * np.max(errors):.1f} %.', '', *rows, ''])
    update_benchmarks_md(section + '\n', 'window')
    print(section)


if __name__ == '__main__':
    main()
