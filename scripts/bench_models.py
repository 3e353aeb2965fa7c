"""
Benchmark the model comparison on rendered strips whose lens is known.

Each strip: the default simulated camera (1280x960, f = 1100 px), 25 frames at 85 % overlap,
seeded, through ``radist replay`` in memory with ``compare_models`` on. Two lenses, five seeds
each: the paper's kappa1 alone (15 px at the corner) and a moustache (kappa1 and kappa2 of
opposite signs, the correction model ``x_i = x_d (1 + kappa1 r^2 + kappa2 r^4)``: +25 px of
kappa1 and -10 px of kappa2 at the corner). Per strip: the model chosen (BIC), the BIC margin of
the one-term model, the chosen model's largest profile error over the image against the truth
(px), and the comparison's time (four adjustments of the longest strip, up to 9 keyframes, one
process). Writes the models section of docs/benchmarks.md.

    python scripts/bench_models.py
"""

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402

from radist_ros.core.adjustment import MODELS  # noqa: E402
from radist_ros.core.conventions import corner_radius_norm  # noqa: E402
from radist_ros.core.lens_models import Kappa  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag  # noqa: E402

SEEDS = range(5)
BASE = FlightSpec(frames=25)
R_CORNER = corner_radius_norm(BASE.width, BASE.height, BASE.K)


def _per_corner(px: float, power: int) -> float:
    """Coefficient of ``r^power`` in the correction that gives ``px`` at the corner."""
    return px / BASE.focal_px / R_CORNER**(power + 1)


LENSES = {'kappa1 (15 px)': (_per_corner(15.0, 2), 0.0),
          'moustache (+25 / -10 px)': (_per_corner(25.0, 2), _per_corner(-10.0, 4))}


def profile_px(model_class, coefficients, radii_norm):
    """Return ``r_ideal - r_dist`` (px) of a correction model at distorted radii."""
    factor, _ = model_class(*coefficients).scale(radii_norm**2)
    return (factor - 1.0) * radii_norm * BASE.focal_px


def run(lens: str, seed: int, root: Path) -> dict:
    kappa1, kappa2 = LENSES[lens]
    spec = FlightSpec(frames=BASE.frames, kappa1=kappa1, corner_px=None, kappa2=kappa2,
                      seed=seed)
    bag = write_flight_bag(Flight(spec), root / f'{seed}_{kappa2 != 0}')
    summary = replay_bag(bag, make_params({'compare_models': True}), root / f'out{seed}',
                         report=False)
    comparison = summary['model_comparison']
    fits = {f['model']: f for f in comparison['fits']}
    chosen = fits[comparison['chosen']]
    radii = np.linspace(0.0, R_CORNER, 100)
    error = profile_px(MODELS[chosen['model']][0], chosen['coefficients'], radii) - \
        profile_px(Kappa, (kappa1, kappa2), radii)
    return {'lens': lens, 'seed': seed, 'chosen': comparison['chosen'],
            'kappa1_margin': fits['kappa1']['bic'] - chosen['bic'],
            'profile_max_px': float(np.max(np.abs(error))),
            'seconds': comparison['seconds']}


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for lens in LENSES:
            for seed in SEEDS:
                rows.append(run(lens, seed, Path(tmp)))
                print(json.dumps(rows[-1]), flush=True)
    table = ['| lens | seed | chosen | BIC(kappa1) - BIC(chosen) | profile error, px (max) | '
             'seconds |', '|---|---|---|---|---|---|']
    table += [f'| {r["lens"]} | {r["seed"]} | {r["chosen"]} | {r["kappa1_margin"]:.1f} | '
              f'{r["profile_max_px"]:.3f} | {r["seconds"]:.1f} |' for r in rows]
    section = '\n'.join([
        '## Correction models compared', '',
        'Command: `python scripts/bench_models.py`. Rendered 25-frame strips (1280x960, f = 1100 '
        'px) replayed with `compare_models`: the longest strip (up to 9 keyframes) adjusted with '
        'kappa1, kappa1+kappa2, hyperbolic and division on the same observations, the smallest '
        'BIC chosen. Profile error: the chosen model against the true lens over the image. '
        'Seconds: the four adjustments, one process.', f'Machine: {machine()}.', '', *table,
        ''])
    update_benchmarks_md(section + '\n', 'models')
    print(section)


if __name__ == '__main__':
    main()
