"""
The realistic block: 24 seeded simulated strips with what real flights showed, all at once.

Corner distortion 0, 5, 10, 20 px x 6 seeds. Each strip draws, from its seed: a fixed wing's
steady pitch (5-12 deg) and roll oscillation (0-8 deg), 1 m of GPS noise, a GPS altitude drift
of 0-30 m over the strip, a pose origin at the first camera for every other seed, photo-rate
capture (62-72 % forward overlap, 2 s apart, 14 photos), a terrain contrast of 0.4-1, 0.3 deg
of attitude wander published 1 deg off, and a heading of 0-180 deg. Each strip runs the default
Pipeline fed in memory, like the accuracy benchmark; its pairs are then estimated as a replay
does after the flight (`FlightAnalysis`): the linear trends over all of them, the
self-calibrating adjustment (`refined`), and the one a replay publishes (`published`: the
adjustment when it is trusted and agrees, `radist_ros/core/publish.py`).

    python scripts/bench_realistic.py [--jobs 2] [--first-seed 600 --seeds 3] [--terrain fields]

Writes docs/benchmark_realistic.json and the realistic section of docs/benchmarks.md; with
another ``--first-seed``, a check block out of sample: docs/benchmark_realistic_seedN.json
and the section printed only; with ``--terrain fields`` the same strips over farmland (few
strong corners, faint stripes: the Seneca survey's ground), docs/benchmark_realistic_fields.json
and the section printed only.
"""

import argparse
import itertools
import json
import os
import sys
from collections import Counter
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import feed_flight, machine  # noqa: E402

from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.pipeline import Pipeline  # noqa: E402
from radist_ros.core.publish import choose_published  # noqa: E402
from radist_ros.core.records import Camera  # noqa: E402
from radist_ros.core.threads import use_one_thread  # noqa: E402
from radist_ros.offline.analysis import FlightAnalysis  # noqa: E402
from radist_ros.offline.simulate import TERRAINS, Flight, FlightSpec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CORNERS = (0.0, 5.0, 10.0, 20.0)
SEEDS = range(500, 506)


def realistic_spec(seed: int, corner_px: float, terrain: str = 'mixed') -> FlightSpec:
    """Draw the realism of one strip from its seed (the same for every corner and terrain)."""
    rng = np.random.default_rng(seed)
    return FlightSpec(
        corner_px=corner_px, seed=seed, frames=14, frame_period_s=2.0,
        frame_overlap=float(rng.uniform(0.62, 0.72)), pitch_deg=float(rng.uniform(5, 12)),
        roll_amplitude_deg=float(rng.uniform(0, 8)), gps_noise_m=1.0,
        gps_alt_drift_m=float(rng.uniform(0, 30)),
        pose_origin='first_camera' if seed % 2 else 'ground',
        texture_contrast=float(rng.uniform(0.4, 1.0)), attitude_noise_deg=0.3,
        attitude_error_deg=1.0, heading_deg=float(rng.uniform(0, 180)), terrain=terrain)


def run_strip(case):
    use_one_thread()  # as a parallel replay's workers
    seed, corner, terrain = case
    spec = realistic_spec(seed, corner, terrain)
    flight = Flight(spec)
    params = make_params()
    analysis = FlightAnalysis(params)
    pipe = Pipeline(params, Camera(spec.width, spec.height, spec.K),
                    on_pair=analysis.keep_pair)
    est = feed_flight(pipe, flight)
    _, published, refined = analysis.combined_estimates(pipe.camera)
    row = {'seed': seed, 'corner_px': corner, 'truth': flight.kappa1,
           'spec': {k: getattr(spec, k) for k in ('pitch_deg', 'roll_amplitude_deg',
                                                  'gps_alt_drift_m', 'pose_origin',
                                                  'frame_overlap', 'texture_contrast',
                                                  'heading_deg', 'terrain')},
           'frames_rejected': dict(pipe.frames_rejected), 'keyframes': pipe.keyframes,
           'refined': refined.as_dict() if refined else None,
           'flight': {'kappa1': published.kappa1, 'kappa1_std': published.kappa1_std,
                      'corner_distortion_px': published.corner_distortion_px,
                      'corner_distortion_std_px': published.corner_distortion_std_px,
                      'method': published.method, 'detected': published.test_passed}
           if published else None,
           'published': choose_published(published, refined, params).as_dict()
           if published else None}
    if est is None:
        return {**row, 'kappa1': float('nan'), 'kappa1_std': float('nan'), 'detected': False,
                'pairs': 0, 'method': 'none'}
    return {**row, 'kappa1': est.kappa1, 'kappa1_std': est.kappa1_std,
            'detected': est.detected, 'pairs': est.pairs_in_window, 'method': est.method}


