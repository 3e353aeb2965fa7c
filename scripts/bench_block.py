"""
Benchmark the block adjustment of parallel strips on Brighton Beach: what each part of it does.

Brighton Beach (``../shared/data/brighton_beach``: DJI Phantom 3, three parallel nadir strips
of six photos, about 60 % side overlap) is imported with ``radist import-images --width
1600`` and replayed with the default parameters; the window the replay adjusts (all 15
pairs, with the side matches the pipeline made across the strips) is then refined as the
replay does (:func:`radist_ros.core.window.refine_window`) with the defaults and with one
part of the block changed at a time:

- the strips apart (their side matches dropped: each strip in its own frame, as before);
- the focal fixed at CameraInfo's (``BLOCK_FOCAL_SIGMA_REL`` = 0);
- 1500 or 4000 tie points instead of all (``MAX_BLOCK_TRACKS``);
- no trim of the tracks that meet behind a camera (``MIN_DEPTH``);
- observations trimmed beyond 5 sigma alone, without the 3 px floor (``TRIM_FLOOR_SCALES``).

Per variant: the corner correction (px, + = barrel) +- sigma against the COLMAP block
reference (-17.7 px at the corner of the 1600x900 image), the focal it used, the tie points,
trusted, seconds.

Then whether the sigma covers the choice of tie points: the block refined on random subsets of
its tracks (seeded, instead of the cap's longest-first choice; with the default trim and
without its floor), and a jackknife of the first
solve (:func:`radist_ros.core.adjustment.adjust_window`, the model the default chose) over
:data:`JACKKNIFE_GROUPS` groups of tracks, each left out in turn (weight 0 on all of its
observations: a track's point moves only its own residuals, so this is the solve without it),
started from the solve on all of them.

    python scripts/bench_block.py [--data ../shared/data]

Writes the block section of docs/benchmarks.md.
"""

import argparse
import copy
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402
from bench_real import WIDTH_PX, reference_px  # noqa: E402

import radist_ros.offline.analysis as analysis  # noqa: E402
from radist_ros.core import adjustment  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.window import refine_window  # noqa: E402
from radist_ros.offline.geotag import import_images  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = {  # name: (module constants changed, side matches kept)
    'block (default)': ({}, True),
    'strips apart (no side matches)': ({}, False),
    'block, focal fixed': ({'BLOCK_FOCAL_SIGMA_REL': 0.0}, True),
    'block, 1500 tie points': ({'MAX_BLOCK_TRACKS': 1500}, True),
    'block, 4000 tie points': ({'MAX_BLOCK_TRACKS': 4000}, True),
    'block, tracks behind a camera kept': ({'MIN_DEPTH': -np.inf}, True),
    'block, trimmed beyond 5 sigma alone': ({'TRIM_FLOOR_SCALES': 0.0}, True),
}
# (tie points, trim floor in robust scales): seeds
RANDOM_SUBSETS = {(1500, 3.0): range(4), (4000, 3.0): range(6), (4000, 0.0): range(6)}
JACKKNIFE_GROUPS = 5


def replay_window(photos: Path, work: Path) -> dict:
    """Import and replay the survey; return what the replay's refinement was given."""
    import_images(photos, work / 'bag', WIDTH_PX)
    seen = {}
    refine = analysis.refine_window

    def keep(pairs, camera, params, linear, attitude, *rest):  # the replay's call, recorded
        seen.update(pairs=copy.deepcopy(pairs), camera=camera, linear=linear,
                    attitude=attitude)
        return refine(pairs, camera, params, linear, attitude, *rest)

    analysis.refine_window = keep
    try:
        replay_bag(work / 'bag', make_params(), work / 'out', report=False)
    finally:
        analysis.refine_window = refine
    return seen


def refine_variant(window: dict, constants: dict, side: bool):
    """Refine a copy of the window with ``constants`` of the adjustment module changed."""
    pairs = copy.deepcopy(window['pairs'])
    if not side:
        for pair in pairs:
            pair.side = ()
    saved = {name: getattr(adjustment, name) for name in constants}
    for name, value in constants.items():
        setattr(adjustment, name, value)
    try:
        started = time.perf_counter()
        refined = refine_window(pairs, window['camera'], make_params(), window['linear'],
                                window['attitude'])
        return refined, time.perf_counter() - started
    finally:
        for name, value in saved.items():
            setattr(adjustment, name, value)


def refine_random_subset(window: dict, tracks: int, seed: int, floor: float):
    """Refine the window on ``tracks`` of its tie points drawn at random (``seed``)."""
    def draw(cams, track, n_tracks, n_cameras, max_tracks):
        rng = np.random.default_rng(seed)
        return np.sort(rng.choice(n_tracks, max_tracks, replace=False))

    return refine_variant(window, {'MAX_BLOCK_TRACKS': tracks, 'TRIM_FLOOR_SCALES': floor,
                                   '_keep_tracks': draw}, True)


def _subset_name(tracks: int, floor: float, seed: int | None = None) -> str:
    trim = '' if floor == adjustment.TRIM_FLOOR_SCALES else ', trimmed beyond 5 sigma alone'
    draw = '' if seed is None else f' (seed {seed})'
    return f'block, a random {tracks} tie points{draw}{trim}'


