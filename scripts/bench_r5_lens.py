"""
Lens outside the model: do the phi and b_z trends part when the distortion is mostly r^5.

The method fits kappa1 alone (``x_ideal = x_d (1 + kappa1 r^2)``). The Brighton Beach lens is
mostly r^5 at the corner (COLMAP's k2 r^4 is 2.5x its k1 r^2), and there the two trends disagree.
This renders a 15 px corner correction made of 0 %, 70 % and 100 % r^5 (the simulator's
``kappa2``), steady attitude, default strip, and reports both trends in corner pixels.
Writes the r5_lens section of docs/benchmarks.md.

    python scripts/bench_r5_lens.py [--jobs 2]
"""

import argparse
import os
import sys
from multiprocessing import Pool
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import feed_flight, machine  # noqa: E402

from radist_ros.core.conventions import corner_distortion_px, corner_radius_norm  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.pipeline import Pipeline  # noqa: E402
from radist_ros.core.records import Camera  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec  # noqa: E402

CORNER_PX = 15.0
R5_SHARES = (0.0, 0.7, 1.0)
SEEDS = (1, 2)


def run_strip(case):
    import cv2
    cv2.setNumThreads(1)
    share, seed = case
    base = FlightSpec(seed=seed)
    r_c = corner_radius_norm(base.width, base.height, base.K)
    total = CORNER_PX / base.focal_px / r_c          # kappa1 r^2 + kappa2 r^4 at the corner
    spec = FlightSpec(seed=seed, kappa1=(1 - share) * total / r_c**2,
                      kappa2=share * total / r_c**4)
    pipe = Pipeline(make_params(), Camera(spec.width, spec.height, spec.K))
    est = feed_flight(pipe, Flight(spec))

    def px(k):
        return corner_distortion_px(k, spec.width, spec.height, spec.K)

    return share, seed, px(est.kappa1), abs(px(est.kappa1_std)), px(est.kappa1_phi), \
        abs(px(est.kappa1_phi_std)), px(est.kappa1_bz), abs(px(est.kappa1_bz_std))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    cases = [(share, seed) for share in R5_SHARES for seed in SEEDS]
    with Pool(args.jobs) as pool:
        rows = pool.map(run_strip, cases)
    lines = ['### Lens outside the model: r^5 share of a 15 px corner', '',
             f'Machine: {machine()}.', '',
             'Command: `python scripts/bench_r5_lens.py`. Default strip, attitude steady '
             '(0.1 deg) and published well (0.05 deg); corner correction in px (+- 1 sigma).',
             '', '| r^5 share | seed | best | phi trend | b_z trend |', '|---|---|---|---|---|']
    for share, seed, best, best_s, phi, phi_s, bz, bz_s in rows:
        lines.append(f'| {100 * share:.0f} % | {seed} | {best:.1f} +- {best_s:.1f} | '
                     f'{phi:.1f} +- {phi_s:.1f} | {bz:.1f} +- {bz_s:.2f} |')
    section = '\n'.join(lines) + '\n'
    update_benchmarks_md(section, 'r5_lens')
    print(section)


if __name__ == '__main__':
    main()
