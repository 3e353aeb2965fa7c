"""
Benchmark a candidate solver for the self-calibrating adjustment: GTSAM beside scipy.

The refinement issue asks for the adjustment's solver to be chosen by measurement. The product
solves with scipy's ``least_squares`` on the poses and the correction alone, each tie point
placed where its rays meet (variable projection, :mod:`radist_ros.core.adjustment`). The
candidate here is GTSAM (PyPI ``gtsam``, a benchmark-only requirement): a factor graph with
the points as unknowns, solved by its sparse Levenberg-Marquardt in C++.

The windows are those of ``scripts/bench_window.py`` (the first 9 keyframes of the realistic
block's 10 and 20 px strips). Both solvers get the same tie points, priors and robust
protocol, with a two-term correction:

- scipy: :func:`~radist_ros.core.adjustment.adjust_window` with ``kappa1+kappa2`` (the paper's
  correction model, ``x_i = x_d (1 + kappa1 r_d^2 + kappa2 r_d^4)``);
- GTSAM: ``GeneralSFMFactor2Cal3Bundler`` per observation (GTSAM's camera model, the forward
  ``x_d = x_i (1 + k1 r_i^2 + k2 r_i^4)``, focal held by a tight prior), the phi reference as
  a ``BetweenFactorPose3`` weighting only the relative rotation about the camera's y axis,
  level flight and the scale gauge as ``CustomFactor`` factors; a Huber solve (1 px), the same
  trimming (beyond max(3 px, 5 sigma)), then plain least squares at that sigma; the corner's
  sigma from ``Marginals``, scaled by the reduced chi-square when above one.

Each solver runs with the product's cap of tie points (1500) and with all of them. Times are
one run each, BLAS and OpenCV on one thread (GTSAM's own threads are left as the wheel has
them).

    python scripts/bench_solvers.py [--jobs 2]

Writes the solvers section of docs/benchmarks.md.
"""

import os

for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'  # before numpy: one core

import argparse  # noqa: E402
import copy  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from importlib.metadata import version  # noqa: E402
from pathlib import Path  # noqa: E402

import gtsam  # noqa: E402
import numpy as np  # noqa: E402
from gtsam.symbol_shorthand import A, K, L, X  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402
from bench_window import all_windows  # noqa: E402

from radist_ros.core import adjustment  # noqa: E402
from radist_ros.core.conventions import corner_radius_norm  # noqa: E402
from radist_ros.core.orientation import GROSS_ERROR_SIGMAS  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.window import _prior_sigmas, estimate_window  # noqa: E402

ALL_TRACKS = 10**9
CAPS = (adjustment.MAX_TRACKS, ALL_TRACKS)
MODEL = 'kappa1+kappa2'
PHOTO_TO_GTSAM = np.diag([1.0, -1.0, -1.0])  # photo frame (y up, looking along -z) to GTSAM's
WIDE = 10.0  # sigma (rad, m) of what a prior leaves free


def _setup(window: dict) -> dict:
    """Return the window's linear estimate and the priors' sigmas, as the replay sets them."""
    params = make_params()
    pairs, camera = window['pairs'], window['camera']
    linear = estimate_window(copy.deepcopy(pairs), camera, params, pairs[-1].stamp_right_ns)
    phi_sigma, height_sigma = _prior_sigmas(params, linear.attitude)
    return {'kappa1': linear.estimate.kappa1, 'phi_sigma': phi_sigma,
            'height_sigma': height_sigma, 'use_pose_phi': linear.attitude.used,
            'robust_px': params.robust_scale_px, 'focal_px': camera.K[0, 0],
            'radius': corner_radius_norm(camera.width, camera.height, camera.K)}


def with_scipy(window: dict, setup: dict, max_tracks: int) -> dict:
    """Adjust the window as the product does, with ``MODEL``."""
    started = time.perf_counter()
    result = adjustment.adjust_window(
        copy.deepcopy(window['pairs']), setup['focal_px'], setup['kappa1'], setup['phi_sigma'],
        setup['use_pose_phi'], setup['height_sigma'], setup['robust_px'], model=MODEL,
        max_tracks=max_tracks)
    corner, std = result.corner_px(setup['radius'], setup['focal_px'])
    return {'corner_px': corner, 'std_px': std, 'tracks': result.tracks,
            'seconds': time.perf_counter() - started}