def jackknife(window: dict, model: str) -> tuple[float, float, float]:
    """
    Return the first solve's corner, its covariance sigma and the jackknife sigma (px).

    The jackknife over :data:`JACKKNIFE_GROUPS` groups of tracks (track id modulo the
    groups): ``sqrt((G - 1) / G * sum (c_g - mean)^2)`` of the corners without each group.
    """
    from radist_ros.core.conventions import corner_radius_norm
    from radist_ros.core.window import _prior_sigmas

    camera, params = window['camera'], make_params()
    focal, radius = camera.K[0, 0], corner_radius_norm(camera.width, camera.height, camera.K)
    phi_sigma, height_sigma = _prior_sigmas(params, window['attitude'])
    pairs = copy.deepcopy(window['pairs'])
    args = (pairs, focal, window['linear'].kappa1, phi_sigma, window['attitude'].used,
            height_sigma, params.robust_scale_px)
    full = adjustment.adjust_window(*args, model=model)
    corner, sigma = full.corner_px(radius, focal)
    track = adjustment._Problem(pairs, focal, phi_sigma, window['attitude'].used,
                                height_sigma, model, adjustment.MAX_TRACKS).track
    corners = np.array([adjustment.adjust_window(
        *args, model=model, weight=np.where(track % JACKKNIFE_GROUPS == g, 0.0, full.weight),
        start=full).corner_px(radius, focal)[0] for g in range(JACKKNIFE_GROUPS)])
    spread = np.sqrt((JACKKNIFE_GROUPS - 1) / JACKKNIFE_GROUPS
                     * np.sum((corners - corners.mean())**2))
    return corner, sigma, float(spread)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--data', type=Path, default=ROOT.parent / 'shared' / 'data')
    data = parser.parse_args().data / 'brighton_beach'
    with tempfile.TemporaryDirectory() as tmp:
        window = replay_window(data / 'images', Path(tmp))
    camera = window['camera']
    corner = np.hypot(camera.width - 1, camera.height - 1) / 2
    reference = float(reference_px(data, np.array([corner]))[0])
    rows = ['| variant | corner, px | off / sigma | focal, px | tie points | trusted | '
            'time, s |', '|---|---|---|---|---|---|---|']
    runs = [(name, lambda c=constants, s=side: refine_variant(window, c, s))
            for name, (constants, side) in VARIANTS.items()]
    runs += [(_subset_name(tracks, floor, seed),
              lambda t=tracks, s=seed, f=floor: refine_random_subset(window, t, s, f))
             for (tracks, floor), seeds in RANDOM_SUBSETS.items() for seed in seeds]
    models, corners = [], {}
    for name, run in runs:
        refined, seconds = run()
        models.append(refined.model)
        corners[name] = (refined.corner_distortion_px, refined.corner_distortion_std_px)
        off = (refined.corner_distortion_px - reference) / refined.corner_distortion_std_px
        rows.append(f'| {name} | {refined.corner_distortion_px:.1f} +- '
                    f'{refined.corner_distortion_std_px:.1f} | {off:+.1f} | '
                    f'{refined.focal_px:.0f} | {refined.tracks} | {refined.trusted} | '
                    f'{seconds:.0f} |')
        print(rows[-1], flush=True)
    corner, sigma, spread = jackknife(window, models[0])
    side_matches = sum(len(m.idx_own) for p in window['pairs'] for m in p.side)
    section = '\n'.join([
        '## Block adjustment of parallel strips: Brighton Beach', '',
        f'Machine: {machine()}.', '',
        'Command: `python scripts/bench_block.py`. The window a default replay of Brighton '
        f'Beach adjusts ({len(window["pairs"])} pairs of three strips, '
        f'{sum(bool(p.side) for p in window["pairs"])} of them with side matches, '
        f'{side_matches} matched keypoints across the strips), refined as the replay does, '
        'with one part of the block changed at a time. Reference: the COLMAP block, '
        f'{reference:.1f} px at the corner of the {camera.width}x{camera.height} image '
        '(f = 1123 px; the focal from the EXIF and the sensor-width table is '
        f'{camera.K[0, 0]:.0f} px).', '', *rows, '',
        *[f'- {_subset_name(tracks, floor)}, {len(seeds)} draws: the corner from '
          f'{min(c):.1f} to {max(c):.1f} px, standard deviation {np.std(c, ddof=1):.1f} px '
          f'against a median sigma of {np.median(sd):.1f} px.'
          for (tracks, floor), seeds in RANDOM_SUBSETS.items()
          for c, sd in [np.array([corners[_subset_name(tracks, floor, seed)]
                                  for seed in seeds]).T]], '',
        f'The first solve of the default ({models[0]}, before the priors are reweighted): '
        f'{corner:.1f} px, sigma {sigma:.2f} px from the covariance, {spread:.2f} px by a '
        f'jackknife over {JACKKNIFE_GROUPS} groups of its tracks.', ''])
    update_benchmarks_md(section + '\n', 'block')
    print(json.dumps({'reference_px': reference}))


if __name__ == '__main__':
    main()
