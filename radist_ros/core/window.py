"""
kappa1 of a window of pairs: the phi and b_z references, refinement, both trends, the test.

:func:`estimate_window` serves the running pipeline (its sliding window, every keyframe) and the
post-flight analysis (one strip, a whole flight) alike. It keeps no state: the debounced flag
and the widened tilt gate belong to :class:`radist_ros.core.pipeline.Pipeline`.
"""

import time
from dataclasses import dataclass

import numpy as np

from .adjustment import (
    MAX_TRACKS,
    ModelFit,
    adjust_window,
    coefficients_for_focal,
    compare_models,
    level_flight_changed,
    tie_points,
)
from .conventions import (
    corner_distortion_px,
    corner_radius_norm,
    kappa1_from_corner_px,
    opencv_k1_from_kappa1,
)
from .estimation import (
    AltitudeDecision,
    AttitudeDecision,
    decide_altitude_reference,
    decide_attitude_reference,
    detection_test,
    fit_trends,
)
from .params import Params
from .records import Camera, Estimate, PairData
from .refinement import refine

# a flight is adjusted over its longest strips up to this many keyframes: each solve step
# factors a dense Jacobian (observations x 6 per keyframe), so its cost grows with the square of
# the keyframes. On a simulated 10-strip survey (13-pair strips) three strips gave the corner
# 15.15 +- 0.27 px (truth 15.0) in 5.4 s, two 16.0 +- 0.41 px, not trusted, in 4.2 s
MAX_ADJUSTED_KEYFRAMES = 40
# the model comparison's window: the longest strip, at most this long. The two-term models
# stay 0.02-0.04 px apart over the image, and on 9 keyframes of 25-frame rendered strips the
# true one lost three of twenty by 2.3-2.5 BIC; on the whole strip (13) it won those three
COMPARED_KEYFRAMES = 16
# a prior whose RMS residual exceeds this many of its sigmas is contradicted by the images
PRIOR_RMS_LIMIT = 3.0
REWEIGHT_ROUNDS = 4  # the priors re-estimated and the window re-solved at most this often
# the phi prior widened this much tells a corner the images hold from one resting on the prior
PHI_TEST_FACTOR = 10.0
# the refined and linear estimates disagree beyond this many combined sigmas
AGREEMENT_SIGMAS = 3.0

# the kappa1 of this corner shift is the scale below which a pair's correction counts as
# current however far the estimate wanders in the noise (see refinement.is_stale)
NEGLIGIBLE_CORNER_PX = 0.5


@dataclass(frozen=True)
class WindowResult:
    """The window's estimate (``detected`` = its own test result) and the references used."""

    estimate: Estimate
    attitude: AttitudeDecision
    altitude: AltitudeDecision


def reference_sigma_rad(decision: AttitudeDecision, params: Params) -> float:
    """
    Per-pair sigma of the phi reference (rad).

    The relative attitude of two poses when it is used (sqrt 2 x their accuracy), else the wander
    the straight-flight assumption allows.
    """
    return float(np.radians(np.sqrt(2.0) * params.attitude_accuracy_deg if decision.used
                            else params.straight_flight_sigma_deg))