def _graph(problem, setup, rotations, centres, points, use, sigma_px, robust):
    """Build the factor graph of the observations ``use`` and the priors, and its start."""
    f = setup['focal_px']
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for i in range(problem.n_cameras):
        values.insert(X(i), gtsam.Pose3(gtsam.Rot3(rotations[i] @ PHOTO_TO_GTSAM), centres[i]))
    for j in np.unique(problem.track[use]):
        values.insert(L(int(j)), points[j])
    values.insert(K(0), gtsam.Cal3Bundler(f, -setup['kappa1'], 0.0, 0.0, 0.0))
    graph.add(gtsam.PriorFactorCal3Bundler(K(0), gtsam.Cal3Bundler(f, 0.0, 0.0, 0.0, 0.0),
                                           gtsam.noiseModel.Diagonal.Sigmas([1e-6, WIDE, WIDE])))
    noise = gtsam.noiseModel.Isotropic.Sigma(2, sigma_px)
    if robust:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(setup['robust_px'] / sigma_px), noise)
    for n in np.flatnonzero(use):  # GTSAM's camera: x right, y down, in pixels
        measured = gtsam.Point2(f * problem.obs[n, 0], -f * problem.obs[n, 1])
        graph.add(gtsam.GeneralSFMFactor2Cal3Bundler(
            measured, noise, X(int(problem.cams[n])), L(int(problem.track[n])), K(0)))
    for c, ((chain, _), first) in enumerate(zip(problem.chains, problem.first_cam)):
        _chain_priors(graph, values, chain, first, c, centres, setup)
    return graph, values


def _chain_priors(graph, values, chain, first, c, centres, setup):
    """Add one chain's gauge, phi reference and level flight (:class:`adjustment._Problem`)."""
    n = len(chain.stamps)
    graph.add(gtsam.PriorFactorPose3(X(first), values.atPose3(X(first)),
                                     gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    along_1 = centres[first + 1][0]

    def gauge(_, v, H):
        pose = v.atPose3(X(first + 1))
        if H is not None:
            H[0] = np.concatenate([np.zeros(3), pose.rotation().matrix()[0]]).reshape(1, 6)
        return np.array([pose.translation()[0] - along_1])

    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, adjustment.SCALE_GAUGE_SIGMA),
                                 [X(first + 1)], gauge))
    for k in range(n - 1):
        start = values.atPose3(X(first + k)).between(values.atPose3(X(first + k + 1)))
        reference = chain.pose_phi[k] if setup['use_pose_phi'] and \
            chain.pose_phi[k] is not None else 0.0
        # phi is the rotation about the photo's y axis (GTSAM's -y): the start's relative
        # rotation with that component set to the reference, and only it weighted
        log = gtsam.Rot3.Logmap(start.rotation())
        log[1] = -reference
        measured = gtsam.Pose3(gtsam.Rot3.Expmap(log), start.translation())
        graph.add(gtsam.BetweenFactorPose3(
            X(first + k), X(first + k + 1), measured,
            gtsam.noiseModel.Diagonal.Sigmas([WIDE, setup['phi_sigma'], WIDE, 1e3, 1e3, 1e3])))
    along, heights = centres[first:first + n, 0], centres[first:first + n, 2]
    values.insert(A(c), np.polyfit(along, heights, 1)[::-1].copy())
    for k in range(n):
        def level(_, v, H, key=X(first + k)):
            pose, (a, slope) = v.atPose3(key), v.atVector(A(c))
            t, R = pose.translation(), pose.rotation().matrix()
            if H is not None:
                H[0] = np.concatenate([np.zeros(3), R[2] - slope * R[0]]).reshape(1, 6)
                H[1] = np.array([[-1.0, -t[0]]])
            return np.array([t[2] - a - slope * t[0]])

        graph.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, setup['height_sigma']),
                                     [X(first + k), A(c)], level))


def _optimize(graph, values):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(adjustment.FTOL)
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


def _errors_px(problem, result, use):
    """Reprojection error (px) of every observation in ``use`` at ``result``."""
    cal = result.atCal3Bundler(K(0))
    out = np.full(len(problem.obs), np.inf)
    for n in np.flatnonzero(use):
        camera = gtsam.PinholeCameraCal3Bundler(result.atPose3(X(int(problem.cams[n]))), cal)
        try:
            u, v = camera.project(result.atPoint3(L(int(problem.track[n]))))
        except RuntimeError:  # behind the camera
            continue
        out[n] = np.hypot(u - cal.fx() * problem.obs[n, 0], v + cal.fx() * problem.obs[n, 1])
    return out


