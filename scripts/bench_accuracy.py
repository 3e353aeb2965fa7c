"""
Accuracy benchmark: 60 seeded simulated strips, monitor estimate vs truth vs Duan eq. (11).

Grid: corner distortion 0, 5, 10, 20, 40 px x heading 0, 45, 90 deg x attitude wander 0.1, 1 deg
x published attitude error 0.05, 3 deg (default 25-frame strip, 1280x960, f = 1100 px).
Each strip runs the same Pipeline as `radist replay`, fed in memory (no bag I/O). The paper's
endpoint estimator is eq. (11) on the window's pairs re-oriented without correction. The
self-calibrating adjustment refines the same window as a replay does (`refine_window`, default
parameters: kappa1, or kappa1+kappa2 when BIC prefers it); its error is taken at the image corner
(the correction there against the lens's), which for kappa1 alone is kappa1's relative error.
Writes docs/benchmark_accuracy.json and the accuracy section of docs/benchmarks.md; with
--seed-offset N, a fresh set of strips (seeds N..N+59) to docs/benchmark_accuracy_seedN.json.

    python scripts/bench_accuracy.py [--jobs 2] [--quick] [--seed-offset N]
"""

import argparse
import copy
import itertools
import json
import os
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import feed_flight, machine  # noqa: E402

from radist_ros.core.chaining import chain  # noqa: E402
from radist_ros.core.estimation import endpoint_kappa1  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.pipeline import Pipeline  # noqa: E402
from radist_ros.core.records import Camera  # noqa: E402
from radist_ros.core.refinement import orient_pair  # noqa: E402
from radist_ros.core.threads import use_one_thread  # noqa: E402
from radist_ros.core.window import estimate_window, refine_window  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CORNERS = (0.0, 5.0, 10.0, 20.0, 40.0)
HEADINGS = (0.0, 45.0, 90.0)
NOISES = (0.1, 1.0)
ERRORS = (0.05, 3.0)


def run_strip(case):
    use_one_thread()  # as a parallel replay's workers
    seed, corner, heading, noise, error = case
    spec = FlightSpec(corner_px=corner, heading_deg=heading, attitude_noise_deg=noise,
                      attitude_error_deg=error, seed=seed)
    flight = Flight(spec)
    pipe = Pipeline(make_params(), Camera(spec.width, spec.height, spec.K))
    est = feed_flight(pipe, flight)
    pairs = list(pipe.window)
    linear = estimate_window(pairs, pipe.camera, pipe.params, pairs[-1].stamp_right_ns)
    refined = refine_window(copy.deepcopy(pairs), pipe.camera, pipe.params, linear.estimate,
                            linear.attitude, pipe.params.flight_adjustment_max_tracks)
    for pair in pairs:  # the paper's estimator works on the uncorrected orientation
        orient_pair(pair, 0.0, spec.focal_px, pipe.params.robust_scale_px)
    rows = chain(pairs)
    steps = len(pairs)
    b_mean = rows[-1, 0] / steps
    end_phi, end_bz = endpoint_kappa1(rows[-1, 3], rows[-1, 2], steps, 1.0, b_mean)
    return {'seed': seed, 'corner_px': corner, 'heading_deg': heading,
            'attitude_noise_deg': noise, 'attitude_error_deg': error, 'truth': flight.kappa1,
            'kappa1': est.kappa1, 'kappa1_std': est.kappa1_std, 'kappa1_phi': est.kappa1_phi,
            'kappa1_phi_std': est.kappa1_phi_std, 'kappa1_bz': est.kappa1_bz,
            'kappa1_bz_std': est.kappa1_bz_std,
            'detected': est.detected, 'method': est.method, 'pairs': est.pairs_in_window,
            'endpoint_phi': end_phi, 'endpoint_bz': end_bz,
            'truth_corner_px': flight.corner_distortion_px(),
            'refined_corner_px': refined.corner_distortion_px if refined else float('nan'),
            'refined_corner_std_px': refined.corner_distortion_std_px if refined else float('nan'),
            'refined_model': refined.model if refined else '',
            'refined_trusted': bool(refined and refined.trusted),
            'refined_seconds': refined.seconds if refined else float('nan')}


def rel_errors(rows, key):
    if key == 'refined_corner_px':
        return np.array([abs(r[key] - r['truth_corner_px']) / r['truth_corner_px']
                         for r in rows])
    return np.array([abs(r[key] - r['truth']) / r['truth'] for r in rows])


def describe(rows, key):
    e = rel_errors(rows, key)
    return f'{100 * np.median(e):.1f} % / {100 * np.percentile(e, 90):.1f} %'