def estimate_window(pairs: list[PairData], camera: Camera, params: Params,
                    stamp_ns: int) -> WindowResult:
    """
    Estimate kappa1 from ``pairs`` (re-orienting the stale ones in place) and test it.

    The phi and b_z references are decided once, on the pairs as they come (the image
    rotations and scale they test are not changed by re-correcting the points).
    """
    p, cam = params, camera
    observations = [q.observation() for q in pairs]
    decision = decide_attitude_reference(observations, p.attitude_accuracy_deg,
                                         p.straight_flight_sigma_deg, p.attitude_check_factor,
                                         p.use_attitude)
    sigma_ref = reference_sigma_rad(decision, p)
    altitude = decide_altitude_reference(observations, p.altitude_accuracy_m,
                                         p.attitude_check_factor, p.use_altitude)
    model_floor = kappa1_from_corner_px(p.model_error_corner_px, cam.width, cam.height, cam.K)

    def estimate(window):
        return fit_trends([q.observation() for q in window], sigma_ref, decision.used,
                          p.model_error_rel, model_floor,
                          p.altitude_accuracy_m if altitude.used else None)

    floor = kappa1_from_corner_px(NEGLIGIBLE_CORNER_PX, cam.width, cam.height, cam.K)
    fits, _ = refine(pairs, estimate, cam.K[0, 0], p.robust_scale_px, p.refine_tolerance,
                     floor, p.refine_max_iterations)
    best = fits.best
    corner = corner_distortion_px(best.kappa1, cam.width, cam.height, cam.K)
    corner_std = abs(corner_distortion_px(best.std, cam.width, cam.height, cam.K))
    references = ('pose attitude' if decision.used else 'straight flight',
                  'pose altitude' if altitude.used else 'level flight')
    test = detection_test(best, fits.phi, fits.bz, corner, p.detect_p_value, p.detect_min_r2,
                          p.detect_min_corner_px, p.detect_min_pairs, len(pairs), references)
    prior = cam.prior_kappa1()
    total = prior + best.kappa1
    strips = len({q.strip_id for q in pairs})
    estimate = Estimate(
        stamp_ns=stamp_ns, kappa1=best.kappa1, kappa1_std=best.std,
        kappa1_phi=fits.phi.kappa1, kappa1_phi_std=fits.phi.std, kappa1_bz=fits.bz.kappa1,
        kappa1_bz_std=fits.bz.std,
        k1_opencv=opencv_k1_from_kappa1(total, cam.width, cam.height, cam.K),
        corner_distortion_px=corner, corner_distortion_std_px=corner_std,
        method='/'.join((fits.names, 'attitude_reference' if decision.used
                         else 'straight_flight',
                         'altitude_reference' if altitude.used else 'level_flight')),
        attitude_reason=decision.reason, pairs_in_window=len(pairs),
        frames_in_window=len(pairs) + strips, phi_slope=-2.0 * fits.phi.kappa1,
        p_value=test.p_value, trend_r2=test.trend_r2, bz_agrees=test.bz_agrees,
        test_passed=test.passed, test_failed=tuple(test.failed), detected=test.passed,
        prior_kappa1=prior, kappa1_total=total, altitude_reason=altitude.reason)
    return WindowResult(estimate, decision, altitude)


@dataclass(frozen=True)
class RefinedEstimate:
    """
    The self-calibrating adjustment of a window beside the linear estimate it started from.

    The adjustment is :func:`~radist_ros.core.adjustment.adjust_window`.

    ``model`` is the correction fitted (:data:`~radist_ros.core.adjustment.MODELS`) and
    ``coefficients`` its own, in coordinates normalized by CameraInfo's focal even when the
    adjustment moved it to ``focal_px`` (the same profile in pixels,
    :func:`~radist_ros.core.adjustment.coefficients_for_focal`); ``kappa1`` is the
    first of them and ``kappa1_std`` its sigma alone (with kappa2 beside it, the corner is the
    number to read). ``trusted``: converged,
    and the corner does not rest on a prior its residuals contradict (:func:`refine_window`);
    ``reason`` says why or why not. ``agrees``: within :data:`AGREEMENT_SIGMAS` combined
    sigmas of the linear estimate at the corner. Corner values in px, ``r_ideal - r_dist`` at
    the image corner (+ = barrel), kappa1 in the paper's convention. The corner's sigma holds
    the fixed focal's uncertainty (``focal_uncertainty_rel``, its part
    ``corner_focal_std_px``); ``kappa1_std`` does not.
    """

    kappa1: float
    kappa1_std: float
    model: str
    coefficients: tuple[float, ...]
    corner_distortion_px: float
    corner_distortion_std_px: float
    corner_focal_std_px: float  # the fixed focal's part of it (focal_uncertainty_rel)
    method: str
    tracks: int
    observations: int
    rms_px: float
    phi_prior_rms: float
    height_prior_rms: float
    phi_sigma_deg: float  # the priors' sigmas as finally weighted
    height_sigma_rel: float
    focal_px: float  # as adjusted (focal_sigma_rel > 0 or a block), else CameraInfo's
    trusted: bool
    reason: str
    agrees: bool
    seconds: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def adjustment_pairs(pairs: list[PairData], max_keyframes: int = MAX_ADJUSTED_KEYFRAMES
                     ) -> list[PairData]:
    """
    Return the pairs a flight's adjustment takes.

    Whole strips, the longest first, while their keyframes fit in ``max_keyframes`` (the longest
    strip's last pairs when even it does not), in flight order.
    """
    strips: dict[int, list[PairData]] = {}
    for pair in pairs:
        strips.setdefault(pair.strip_id, []).append(pair)
    chosen, keyframes = set(), 0
    for strip_id, run in sorted(strips.items(), key=lambda s: -len(s[1])):
        if keyframes + len(run) + 1 <= max_keyframes:
            chosen.add(strip_id)
            keyframes += len(run) + 1
    if not chosen:  # one strip longer than the budget: its newest pairs
        longest = max(strips.values(), key=len)
        return longest[-(max_keyframes - 1):]
    return [p for p in pairs if p.strip_id in chosen]


