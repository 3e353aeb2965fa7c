"""
Lens-change benchmark: seeded flights whose lens steps in flight, through the Pipeline.

Each flight: the default camera (1280x960, f = 1100 px) over 64 frames at 85 % overlap (a
keyframe every other frame, 2 s apart), 10 px at the corner, and from frame 24 on 10 + STEP px
(STEP 0 = no change: the false-alarm flights). Per step and seed: whether and when the change
test alarmed (delay in keyframes from the first keyframe imaged with the new lens), alarms
before the change or without one (false alarms per 1000 keyframes of an unchanged lens), where
it put the change, and the error of the estimate once the window after the change has filled
(`window_pairs` pairs) against the new lens. Writes docs/benchmark_change.json and the change
section of docs/benchmarks.md. Runs add to the rows already in the JSON (a flight is its seed
and step), so more unchanged flights can be added for the false-alarm rate:

    python scripts/bench_change.py [--jobs 2] [--seeds 30]
    python scripts/bench_change.py --steps 0 --seeds 60 --seed-offset 30
"""

import argparse
import json
import os
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import feed_flight, machine  # noqa: E402

from radist_ros.core.conventions import corner_distortion_px  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.pipeline import Pipeline  # noqa: E402
from radist_ros.core.records import Camera, Estimate, LensChangeRecord  # noqa: E402
from radist_ros.core.threads import use_one_thread  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
STEPS_PX = (0.0, 3.0, 5.0, 10.0)
BASE_PX = 10.0
FRAMES, CHANGE_AT = 64, 24


def run_flight(case):
    use_one_thread()  # as a parallel replay's workers
    seed, step = case
    change = dict(change_at_frame=CHANGE_AT, corner_px_after=BASE_PX + step) if step else {}
    spec = FlightSpec(frames=FRAMES, corner_px=BASE_PX, seed=seed, **change)
    flight = Flight(spec)
    params = make_params()
    pipe = Pipeline(params, Camera(spec.width, spec.height, spec.K))
    events = []
    feed_flight(pipe, flight, events=events)
    keyframes = sorted({e.stamp_ns for e in events if isinstance(e, Estimate)})
    estimates = {e.stamp_ns: e for e in events if isinstance(e, Estimate)}
    alarms = [e for e in events if isinstance(e, LensChangeRecord)]
    change_ns = flight.truth()['change']['stamp_ns'] if step else None
    first_new = next((i for i, s in enumerate(keyframes) if change_ns and s >= change_ns),
                     None)
    row = {'seed': seed, 'step_px': step, 'keyframes': len(keyframes),
           'keyframes_unchanged': first_new if first_new is not None else len(keyframes),
           'false_alarms': sum(1 for a in alarms if change_ns is None or
                               a.stamp_ns < change_ns),
           'found': False}
    true_alarms = [a for a in alarms if change_ns is not None and a.stamp_ns >= change_ns]
    if true_alarms:
        a = true_alarms[0]
        row.update(found=True, delay_keyframes=keyframes.index(a.stamp_ns) - first_new,
                   located=bool(a.before_ns < change_ns <= a.after_ns),
                   old_lens_kept=bool(a.after_ns < change_ns),
                   corner_after_found_px=a.corner_after_px)
        filled = keyframes.index(a.stamp_ns) + params.window_pairs - len(
            [s for s in keyframes if a.after_ns <= s <= a.stamp_ns]) + 1
        if filled < len(keyframes):
            est = estimates[keyframes[filled]]
            truth = flight.truth()['change']['kappa1_after']
            row.update(error_after_fill_rel=abs(est.kappa1 - truth) / truth,
                       error_after_fill_px=abs(est.corner_distortion_px - corner_distortion_px(
                           truth, spec.width, spec.height, spec.K)),
                       within_2sigma=bool(abs(est.kappa1 - truth) < 2 * est.kappa1_std))
    return row


def report(rows) -> str:
    unchanged = sum(r['keyframes_unchanged'] for r in rows)
    false_alarms = sum(r['false_alarms'] for r in rows)
    per_step = {step: sum(1 for r in rows if r['step_px'] == step) for step in STEPS_PX}
    lines = [f'Run {machine()}: seeded flights per step '
             + ', '.join(f'{s:g} px: {n}' for s, n in per_step.items())
             + f'; {FRAMES} frames (a keyframe every 2 s), {BASE_PX:g} px at the corner, the '
             f'step at frame {CHANGE_AT}, default parameters (`change_min_corner_px` 3, '
             '`change_false_alarms_per_1000` 0.5). `python scripts/bench_change.py`.', '',
             '| step | found | delay (keyframes) median / max | within 6 | the pair holding '
             'it named | old-lens images kept | error after the new window filled: median / '
             'worst | within 2 sigma |', '|---|---|---|---|---|---|---|---|']
    for step in STEPS_PX[1:]:
        sub = [r for r in rows if r['step_px'] == step]
        found = [r for r in sub if r['found']]
        delays = np.array([r['delay_keyframes'] for r in found])
        filled = [r for r in found if 'error_after_fill_rel' in r]
        errors = np.array([r['error_after_fill_rel'] for r in filled])
        errors_px = np.array([r['error_after_fill_px'] for r in filled])
        lines.append(
            f'| {step:g} px | {len(found)} / {len(sub)} | '
            + (f'{np.median(delays):g} / {delays.max():g} | {np.sum(delays <= 6)} / {len(sub)} | '
               f'{sum(r["located"] for r in found)} / {len(found)} | '
               f'{sum(r["old_lens_kept"] for r in found)} / {len(found)} | ' if len(found) else
               '- | - | - | - | ')
            + (f'{100 * np.median(errors):.1f} % ({np.median(errors_px):.2f} px) / '
               f'{100 * errors.max():.1f} % ({errors_px.max():.2f} px) | '
               f'{sum(r["within_2sigma"] for r in filled)} / {len(filled)} |' if len(filled)
               else '- | - |'))
    # with no alarm in n trials, 3 / n bounds the rate at 95 % (the rule of three)
    bound = (3.0 if false_alarms == 0 else np.nan) / max(unchanged, 1)
    lines += ['', f'False alarms: {false_alarms} in {unchanged} keyframes of an unchanged lens '
              f'({1000 * false_alarms / max(unchanged, 1):.2f} per 1000; the flights without a '
              'step and the keyframes before each step)'
              + (f'; none seen, so below {1000 * bound:.2f} per 1000 at 95 % confidence (rule '
                 'of three).' if false_alarms == 0 else '.'), '']
    return '\n'.join(lines) + '\n'


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--seeds', type=int, default=30)
    parser.add_argument('--seed-offset', type=int, default=0)
    parser.add_argument('--steps', type=float, nargs='+', default=list(STEPS_PX),
                        help='steps in px (0: no change)')
    args = parser.parse_args()
    cases = [(seed, step) for step in args.steps
             for seed in range(args.seed_offset, args.seed_offset + args.seeds)]
    with Pool(args.jobs) as pool:
        new = pool.map(run_flight, cases, chunksize=1)
    path = ROOT / 'docs' / 'benchmark_change.json'
    kept = [r for r in (json.loads(path.read_text()) if path.exists() else [])
            if (r['seed'], r['step_px']) not in set(cases)]
    rows = sorted(kept + new, key=lambda r: (r['step_px'], r['seed']))
    path.write_text(json.dumps(rows, indent=1))
    section = report(rows)
    print(section)
    update_benchmarks_md('## Lens change in flight\n\n' + section, 'change')


if __name__ == '__main__':
    main()
