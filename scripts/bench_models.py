"""
Benchmark the model comparison on rendered strips whose lens is known.

Each strip: the default simulated camera (1280x960, f = 1100 px), 25 frames at 85 % overlap,
seeded, through ``radist replay`` in memory with ``compare_models`` on. Four lenses, five seeds
each: the paper's kappa1 alone (15 px at the corner); a moustache (kappa1 and kappa2 of
opposite signs, the correction model ``x_i = x_d (1 + kappa1 r^2 + kappa2 r^4)``: +25 px of
kappa1 and -10 px of kappa2 at the corner); and a hyperbolic and a division lens with the same
two numbers as their coefficients (``FlightSpec.lens``). Per strip: the model chosen (BIC), the
BIC margin of the one-term model, the chosen model's largest profile error over the image
against the truth (px), and the comparison's time (four adjustments of the longest strip, up
to 16 keyframes, one process).

And, without images, how far apart the models are: each model fitted to each true lens over
the image (:func:`radist_ros.core.lens_models.convert`), its largest error (px): the two-term
models stay a few hundredths of a pixel apart, so where the comparison picks another two-term
model than the true one, its profile is as good. Writes the models section of
docs/benchmarks.md.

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
from radist_ros.core.lens_models import convert  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag  # noqa: E402

SEEDS = range(5)
BASE = FlightSpec(frames=25)
R_CORNER = corner_radius_norm(BASE.width, BASE.height, BASE.K)
PROFILE_TARGET_PX = 0.3  # the refinement issue's bound on the chosen profile's error


def _per_corner(px: float, power: int) -> float:
    """Coefficient of ``r^power`` in the correction that gives ``px`` at the corner."""
    return px / BASE.focal_px / R_CORNER**(power + 1)


# name: (FlightSpec.lens, kappa1, kappa2)
LENSES = {'kappa1 (15 px)': ('kappa', _per_corner(15.0, 2), 0.0),
          'moustache (+25 / -10 px)': ('kappa', _per_corner(25.0, 2), _per_corner(-10.0, 4)),
          'hyperbolic (+25 / -10)': ('hyperbolic', _per_corner(25.0, 2), _per_corner(-10.0, 4)),
          'division (+25 / -10)': ('division', _per_corner(25.0, 2), _per_corner(-10.0, 4))}
TRUE_MODEL = dict(zip(LENSES, ('kappa1', 'kappa1+kappa2', 'hyperbolic', 'division')))


def lens_spec(lens: str, seed: int = 0) -> FlightSpec:
    """Return the strip of one benchmark lens."""
    model, kappa1, kappa2 = LENSES[lens]
    return FlightSpec(frames=BASE.frames, kappa1=kappa1, corner_px=None, kappa2=kappa2,
                      lens=model, seed=seed)


def profile_px(model, radii_norm):
    """Return ``r_ideal - r_dist`` (px) of a correction model at distorted radii."""
    factor, _ = model.scale(radii_norm**2)
    return (factor - 1.0) * radii_norm * BASE.focal_px


def separations() -> list[str]:
    """Tabulate the largest error (px) of each model fitted to each true lens over the image."""
    fits = {name: (cls, {'kappa2': 0.0} if name == 'kappa1' else {})
            for name, (cls, _) in MODELS.items()}
    table = ['| true lens | ' + ' | '.join(fits) + ' |', '|---' * (len(fits) + 1) + '|']
    for lens in LENSES:
        spec = lens_spec(lens)
        truth = spec.lens_model(spec.true_kappa1())
        errors = [convert(truth, cls, BASE.width, BASE.height, BASE.K, **fixed).max_px
                  for cls, fixed in fits.values()]
        table.append(f'| {lens} | ' + ' | '.join(f'{e:.3f}' for e in errors) + ' |')
    return table


def run(lens: str, seed: int, root: Path) -> dict:
    spec = lens_spec(lens, seed)
    bag = write_flight_bag(Flight(spec), root / f'{seed}_{spec.lens}_{spec.kappa2 != 0}')
    summary = replay_bag(bag, make_params({'compare_models': True}), root / f'out{seed}',
                         report=False)
    comparison = summary['model_comparison']
    fits = {f['model']: f for f in comparison['fits']}
    chosen = fits[comparison['chosen']]
    radii = np.linspace(0.0, R_CORNER, 100)
    error = profile_px(MODELS[chosen['model']][0](*chosen['coefficients']), radii) - \
        profile_px(spec.lens_model(spec.true_kappa1()), radii)
    return {'lens': lens, 'seed': seed, 'chosen': comparison['chosen'],
            'tied': comparison['tied'],
            'kappa1_margin': fits['kappa1']['bic'] - chosen['bic'],
            'true_margin': fits[TRUE_MODEL[lens]]['bic'] - chosen['bic'],
            'profile_max_px': float(np.max(np.abs(error))),
            'seconds': comparison['seconds']}


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for lens in LENSES:
            for seed in SEEDS:
                rows.append(run(lens, seed, Path(tmp)))
                print(json.dumps(rows[-1]), flush=True)
    table = ['| lens | seed | chosen | tied with it (BIC within 2) | BIC(kappa1) - BIC(chosen) '
             '| BIC(true model) - BIC(chosen) | profile error, px (max) | seconds |',
             '|---|---|---|---|---|---|---|---|']
    table += [f'| {r["lens"]} | {r["seed"]} | {r["chosen"]} | '
              f'{", ".join(r["tied"][1:]) or "none"} | {r["kappa1_margin"]:.1f} | '
              f'{r["true_margin"]:.1f} | {r["profile_max_px"]:.3f} | {r["seconds"]:.1f} |'
              for r in rows]
    matched = sum(r['chosen'] == TRUE_MODEL[r['lens']] for r in rows)
    tied = sum(r['chosen'] != TRUE_MODEL[r['lens']] and TRUE_MODEL[r['lens']] in r['tied']
               for r in rows)
    beaten = [r['true_margin'] for r in rows if TRUE_MODEL[r['lens']] not in r['tied']]
    close = sum(r['profile_max_px'] <= PROFILE_TARGET_PX for r in rows)
    seconds = [r['seconds'] for r in rows]
    section = '\n'.join([
        '## Correction models compared', '',
        'Command: `python scripts/bench_models.py`. Rendered 25-frame strips (1280x960, f = 1100 '
        'px) replayed with `compare_models`: the longest strip (up to 16 keyframes) adjusted with '
        'kappa1, kappa1+kappa2, hyperbolic and division on the same observations and sigmas '
        '(those of the richest model, kappa1+kappa2, with its own trimming, and the level '
        'flight its heights show), the smallest '
        'BIC chosen. Profile error: the chosen model against the true lens over the image. '
        'Seconds: the four adjustments, one process.', f'Machine: {machine()}.', '',
        f'- The true model chosen on {matched} of {len(rows)} strips, tied with the chosen one '
        f'(BIC within 2) on {tied}, beaten by more on {len(beaten)}'
        + (f' (by {", ".join(f"{m:.1f}" for m in beaten)})' if beaten else '') +
        f'; the chosen profile within '
        f'{PROFILE_TARGET_PX} px of the truth over the image on {close} of {len(rows)}; '
        f'comparison time median {np.median(seconds):.1f} s, worst {np.max(seconds):.1f} s.',
        '', *table,
        '', 'How far apart the models are, without images: each model fitted to each true lens '
        'over the image (`lens_models.convert`, a 41 x 41 lattice), its largest error in px. '
        'The two-term models stay within 0.02-0.04 px of each other on these lenses. The '
        'comparison tells them apart on most strips (about 10^4 observations weigh such a '
        'difference against 0.03 px of matching noise), but not on every one; where it '
        'picks another two-term model, that model is as close to the truth over the image '
        'as the true one would be.', '', *separations(), ''])
    update_benchmarks_md(section + '\n', 'models')
    print(section)


if __name__ == '__main__':
    main()