def _prior_sigmas(params: Params, attitude: AttitudeDecision) -> tuple[float, float]:
    """Return the phi reference's sigma per pair (rad) and the level flight's (of height)."""
    phi_sigma = np.radians(np.sqrt(2.0) * params.attitude_accuracy_deg if attitude.used
                           else params.straight_flight_sigma_deg)
    return float(phi_sigma), params.level_flight_sigma_rel


def compare_window(pairs: list[PairData], camera: Camera, params: Params, linear: Estimate,
                   attitude: AttitudeDecision) -> tuple[list[ModelFit], str]:
    """
    Compare the correction models on the longest strip of ``pairs`` (BIC).

    At most :data:`COMPARED_KEYFRAMES` keyframes, with the priors of :func:`refine_window`;
    see :func:`~radist_ros.core.adjustment.compare_models`.
    """
    phi_sigma, height_sigma = _prior_sigmas(params, attitude)
    window = adjustment_pairs(pairs, COMPARED_KEYFRAMES)
    longest = max({p.strip_id for p in window},
                  key=lambda s: sum(p.strip_id == s for p in window))
    return compare_models([p for p in window if p.strip_id == longest], camera.K[0, 0],
                          linear.kappa1, phi_sigma, attitude.used, height_sigma,
                          corner_radius_norm(camera.width, camera.height, camera.K),
                          params.robust_scale_px)