def report(results, raw_name: str, options: str) -> str:
    distorted = [r for r in results if r['corner_px'] >= 10]
    err = np.array([abs(r['kappa1'] - r['truth']) / r['truth'] for r in distorted])
    zero = [r for r in results if r['corner_px'] == 0]
    five_up = [r for r in results if r['corner_px'] >= 5]
    z = np.array([abs(r['kappa1'] - r['truth']) / r['kappa1_std'] for r in results])
    lines = [
        f'### Realistic block ({len(results)} strips'
        f'{", over farmland" if results[0]["spec"]["terrain"] == "fields" else ""})', '',
        f'Machine: {machine()}.', '',
        f'Command: `python scripts/bench_realistic.py{options}` (raw numbers in '
        f'`docs/{raw_name}`; what each strip draws: the script\'s docstring). '
        'Targets of the real-flights issue in brackets.', '',
        f'- >= 10 px: median |kappa1 error| {100 * np.nanmedian(err):.1f} %, 90th percentile '
        f'{100 * np.nanpercentile(err, 90):.1f} %, worst {100 * np.nanmax(err):.1f} % '
        '(median <= 3 %).',
        f'- 0 px strips without detection: {sum(not r["detected"] for r in zero)} of '
        f'{len(zero)} (all).',
        f'- >= 5 px strips detected: {sum(r["detected"] for r in five_up)} of {len(five_up)} '
        '(>= 95 %).',
        f'- Error within 2 published sigma: {int(np.sum(z < 2))} of {len(z)} (>= 95 %); '
        f'|error| / sigma median {np.nanmedian(z):.2f}, max {np.nanmax(z):.2f}.',
        f'- Pairs per strip: median {int(np.median([r["pairs"] for r in results]))} '
        f'(of 13: the photos after the first).',
        *refined_lines(results),
    ]
    for r in results:
        if (r['corner_px'] == 0) == r['detected'] or not np.isfinite(r['kappa1']):
            lines.append(f'  - {r["corner_px"]:g} px seed {r["seed"]}: detected {r["detected"]}, '
                         f'kappa1 {r["kappa1"]:.4g} (truth {r["truth"]:.4g}), {r["pairs"]} '
                         f'pairs, rejected {r["frames_rejected"] or "none"}, {r["spec"]}')
    return '\n'.join(lines) + '\n'


def refined_lines(results) -> list[str]:
    """
    Report each strip's self-calibrating adjustment, its trends and the published estimate.

    The self-calibrating adjustment of each strip's pairs, the linear trends over all pairs,
    and the one of the two a replay publishes after the flight.
    """
    rows = [r for r in results if r['refined']]
    trusted = [r for r in rows if r['refined']['trusted']]
    seconds = np.median([r['refined']['seconds'] for r in rows])
    models = Counter(r['refined']['model'] for r in rows)
    lines = [f'- Self-calibrating adjustment after the flight: {len(rows)} strips adjusted, '
             f'{len(trusted)} trusted, models chosen {dict(models)}; median {seconds:.1f} s.']
    for name, pick in (('adjustment', lambda r: r['refined']),
                       ('trends', lambda r: r['flight']),
                       ('published', lambda r: r.get('published'))):
        # corners, not kappa1: the adjustment may choose kappa1+kappa2 (refine_model auto)
        chosen = [(r, pick(r)) for r in results if pick(r) and r['corner_px'] >= 10]
        err = [abs(e['corner_distortion_px'] - r['corner_px']) / r['corner_px']
               for r, e in chosen]
        z = [abs(pick(r)['corner_distortion_px'] - r['corner_px'])
             / abs(pick(r)['corner_distortion_std_px']) for r in results if pick(r)]
        lines.append(f'  - {name}: >= 10 px median |corner error| {100 * np.median(err):.1f} %, '
                     f'worst {100 * np.max(err):.1f} %; within 2 sigma {sum(v < 2 for v in z)} '
                     f'of {len(z)}')
    published = [r for r in results if r.get('published')]
    sources = Counter(r['published']['source'] for r in published)
    lines.append(f'  - published after the flight: {dict(sources)}; 0 px without detection '
                 f'{sum(not r["published"]["detected"] for r in published if r["corner_px"] == 0)}'
                 f' of {sum(r["corner_px"] == 0 for r in published)}, >= 5 px detected '
                 f'{sum(r["published"]["detected"] for r in published if r["corner_px"] >= 5)} '
                 f'of {sum(r["corner_px"] >= 5 for r in published)}')
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--first-seed', type=int, default=SEEDS[0])
    parser.add_argument('--seeds', type=int, default=len(SEEDS), help='seeds from the first')
    parser.add_argument('--terrain', choices=TERRAINS, default='mixed')
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    cases = list(itertools.product(seeds, CORNERS, [args.terrain]))
    with Pool(args.jobs) as pool:
        results = sorted(pool.imap_unordered(run_strip, cases),
                         key=lambda r: (r['seed'], r['corner_px']))
    the_block = seeds == SEEDS and args.terrain == 'mixed'
    raw_name = 'benchmark_realistic.json' if the_block else \
        f'benchmark_realistic_{args.terrain}.json' if args.terrain != 'mixed' else \
        f'benchmark_realistic_seed{args.first_seed}.json'
    options = ''.join(f' --{name} {value}' for name, value, default in (
        ('first-seed', args.first_seed, SEEDS[0]), ('seeds', args.seeds, len(SEEDS)),
        ('terrain', args.terrain, 'mixed')) if value != default)
    section = report(results, raw_name, options)
    (ROOT / 'docs' / raw_name).write_text(json.dumps(results, indent=1, default=float))
    if the_block:
        update_benchmarks_md(section, 'realistic')
    print(section)


if __name__ == '__main__':
    main()
