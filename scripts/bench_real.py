"""
Benchmark on the real panel: every strip of the real surveys.

Every strip of ../shared/data imported, replayed with the default parameters and compared with the
COLMAP block reference as pixel profiles.

Strips: Seneca A, B, C (senseFly Swinglet, NIR, fixed wing; `strips` of its info.json) each on
its own, and the Brighton Beach survey (DJI Phantom 3, three strips) as one flight. Each is
imported with `radist import-images --width 1600` and replayed with the default parameters.
Per strip: the published corner correction +- sigma (`published`: the self-calibrating
adjustment when it is trusted and agrees with the trends, else the linear
trends over all pairs) against the reference's, the RMS of the profile difference over the
image (centre to corner), the detection, the linear trends and the adjustment on their own,
frames used and rejected by reason, run time; and beside it pycolmap's self-calibration of the
same single strip (benchmark-only: `pip install -r requirements-bench.txt`; the column says so
when it is absent).

A second table holds the tie points apart from the estimator: the adjustment of
:mod:`radist_ros.core.adjustment` run on COLMAP's own tie points of a strip, once with its
multi-view tracks and once with the same observations split into two-view tracks.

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
from radist_ros.core.adjustment import MODELS, adjust_window  # noqa: E402
from radist_ros.core.chaining import scale_transfer  # noqa: E402
from radist_ros.core.conventions import (  # noqa: E402
    camera_matrix,
    corner_radius_norm,
    polynomial_profile_px,
)
from radist_ros.core.orientation import align_points, baseline_angle_rad  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.records import PairData  # noqa: E402
from radist_ros.core.refinement import orient_pair  # noqa: E402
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
    """
    Return the COLMAP reference as r_ideal.

    R_dist (px, + = barrel) at distorted radii of the 1600 px image (COLMAP RADIAL: distorted =
    ideal (1 + k1 r^2 + k2 r^4)).
    """
    ref = json.loads((data / 'info.json').read_text())['colmap_reference']
    if 'params' in ref:  # Brighton: the run's own image size
        k, f = [ref['params']['k1'], ref['params']['k2']], ref['params']['f'] * WIDTH_PX / \
            ref['size'][0]
    else:
        k, f = [ref['k1'], ref['k2']], ref['f_px_at_1600']
    return polynomial_profile_px(k, radii_px, f)


def judge(got_px: np.ndarray, reference: np.ndarray, sigma_px: float
          ) -> tuple[float, bool, bool]:
    """
    Compare an estimated profile with the reference (both px, centre to corner).

    Return the profile RMS difference (px), whether the reference corner lies within 2 sigma,
    and whether it lies within max(3 px, 15 %) (the real-flights issue's targets).
    """
    gap = abs(got_px[-1] - reference[-1])
    return (float(np.sqrt(np.mean((got_px - reference)**2))), bool(gap <= 2 * sigma_px),
            bool(gap <= max(3.0, 0.15 * abs(reference[-1]))))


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


def colmap_column(photos: list[Path], focal_px: float, ref_corner_px: float) -> tuple[str, dict]:
    """Pycolmap's single-strip self-calibration as 'corner px (registered/images, s)'."""
    try:
        from colmap_strip import colmap_strip
        result = colmap_strip(photos, WIDTH_PX, focal_px)
    except ImportError:
        return 'pycolmap not installed', {}
    if not result['registered']:
        return 'no model', result
    corner = float(np.hypot(WIDTH_PX - 1, result['height_px'] - 1) / 2)
    ours = polynomial_profile_px([result['k1'], result['k2']], np.array([corner]),
                                 result['f_px'])[0]
    return (f'{ours:.1f} ({result["registered"]}/{result["images"]} images, f '
            f'{result["f_px"]:.0f} px, {result["seconds"]:.0f} s)'), result


def colmap_tie_points(result: dict, focal_px: float, linked: bool) -> tuple[float, float]:
    """
    Adjust COLMAP's tie points of consecutive registered images: corner px and sigma.

    The adjustment (kappa1+kappa2; straight-flight phi prior 10 deg, level flight 20 %: the
    images carry the lens) on COLMAP's tie points of consecutive registered images: corner px
    and sigma. With ``linked`` false each pair's observations get keypoint ids of their own, so no
    track spans three images.
    """
    cx, cy = WIDTH_PX / 2, result['height_px'] / 2  # COLMAP: pixel corners at integers
    frames = [{pid: np.array([(u - cx) / focal_px, -(v - cy) / focal_px])
               for pid, (u, v) in image.items()} for image in result['tracks']]
    pairs, angle = [], None
    for k in range(len(frames) - 1):
        ids = np.array(sorted(set(frames[k]) & set(frames[k + 1])))
        if len(ids) < 20:
            continue
        left = np.array([frames[k][i] for i in ids])
        right = np.array([frames[k + 1][i] for i in ids])
        angle = baseline_angle_rad(left, right) if angle is None else angle
        offset = (0, 0) if linked else (2 * k * 10**7, (2 * k + 1) * 10**7)
        pair = PairData(1, k, k + 1, align_points(left, angle), align_points(right, angle),
                        ids + offset[0], ids + offset[1], None, index_in_strip=k + 1)
        orient_pair(pair, 0.0, focal_px, 1.0)
        if pairs and pairs[-1].stamp_right_ns == k:
            pair.scale = pairs[-1].scale * (scale_transfer(pairs[-1], pair) or 1.0)
        pairs.append(pair)
    fit = adjust_window(pairs, focal_px, 0.0, np.radians(10.0), False, 0.2,
                        model='kappa1+kappa2')
    K = camera_matrix(focal_px, focal_px, cx, cy)
    return fit.corner_px(corner_radius_norm(WIDTH_PX, result['height_px'], K), focal_px)


def profile_px(estimate: dict, radii_px: np.ndarray, focal_px: float) -> np.ndarray:
    """Return the correction of ``estimate`` (its model and coefficients) at ``radii_px``, px."""
    correction = MODELS[estimate['model']][0](*estimate['coefficients'])
    return (correction.scale((radii_px / focal_px)**2)[0] - 1.0) * radii_px


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', type=Path, default=ROOT.parent / 'shared' / 'data')
    args = parser.parse_args()
    panel = {name: (args.data / 'seneca', photos)
             for name, photos in seneca_strips(args.data / 'seneca').items()}
    panel['Brighton Beach (3 strips)'] = (
        args.data / 'brighton_beach', sorted((args.data / 'brighton_beach' / 'images').glob(
            '*.[jJ][pP][gG]')))
    lines = ['| strip | photos | published corner, px (+-1 sigma) | method | reference '
             'corner, px | profile RMS, px | within 2 sigma | within max(3 px, 15 %) | detected '
             '| linear trends, px | adjustment, px (model; priors) | adjustment profile RMS, px | '
             'adjustment within 2 sigma | adjustment within max(3 px, 15 %) | pycolmap single '
             'strip, px | keyframes / pairs / strips | rejected | replay, s |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    ties = []
    for name, (data, photos) in panel.items():
        with tempfile.TemporaryDirectory() as tmp:
            imported, s, seconds = run_strip(photos, Path(tmp))
        f = imported['focal_px']
        corner = float(np.hypot(imported['width_px'] - 1, imported['height_px'] - 1) / 2)
        radii = np.linspace(0.0, corner, 200)
        ref = reference_px(data, radii)
        published, refined = s.get('published'), s.get('refined_estimate')
        linear = s['flight_estimate'] or s['last_estimate']
        if published:
            sigma = published['corner_distortion_std_px']
            rms, within, close = judge(profile_px(published, radii, f), ref, sigma)
            got = f'{published["corner_distortion_px"]:.1f} +- {sigma:.1f}'
            detected = published['detected']
            method = f'{published["source"]}: {published["method"]}'
        else:
            got, rms, within, close, detected, method = 'none', float('nan'), False, False, \
                False, 'none'
        trends = (f'{linear["corner_distortion_px"]:.1f} +- '
                  f'{abs(linear["corner_distortion_std_px"]):.1f}' if linear else 'none')
        if refined:
            a_rms, a_within, a_close = judge(profile_px(refined, radii, f), ref,
                                             refined['corner_distortion_std_px'])
            adjusted = (f'{refined["corner_distortion_px"]:.1f} +- '
                        f'{refined["corner_distortion_std_px"]:.1f} ({refined["model"]}; '
                        f'{refined["reason"]}) | {a_rms:.1f} | {a_within} | {a_close}')
        else:
            adjusted = 'too few tie points | | |'
        colmap, result = colmap_column(photos, f, ref[-1])
        if result.get('registered', 0) >= 3 and name.startswith('Seneca'):
            ties.append((name, result, f))
        rejected = ', '.join(f'{k} {v}' for k, v in sorted(s['frames_rejected'].items()))
        lines.append(f'| {name} | {len(photos)} | {got} | {method} | {ref[-1]:.1f} | {rms:.1f} '
                     f'| {within} | {close} | {detected} | {trends} | {adjusted} | {colmap} | '
                     f'{s["frames_used"]} / {s["pairs"]} / {s["strips"]} | '
                     f'{rejected or "none"} | {seconds:.1f} |')
    tie_lines = ['| strip | COLMAP tie points, multi-view tracks: corner px | the same split '
                 'into two-view tracks | reference |', '|---|---|---|---|']
    for name, result, f in ties:
        ref = reference_px(args.data / 'seneca', np.array([np.hypot(WIDTH_PX - 1,
                                                                    result['height_px'] - 1)
                                                           / 2]))[0]
        cells = [f'{c:.1f} +- {e:.1f}' for c, e in (colmap_tie_points(result, f, True),
                                                    colmap_tie_points(result, f, False))]
        tie_lines.append(f'| {name} | {cells[0]} | {cells[1]} | {ref:.1f} |')
    section = '\n'.join([
        '## Real panel (default parameters)', '',
        'Command: `python scripts/bench_real.py`. Each strip imported at 1600 px width and '
        'replayed with the defaults; the published estimate (`published`: the adjustment '
        'when it is trusted and agrees with the trends at the corner, else '
        'the linear trends over all '
        'pairs, `flight_estimate`; `method` says which). Corner values are `r_ideal - r_dist` at '
        'the image corner in px, + = barrel (the paper\'s sign); the reference is the COLMAP '
        'self-calibration of the whole block (`info.json`), evaluated at its own focal length. '
        'Target (real-flights issue): within max(3 px, 15 %) of the reference, the reference '
        'within 2 sigma, detected. `linear trends`: Duan\'s phi and b_z trends over all pairs; '
        '`adjustment`: the self-calibrating adjustment of all '
        'pairs (`refined_estimate`: the model `refine_model: auto` chose by BIC, the priors '
        'as reweighted, and whether the corner rests on the phi prior), its profile compared '
        'with the reference\'s from the centre to the corner; pycolmap: the same photos '
        'alone, RADIAL, focal free from the EXIF value, principal point fixed (the tool a '
        'user would reach for).',
        f'Machine: {machine()}.', '', *lines, '',
        'Tie points apart from the estimator: the adjustment run on COLMAP\'s tie points of '
        'the strip (from the pycolmap run above, consecutive registered images, our EXIF '
        'focal, kappa1+kappa2; phi prior 10 deg, level flight 20 %: the images carry the '
        'lens), with its '
        'multi-view tracks and with the same observations split into two-view tracks.', '',
        *tie_lines, ''])
    update_benchmarks_md(section + '\n', 'real_panel')
    print(section)


if __name__ == '__main__':
    main()
