"""
Benchmark the line-based estimator (Ahmed & Farag's straightness) on rendered roads.

Each flight: the default simulated camera (1280x960, f = 1100 px, 15 px at the corner), eight
straight roads at seeded angles over flat ground (``FlightSpec(roads=8, relief_m=0)``), five
frames of which three (every second) are used, as ``test/core/test_lines.py`` has them.
Twenty seeds, in parallel processes. Per flight: kappa1's error, its jackknife sigma, the
error in sigmas, the chains used and their RMS straightness; and the same roads through a lens
without distortion (three frames): the corner it finds (px, paper sign) and its sigma.

    python scripts/bench_lines.py [--jobs N]

Writes the lines section of docs/benchmarks.md.
"""

import argparse
import os
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402

from radist_ros.core.conventions import corner_distortion_px  # noqa: E402
from radist_ros.core.lines import kappa1_from_lines  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec  # noqa: E402

SEEDS = range(1, 21)
TARGET = 0.05  # the refinement issue: within 5 % of the truth


def run(seed: int) -> dict:
    """Estimate one seed's 15 px flight (three frames of five) and its lens-free twin."""
    spec = FlightSpec(corner_px=15.0, frames=5, roads=8, relief_m=0.0, seed=seed)
    flight = Flight(spec)
    est = kappa1_from_lines([gray for _, gray in flight.images()][::2], spec.K)
    zero_spec = FlightSpec(corner_px=0.0, frames=3, roads=8, relief_m=0.0, seed=seed)
    zero = kappa1_from_lines([gray for _, gray in Flight(zero_spec).images()], spec.K)
    to_corner_px = corner_distortion_px(1.0, spec.width, spec.height, spec.K)
    return {'seed': seed, 'error': est.kappa1 / flight.kappa1 - 1.0,
            'sigma': est.kappa1_std / flight.kappa1,
            'z': (est.kappa1 - flight.kappa1) / est.kappa1_std, 'chains': est.chains,
            'rms_px': est.rms_px, 'zero_px': zero.kappa1 * to_corner_px,
            'zero_sigma_px': zero.kappa1_std * to_corner_px}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    with Pool(args.jobs) as pool:
        rows = pool.map(run, SEEDS)
    errors = np.abs([r['error'] for r in rows])
    covered = sum(abs(r['z']) < 2 for r in rows)
    zero = np.abs([r['zero_px'] for r in rows])
    zero_covered = sum(abs(r['zero_px']) < 2 * r['zero_sigma_px'] for r in rows)
    section = '\n'.join([
        '## Line-based estimate on rendered roads', '',
        'Command: `python scripts/bench_lines.py`. Per flight: eight straight roads over flat '
        'ground, three 1280x960 images (f = 1100 px, 15 px at the corner), '
        '`lines.kappa1_from_lines`: chains of LSD segments, their edges to sub-pixel, the '
        'kappa1 that straightens them (soft-L1, then Cauchy at the residuals\' robust sigma), '
        'a jackknife sigma over chains.', f'Machine: {machine()}.', '',
        f'- Error: median {np.median(errors):.2%}, worst {errors.max():.2%}; within '
        f'{TARGET:.0%} on {int(np.sum(errors <= TARGET))} of {len(rows)}; within 2 sigma on '
        f'{covered} of {len(rows)}. Without distortion (three frames, the same roads): '
        f'{np.median(zero):.2f} px at the corner median, worst {zero.max():.2f} px, within 2 '
        f'sigma of none on {zero_covered} of {len(rows)}.', '',
        '| seed | error | sigma | error / sigma | chains | RMS straightness, px '
        '| no lens: corner, px |',
        '|---|---|---|---|---|---|---|',
        *(f'| {r["seed"]} | {r["error"]:+.2%} | {r["sigma"]:.2%} | {r["z"]:+.2f} | '
          f'{r["chains"]} | {r["rms_px"]:.3f} | {r["zero_px"]:+.2f} +- '
          f'{r["zero_sigma_px"]:.2f} |' for r in rows), ''])
    update_benchmarks_md(section + '\n', 'lines')
    print(section)


if __name__ == '__main__':
    main()