def refine_window(pairs: list[PairData], camera: Camera, params: Params, linear: Estimate,
                  attitude: AttitudeDecision, max_tracks: int = MAX_TRACKS
                  ) -> RefinedEstimate | None:
    """
    Adjust ``pairs`` from the ``linear`` estimate with the same phi reference it used.

    Adjust ``pairs`` from the ``linear`` estimate with the same phi reference it used
    (``attitude``) and level flight; None when the window has too few tie points.

    The correction is ``refine_model``; ``auto`` adjusts kappa1, then kappa1+kappa2 on the
    same observations and sigmas, and keeps the smaller BIC (a real lens with k2, Seneca's,
    moves the corner of a kappa1-only fit by 4 px, docs/benchmarks.md).

    A phi prior whose RMS residual exceeds :data:`PRIOR_RMS_LIMIT` of its sigmas is
    contradicted by the images (a fixed wing's attitude changes degrees between photos; the
    straight-flight sigma is 0.2 deg): its sigma is scaled by that RMS. It is only ever
    widened: on a nadir strip kappa1 rests on it, and there its residuals keep too little
    redundancy to estimate a sigma from. The level-flight sigma is estimated from the images
    both ways (:meth:`~radist_ros.core.adjustment.AdjustmentResult.level_flight_sigma`). The
    window is adjusted again with both, up to :data:`REWEIGHT_ROUNDS` times. Kept at the
    stated sigma, a contradicted prior pulls the corner: on Seneca strip C by 5 px, from 16.7
    to 11.7 px (reference 19.4, docs/benchmarks.md). The sigmas come from the covariance with the
    priors as reweighted: a nadir strip, whose kappa1 rests on the phi prior (the critical
    configuration), gets the wide sigma of a widened prior. Trusted: converged, every prior
    holds at its final sigma, and the corner moves by less than its sigma with the phi prior
    :data:`PHI_TEST_FACTOR` times wider (on parallel nadir strips adjusted one by one the
    prior carries it: on Brighton Beach the corner, -10.1 px, moved 7.1 px; the reference is
    -17.7. Adjusted as one block through their side matches, the images hold it: 0.1 px).
    Strips joined into blocks are named in ``reason`` with the focal the block gave.

    ``max_tracks`` caps the tie points (a block keeps up to
    :data:`~radist_ros.core.adjustment.MAX_BLOCK_TRACKS`): the live window keeps
    :data:`~radist_ros.core.adjustment.MAX_TRACKS` for its time budget, a replay's flight
    adjustment up to ``flight_adjustment_max_tracks``.

    Every solve after the first takes the first one's observations and sigmas (its
    ``weight``) and starts from the chained pairs: the re-solves then differ from the first in
    their priors alone, and skip the robust solve (then about half the refinement's time, a
    dense SVD per step; on the real panel and seven realistic strips the corners moved by at
    most 0.43 px, within a fifth of their sigmas, docs/benchmarks.md).
    """
    p, cam = params, camera
    sigmas = _prior_sigmas(params, attitude)
    radius = corner_radius_norm(cam.width, cam.height, cam.K)
    f = cam.K[0, 0]
    started = time.perf_counter()
    model = 'kappa1' if p.refine_model == 'auto' else p.refine_model
    ties = tie_points(pairs, max_tracks)

    def adjust(sigmas, name=model, weight=None, start=None):
        return adjust_window(ties, f, linear.kappa1, sigmas[0], attitude.used, sigmas[1],
                             p.robust_scale_px, model=name,
                             weight=weight, focal_sigma_rel=p.focal_sigma_rel, start=start)

    result = adjust(sigmas)
    if result is None:
        return None
    observed = result.weight
    if p.refine_model == 'auto':
        two = adjust(sigmas, 'kappa1+kappa2', observed, start=result)
        result = min((result, two), key=lambda r: r.bic)
    stated, widened = sigmas, False  # re-solved from the chained pairs, not from a solution
    for _ in range(REWEIGHT_ROUNDS):
        if not result.converged:
            break
        phi = sigmas[0] * result.phi_prior_rms if result.phi_prior_rms > PRIOR_RMS_LIMIT \
            else sigmas[0]
        height = result.level_flight_sigma(sigmas[1])
        if phi == sigmas[0] and not level_flight_changed(height, sigmas[1]):
            break
        widened |= phi != sigmas[0]
        sigmas = (phi, height)
        result = adjust(sigmas, result.model, observed)
    corner, data_std = result.corner_px(radius, f)
    std = result.corner_px(radius, f, p.focal_uncertainty_rel)[1]
    holds = max(result.phi_prior_rms, result.height_prior_rms) <= PRIOR_RMS_LIMIT
    reason = 'did not converge' if not result.converged else \
        'priors hold' if not widened else \
        (f'phi reference widened to what the images show ({np.degrees(sigmas[0]):.2g} deg)'
         + ('' if holds else f', still contradicted (RMS {result.phi_prior_rms:.1f} / '
                             f'{result.height_prior_rms:.1f} sigma)'))
    if sigmas[1] != stated[1]:
        reason += (f'; level flight as the images show it (heights off a line by '
                   f'{sigmas[1]:.2g} of the height, stated {stated[1]:.2g})')
    if result.joined_strips:
        reason = (f'{result.joined_strips} strips adjusted as blocks through their side '
                  f'matches, focal {result.focal_px:.0f} px; ') + reason
    rests = False
    if result.converged:  # the critical configuration: does the corner rest on the phi prior?
        loose = adjust((sigmas[0] * PHI_TEST_FACTOR, sigmas[1]), result.model, observed)
        moved = abs(loose.corner_px(radius, f)[0] - corner)
        rests = not loose.converged or moved > data_std
        reason += (f'; with the phi prior {PHI_TEST_FACTOR:g} x wider the corner moves '
                   f'{moved:.1f} px: ' + ('it rests on the prior' if rests
                                          else 'the images hold it'))
    trusted = result.converged and holds and not rests
    coefficients = coefficients_for_focal(result.coefficients, result.focal_px, f)
    kappa1_std = float(np.sqrt(result.covariance[0, 0])) * (f / result.focal_px)**2
    linear_std = abs(corner_distortion_px(linear.kappa1_std, cam.width, cam.height, cam.K))
    agrees = bool(abs(corner - linear.corner_distortion_px) <= AGREEMENT_SIGMAS
                  * np.hypot(std, linear_std))
    return RefinedEstimate(
        kappa1=coefficients[0], kappa1_std=kappa1_std, model=result.model,
        coefficients=coefficients, corner_distortion_px=corner,
        corner_distortion_std_px=std,
        corner_focal_std_px=float(np.sqrt(max(std**2 - data_std**2, 0.0))),
        method=f'refined/{result.model}/' + ('attitude_reference' if attitude.used
                                             else 'straight_flight'),
        tracks=result.tracks, observations=result.observations, rms_px=result.rms_px,
        phi_prior_rms=result.phi_prior_rms, height_prior_rms=result.height_prior_rms,
        phi_sigma_deg=float(np.degrees(sigmas[0])), height_sigma_rel=float(sigmas[1]),
        focal_px=result.focal_px,
        trusted=bool(trusted), reason=reason, agrees=agrees,
        seconds=time.perf_counter() - started)


def refine_live_window(pairs: list[PairData], camera: Camera, params: Params,
                       stamp_ns: int) -> RefinedEstimate | None:
    """
    Refine a copy of the live window: its linear estimate again, then :func:`refine_window`.

    The live node runs it in a process of its own on a snapshot of its window (the pairs are
    re-oriented in place), so the per-keyframe path never waits for it.
    """
    linear = estimate_window(pairs, camera, params, stamp_ns)
    return refine_window(pairs, camera, params, linear.estimate, linear.attitude)
