"""The real panel: every strip of ../shared/data imported, replayed with the default parameters
and compared with the COLMAP block reference as pixel profiles.

Strips: Seneca A, B, C (senseFly Swinglet, NIR, fixed wing; `strips` of its info.json) each on
its own, and the Brighton Beach survey (DJI Phantom 3, three strips) as one flight. Each is
imported with `radist import-images --width 1600` and replayed with `config/monitor.yaml`.
Per strip: the corner correction +- sigma against the reference's, the RMS of the profile
difference over the image (centre to corner), the detection, frames used and rejected by
reason, run time. A pycolmap self-calibration of the same single strip is not in this table yet.

    python scripts/bench_real.py [--data ../shared/data]

Writes the real_panel section of docs/benchmarks.md.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402

from radist_ros.bags.io import BagError  # noqa: E402
from radist_ros.core.conventions import polynomial_profile_px, radial_profile_px  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.offline.geotag import import_images  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
WIDTH_PX = 1600


def seneca_strips(data: Path) -> dict[str, list[Path]]:
    """Strip name -> its photos, from the 'IMG_a-IMG_b' ranges of info.json."""
    info = json.loads((data / 'info.json').read_text())
    strips = {}
    for name, text in info['strips'].items():
        first, last = text.split(',')[0].split('-')
        strips[f'Seneca {name}'] = sorted(p for p in (data / 'images').glob('*.jpg')
                                          if first <= p.stem <= last)
    return strips


def reference_px(data: Path, radii_px: np.ndarray) -> np.ndarray:
    """The COLMAP reference as r_ideal - r_dist (px, + = barrel) at distorted radii of the
    1600 px image (COLMAP RADIAL: distorted = ideal (1 + k1 r^2 + k2 r^4)).
    """
    ref = json.loads((data / 'info.json').read_text())['colmap_reference']
    if 'params' in ref:  # Brighton: the run's own image size
        k, f = [ref['params']['k1'], ref['params']['k2']], ref['params']['f'] * WIDTH_PX / \
            ref['size'][0]
    else:
        k, f = [ref['k1'], ref['k2']], ref['f_px_at_1600']
    return polynomial_profile_px(k, radii_px, f)


def run_strip(photos: list[Path], work: Path) -> tuple[dict, dict, float]:
    folder = work / 'photos'
    folder.mkdir()
    for photo in photos:
        (folder / photo.name).symlink_to(photo.resolve())
    imported = import_images(folder, work / 'bag', WIDTH_PX)
    started = time.perf_counter()
    try:
        summary = replay_bag(work / 'bag', make_params(), work / 'out', report=False)
    except BagError:  # no estimate: the summary says why
        summary = json.loads((work / 'out' / 'summary.json').read_text())
    return imported, summary, time.perf_counter() - started


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', type=Path, default=ROOT.parent / 'shared' / 'data')
    args = parser.parse_args()
    panel = {name: (args.data / 'seneca', photos)
             for name, photos in seneca_strips(args.data / 'seneca').items()}
    panel['Brighton Beach (3 strips)'] = (
        args.data / 'brighton_beach', sorted((args.data / 'brighton_beach' / 'images').glob(
            '*.[jJ][pP][gG]')))
    lines = ['| strip | photos | corner, px (+-1 sigma) | reference corner, px | profile RMS, px '
             '| within 2 sigma | detected | keyframes / pairs / strips | rejected | replay, s |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for name, (data, photos) in panel.items():
        with tempfile.TemporaryDirectory() as tmp:
            imported, s, seconds = run_strip(photos, Path(tmp))
        f = imported['focal_px']
        corner = float(np.hypot(imported['width_px'] - 1, imported['height_px'] - 1) / 2)
        radii = np.linspace(0.0, corner, 200)
        ref = reference_px(data, radii)
        est = s['flight_estimate'] or s['last_estimate']
        if est:
            ours = radial_profile_px(est['kappa1'], radii, f)
            sigma = abs(est['corner_distortion_std_px'])
            rms = float(np.sqrt(np.mean((ours - ref)**2)))
            got = f'{est["corner_distortion_px"]:.1f} +- {sigma:.1f}'
            within = abs(est['corner_distortion_px'] - ref[-1]) <= 2 * sigma
            detected = est['test_passed']
        else:
            got, rms, within, detected = 'none', float('nan'), False, False
        rejected = ', '.join(f'{k} {v}' for k, v in sorted(s['frames_rejected'].items()))
        lines.append(f'| {name} | {len(photos)} | {got} | {ref[-1]:.1f} | {rms:.1f} | {within} '
                     f'| {detected} | {s["frames_used"]} / {s["pairs"]} / {s["strips"]} | '
                     f'{rejected or "none"} | {seconds:.1f} |')
    section = '\n'.join([
        '## Real panel (default parameters)', '',
        'Command: `python scripts/bench_real.py`. Each strip imported at 1600 px width and '
        'replayed with `config/monitor.yaml`; the estimate over all its oriented pairs '
        '(`flight_estimate`, its own detection test). Corner values are `r_ideal - r_dist` at '
        'the image corner in px, + = barrel (the paper\'s sign); the reference is the COLMAP '
        'self-calibration of the whole block (`info.json`), evaluated at its own focal length. '
        'Target (real-flights issue): within max(3 px, 15 %) of the reference, the reference '
        'within 2 sigma, detected. A pycolmap single-strip column is not there yet.',
        f'Machine: {machine()}.', '', *lines, ''])
    update_benchmarks_md(section + '\n', 'real_panel')
    print(section)


if __name__ == '__main__':
    main()