def report(results, quick):
    distorted = [r for r in results if r['corner_px'] >= 10]
    good = [r for r in distorted if r['attitude_noise_deg'] == 0.1 or
            r['attitude_error_deg'] == 0.05]
    hard = [r for r in distorted if r['attitude_noise_deg'] == 1.0 and
            r['attitude_error_deg'] == 3.0]
    zero = [r for r in results if r['corner_px'] == 0]
    five_up = [r for r in results if r['corner_px'] >= 5]
    five_up_good = [r for r in five_up if not (r['attitude_noise_deg'] == 1.0 and
                                               r['attitude_error_deg'] == 3.0)]
    z_hard = [abs(r['kappa1'] - r['truth']) / r['kappa1_std'] for r in hard]
    z_all = np.array([abs(r['kappa1'] - r['truth']) / r['kappa1_std'] for r in results])
    lines = [
        f'### Accuracy ({len(results)} strips{", quick subset" if quick else ""})', '',
        f'Machine: {machine()}.', '',
        'Command: `python scripts/bench_accuracy.py` (raw numbers in '
        '`docs/benchmark_accuracy.json`). Median / 90th percentile of |kappa1 error| / kappa1:',
        '',
        '| strips | n | monitor kappa1 (best) | monitor phi trend | monitor b_z trend | '
        'self-calibrating adjustment (corner) | Duan eq. 11 (phi)_n | Duan eq. 11 (b_z)_n |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for name, rows in (('>= 10 px, attitude steady (0.1 deg) or published well (0.05 deg)',
                        good), ('>= 10 px, wander 1 deg and published error 3 deg', hard)):
        if rows:
            lines.append(f'| {name} | {len(rows)} | {describe(rows, "kappa1")} | '
                         f'{describe(rows, "kappa1_phi")} | {describe(rows, "kappa1_bz")} | '
                         f'{describe(rows, "refined_corner_px")} | '
                         f'{describe(rows, "endpoint_phi")} | '
                         f'{describe(rows, "endpoint_bz")} |')
    z_refined = np.array([abs(r['refined_corner_px'] - r['truth_corner_px'])
                          / r['refined_corner_std_px'] for r in distorted])
    lines += ['', f'- Self-calibrating adjustment, >= 10 px strips: |corner error| / sigma median '
              f'{np.median(z_refined):.2f}, within 2 sigma {int(np.sum(z_refined < 2))} of '
              f'{len(distorted)}; trusted {sum(r["refined_trusted"] for r in distorted)} of '
              f'{len(distorted)}; models '
              f'{", ".join(sorted({r["refined_model"] for r in distorted}))}; '
              f'{np.median([r["refined_seconds"] for r in distorted]):.1f} s per strip '
              '(median, with the other job beside it).']
    lines += [f'- 0 px strips without detection: {sum(not r["detected"] for r in zero)} of '
              f'{len(zero)}.',
              f'- >= 5 px strips detected: {sum(r["detected"] for r in five_up)} of '
              f'{len(five_up)} (all regimes); {sum(r["detected"] for r in five_up_good)} of '
              f'{len(five_up_good)} outside the 1 deg / 3 deg regime.']
    if z_hard:
        lines.append(f'- 1 deg / 3 deg regime: |error| / published std median '
                     f'{np.median(z_hard):.2f}, max {np.max(z_hard):.2f}; within 2 std: '
                     f'{sum(z < 2 for z in z_hard)} of {len(z_hard)}.')
    lines.append(f'- All strips: |error| / published std median {np.median(z_all):.2f}, '
                 f'90th percentile {np.percentile(z_all, 90):.2f}, max {np.max(z_all):.2f}; '
                 f'within 2 std: {int(np.sum(z_all < 2))} of {len(z_all)}.')
    used = sum('/attitude_reference' in r['method'] for r in results)
    lines.append(f'- Attitude reference used in {used} of {len(results)} strips (dropped where '
                 'the published attitude disagreed with the image rotations).')
    for r in zero:
        if r['detected']:
            lines.append(f'  - false detection: heading {r["heading_deg"]:g}, wander '
                         f'{r["attitude_noise_deg"]:g}, error {r["attitude_error_deg"]:g}')
    missed = [r for r in five_up if not r['detected']]
    for r in missed:
        lines.append(f'  - missed: {r["corner_px"]:g} px, heading {r["heading_deg"]:g}, wander '
                     f'{r["attitude_noise_deg"]:g}, error {r["attitude_error_deg"]:g}')
    return '\n'.join(lines) + '\n'


def update_benchmarks_md(section: str, marker: str) -> None:
    path = ROOT / 'docs' / 'benchmarks.md'
    text = path.read_text() if path.exists() else '# Benchmarks\n'
    begin, end = f'<!-- {marker} -->', f'<!-- /{marker} -->'
    block = f'{begin}\n{section}{end}'
    if begin in text:
        text = text[:text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip() + '\n\n' + block + '\n'
    path.write_text(text)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--quick', action='store_true', help='heading 0 only (20 strips)')
    parser.add_argument('--seed-offset', type=int, default=0,
                        help='add to every seed: a fresh set of strips, to check the figures '
                             'out of sample (writes docs/benchmark_accuracy_seedN.json only)')
    args = parser.parse_args()
    headings = HEADINGS[:1] if args.quick else HEADINGS
    cases = [(args.seed_offset + i, *c)
             for i, c in enumerate(itertools.product(CORNERS, headings, NOISES, ERRORS))]
    with Pool(args.jobs) as pool:
        results = []
        for r in pool.imap_unordered(run_strip, cases):
            results.append(r)
            err = abs(r['kappa1'] - r['truth']) / r['truth'] if r['truth'] else r['kappa1']
            print(f'{len(results):3d}/{len(cases)} corner {r["corner_px"]:4.0f} px heading '
                  f'{r["heading_deg"]:3.0f} wander {r["attitude_noise_deg"]} err '
                  f'{r["attitude_error_deg"]}: rel err {err:.3f} detected {r["detected"]} '
                  f'{r["method"]}', flush=True)
    results.sort(key=lambda r: r['seed'])
    (ROOT / 'docs').mkdir(exist_ok=True)
    section = report(results, args.quick)
    if args.seed_offset:
        name = f'benchmark_accuracy_seed{args.seed_offset}.json'
        (ROOT / 'docs' / name).write_text(json.dumps(results, indent=1))
    else:
        (ROOT / 'docs' / 'benchmark_accuracy.json').write_text(json.dumps(results, indent=1))
        update_benchmarks_md(section, 'accuracy')
    print(section)


if __name__ == '__main__':
    main()
