"""
Benchmark on real photographs: the Brighton Beach survey.

The Brighton Beach survey (DJI Phantom 3, 18 images, 3 strips) imported with ``radist
import-images`` at 1600 px width, replayed, and the estimated radial profile compared in pixels
with the COLMAP reference self-calibration of ``info.json``.

    python scripts/bench_brighton.py [--data ../shared/data/brighton_beach]

Writes docs/brighton_profile.png and the brighton section of docs/benchmarks.md.
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402

from radist_ros.core.conventions import polynomial_profile_px, radial_profile_px  # noqa: E402
from radist_ros.core.params import load_params_file  # noqa: E402
from radist_ros.offline.geotag import import_images  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
WIDTH_PX = 1600
CONFIGS = {'defaults (config/monitor.yaml)': ROOT / 'config' / 'monitor.yaml'}


def reference_profile(info: dict, radii_px: np.ndarray) -> np.ndarray:
    """COLMAP RADIAL (distorted = ideal (1 + k1 r^2 + k2 r^4)) as r_ideal - r_dist in px."""
    ref = info['colmap_reference']
    scale = WIDTH_PX / ref['size'][0]
    params = ref['params']
    return polynomial_profile_px([params['k1'], params['k2']], radii_px, params['f'] * scale)


def run(data: Path, work: Path) -> dict:
    """Import, replay with each configuration; per configuration the summary's numbers."""
    bag = work / 'brighton'
    imported = import_images(data / 'images', bag, WIDTH_PX)
    results = {'import': {k: imported[k] for k in ('images', 'width_px', 'height_px',
                                                   'focal_px', 'focal_source')}}
    for i, (label, params) in enumerate(CONFIGS.items()):
        summary = replay_bag(bag, load_params_file(params), work / f'replay{i}')
        results[label] = summary
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', type=Path, default=ROOT.parent / 'shared' / 'data' /
                        'brighton_beach')
    args = parser.parse_args()
    info = json.loads((args.data / 'info.json').read_text())
    with tempfile.TemporaryDirectory() as tmp:
        results = run(args.data, Path(tmp))
    imp = results.pop('import')
    f = imp['focal_px']
    corner = float(np.hypot(imp['width_px'] - 1, imp['height_px'] - 1) / 2)
    radii = np.linspace(0, corner, 200)
    ref = reference_profile(info, radii)

    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(radii, ref, 'k-', label='COLMAP reference (18 images, f 1123 px)')
    lines = ['| configuration | strips | pairs | corner correction, px (+-1 sigma) | '
             'phi trend alone, px | b_z trend alone, px | per strip, px | detected |',
             '|---|---|---|---|---|---|---|---|']

    def corner_px(kappa1):
        return radial_profile_px(kappa1, np.array([corner]), f)[0]

    for i, (label, s) in enumerate(results.items()):
        est = s['flight_estimate']
        prof = radial_profile_px(est['kappa1'], radii, f)
        band = np.abs(radial_profile_px(est['kappa1_std'], radii, f))
        ax.plot(radii, prof, color=f'C{i}', label=f'radist, {label}')
        ax.fill_between(radii, prof - band, prof + band, color=f'C{i}', alpha=0.2)
        strips = ', '.join(f'{e["corner_distortion_px"]:.1f} ({e["pairs"]} pairs)'
                           for e in s['strip_estimates'])
        lines.append(f'| {label} | {s["strips"]} | {s["pairs"]} | '
                     f'{est["corner_distortion_px"]:.1f} +- {est["corner_distortion_std_px"]:.1f}'
                     f' | {corner_px(est["kappa1_phi"]):.1f} +- '
                     f'{abs(corner_px(est["kappa1_phi_std"])):.1f} | '
                     f'{corner_px(est["kappa1_bz"]):.1f} +- '
                     f'{abs(corner_px(est["kappa1_bz_std"])):.1f} | {strips} | {s["detected"]} |')
    ax.axhline(0, color='grey', linewidth=0.6)
    ax.set_xlabel(f'distorted radius, px (image {imp["width_px"]}x{imp["height_px"]})')
    ax.set_ylabel('r_ideal - r_dist, px (- = pincushion)')
    ax.set_title('Brighton Beach: radial profile, radist vs COLMAP')
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ROOT / 'docs' / 'brighton_profile.png', dpi=110)
    section = '\n'.join([
        '## Real photographs: Brighton Beach (DJI Phantom 3)', '',
        'Command: `python scripts/bench_brighton.py`. The 18 JPEGs of '
        '`../shared/data/brighton_beach` imported with `radist import-images --width 1600` '
        f'(f = {f:.0f} px from {imp["focal_source"]}, DJI gimbal attitude), replayed, the '
        'estimate over all oriented pairs (`flight_estimate`). Corner of the 1600x900 image: '
        f'radius {corner:.0f} px. The COLMAP reference gives {ref[-1]:.1f} px there in this '
        'sign (README of the data: a shift of +17 to +21 px outwards, pincushion, over the '
        'focal lengths its adjustment cannot tell apart).', f'Machine: {machine()}.', '',
        *lines, '', '![profile](brighton_profile.png)', ''])
    update_benchmarks_md(section + '\n', 'brighton')
    print(section)


if __name__ == '__main__':
    main()