def with_gtsam(window: dict, setup: dict, max_tracks: int) -> dict:
    """Adjust the window as a factor graph (see the module docstring)."""
    started = time.perf_counter()
    f = setup['focal_px']
    problem = adjustment._Problem(copy.deepcopy(window['pairs']), f, setup['phi_sigma'],
                                  setup['use_pose_phi'], setup['height_sigma'], MODEL,
                                  max_tracks)
    x = problem.initial(setup['kappa1'])
    rotations, centres, _ = problem.poses(x)
    r2 = np.sum(problem.obs**2, axis=1)
    ideal = problem.obs * (1.0 + setup['kappa1'] * r2)[:, None]
    points, *_ = adjustment._intersect_rays(rotations, centres, problem.cams, problem.track,
                                            ideal, problem.n_tracks)
    # as the product: tracks far off at the start go; and points the start puts behind a
    # camera (GTSAM drops such a factor and the point is then unconstrained)
    start_px = np.hypot(*problem.residuals(x)[:2 * len(problem.obs)].reshape(-1, 2).T)
    local = np.einsum('nji,nj->ni', rotations[problem.cams],
                      points[problem.track] - centres[problem.cams])
    bad = np.bincount(problem.track, (start_px > adjustment.START_GROSS_ERROR_PX)
                      | (local[:, 2] > -1e-3), problem.n_tracks) > 0
    use = ~bad[problem.track]
    graph, values = _graph(problem, setup, rotations, centres, points, use, 1.0, robust=True)
    robust = _optimize(graph, values)
    errors = _errors_px(problem, robust, use)
    sigma_px = max(float(np.median(errors[use])) / adjustment.RAYLEIGH_MEDIAN, 1e-3)
    use &= errors <= max(3.0 * setup['robust_px'], GROSS_ERROR_SIGMAS * sigma_px)
    use &= np.bincount(problem.track[use], minlength=problem.n_tracks)[problem.track] >= 2
    graph, _ = _graph(problem, setup, rotations, centres, points, use, sigma_px, robust=False)
    start = gtsam.Values()
    for key in graph.keyVector():
        start.insert(key, robust.atPose3(key) if gtsam.Symbol(key).chr() == ord('x') else
                     robust.atPoint3(key) if gtsam.Symbol(key).chr() == ord('l') else
                     robust.atCal3Bundler(key) if gtsam.Symbol(key).chr() == ord('k') else
                     robust.atVector(key))
    result = _optimize(graph, start)
    size = {ord('x'): 6, ord('l'): 3, ord('k'): 3, ord('a'): 2}
    n_unknowns = sum(size[gtsam.Symbol(k).chr()] for k in graph.keyVector())
    chi2_red = 2.0 * graph.error(result) / max(2 * int(use.sum()) - n_unknowns, 1)
    covariance = gtsam.Marginals(graph, result).marginalCovariance(K(0))[1:, 1:] * \
        max(1.0, chi2_red)
    cal = result.atCal3Bundler(K(0))

    def corner(k1, k2):  # r_ideal - r_dist at the distorted corner, px
        r = setup['radius']
        r_ideal = brentq(lambda q: q * (1 + k1 * q**2 + k2 * q**4) - r, 0.5 * r, 2.0 * r)
        return (r_ideal - r) * f

    value = corner(cal.k1(), cal.k2())
    step = 1e-6
    grad = np.array([corner(cal.k1() + step, cal.k2()) - value,
                     corner(cal.k1(), cal.k2() + step) - value]) / step
    return {'corner_px': value, 'std_px': float(np.sqrt(grad @ covariance @ grad)),
            'tracks': int(len(np.unique(problem.track[use]))),
            'seconds': time.perf_counter() - started}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    windows = all_windows(parser.parse_args().jobs)
    solvers = [('scipy', with_scipy), ('GTSAM', with_gtsam)]
    runs = [(name, cap) for cap in CAPS for name, _ in solvers]
    header = ' | '.join(f'{name}, {"all" if cap == ALL_TRACKS else cap} tracks'
                        for name, cap in runs)
    rows = [f'| strip | {header} |', '|---' * (len(runs) + 1) + '|']
    results = {run: [] for run in runs}
    for window in windows:
        setup = _setup(window)
        cells = []
        for name, cap in runs:
            out = dict(solvers)[name](window, setup, cap)
            out['error_rel'] = abs(out['corner_px'] - window['corner_px']) / window['corner_px']
            results[(name, cap)].append(out)
            cells.append(f'{out["corner_px"]:.2f} +- {out["std_px"]:.2f} ({out["tracks"]}, '
                         f'{out["seconds"]:.1f} s)')
        rows.append(f'| seed {window["seed"]}, {window["corner_px"]:g} px | '
                    + ' | '.join(cells) + ' |')
        print(rows[-1], flush=True)
    summary = []
    for (name, cap), outs in results.items():
        errors = np.array([o['error_rel'] for o in outs])
        z = np.array([abs(o['corner_px'] - w['corner_px']) / o['std_px']
                      for o, w in zip(outs, windows)])
        summary.append(f'- {name}, {"all" if cap == ALL_TRACKS else cap} tie points: '
                       f'|corner error| median {100 * np.median(errors):.1f} %, worst '
                       f'{100 * np.max(errors):.1f} %; within 2 sigma {int(np.sum(z < 2))} of '
                       f'{len(z)}; time median {np.median([o["seconds"] for o in outs]):.2f} s, '
                       f'worst {np.max([o["seconds"] for o in outs]):.2f} s.')
    section = '\n'.join([
        '## Solvers for the adjustment: scipy beside GTSAM', '',
        'Command: `python scripts/bench_solvers.py` (gtsam benchmark-only). The windows of '
        '`bench_window.py`; one adjustment with a two-term correction per cell: corner '
        f'correction px +- sigma (tie points kept, seconds). GTSAM {version("gtsam")}; see '
        'the script\'s docstring for what each solver is given.',
        f'Machine: {machine()}.', '', *summary, '', *rows, ''])
    update_benchmarks_md(section + '\n', 'solvers')
    print(section)


if __name__ == '__main__':
    main()
