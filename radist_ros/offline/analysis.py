"""
Post-flight analysis of one replayed flight: what a report and a summary need after the run.

A :class:`FlightAnalysis` is fed as the pipeline runs - its events (:meth:`collect`), every pair
the window takes (:meth:`keep_pair`, the pipeline's ``on_pair``), the pose track and the frames
seen - and afterwards estimates each strip and the whole flight on their own
(:func:`~radist_ros.core.window.estimate_window`, no hysteresis), chains every strip before and
after correction (Duan Fig. 8 and 9) and draws the radial profiles. It keeps every oriented pair
(about 40 kB each), which a replay can afford and the live node does not do.
:mod:`radist_ros.offline.report` renders the
:class:`~radist_ros.offline.report_data.ReportData` it assembles.
"""

import time
from dataclasses import replace

import numpy as np

from ..core.adjustment import ModelFit
from ..core.chaining import chain, scale_transfer
from ..core.conventions import (
    corner_distortion_px,
    corner_radius_norm,
    correct_points,
    polynomial_profile_px,
    radial_profile_px,
)
from ..core.estimation import AttitudeDecision
from ..core.orientation import GROSS_ERROR_SIGMAS, coplanarity_residuals_px, mad_sigma
from ..core.params import Params
from ..core.records import (
    Camera,
    Estimate,
    LensChangeRecord,
    PairData,
    PairRecord,
    Rejection,
)
from ..core.refinement import orient_pair
from ..core.window import (
    RefinedEstimate,
    adjustment_pairs,
    compare_window,
    estimate_window,
    refine_window,
)
from .report_data import Profile, ReportData, ResidualProfile, StripTrend

SKIPPED = 'skipped'  # status of a frame neither used nor rejected (overlap, or a lone strip start)
KEYFRAME = 'keyframe'
RESIDUAL_BANDS = 8
# the report's re-orientations are only drawn: solved to 1e-8 (half the iterations) they
# were within 3e-6 sigma of the 1e-14 solves on the 10-strip lawnmower's 231
VIEW_TOLERANCE = 1e-8


def _radius_residuals(pairs: list[PairData], focal_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(radius px, residual px) of every tie point of the oriented ``pairs``, gross errors out."""
    radii, residuals = [np.zeros(0)], [np.zeros(0)]
    for pair in pairs:
        if pair.ro is None:
            continue
        left = correct_points(pair.left, pair.kappa1_applied)
        right = correct_points(pair.right, pair.kappa1_applied)
        r = coplanarity_residuals_px(pair.ro.params, pair.ro.bx, left, right, focal_px)
        keep = np.abs(r) < max(3.0, GROSS_ERROR_SIGMAS * mad_sigma(r))
        radius = np.maximum(np.linalg.norm(pair.left, axis=1),
                            np.linalg.norm(pair.right, axis=1)) * focal_px
        radii.append(radius[keep])
        residuals.append(r[keep])
    return np.concatenate(radii), np.concatenate(residuals)


def residual_profile(before: list[PairData], after: list[PairData], focal_px: float,
                     corner_px: float) -> ResidualProfile:
    """:class:`ResidualProfile` of the same pairs oriented before and after correction."""
    edges = np.linspace(0.0, corner_px, RESIDUAL_BANDS + 1)

    def band_rms(pairs):
        radius, residual = _radius_residuals(pairs, focal_px)
        band = np.clip(np.digitize(radius, edges) - 1, 0, RESIDUAL_BANDS - 1)
        counts = np.bincount(band, minlength=RESIDUAL_BANDS)
        sums = np.bincount(band, residual**2, minlength=RESIDUAL_BANDS)
        with np.errstate(invalid='ignore', divide='ignore'):
            return np.sqrt(sums / counts), counts

    before_px, counts = band_rms(before)
    after_px, _ = band_rms(after)
    return ResidualProfile((edges[:-1] + edges[1:]) / 2, before_px, after_px, counts)


def chain_corrected(pairs: list[PairData], kappa1_applied: float, focal_px: float,
                    robust_scale_px: float) -> tuple[np.ndarray, list[PairData]]:
    """
    Chain one strip's pairs re-oriented with ``kappa1_applied``.

    :func:`~radist_ros.core.chaining.chain` of one strip's consecutive pairs re-oriented
    with ``kappa1_applied`` (paper convention; 0 = the points as imaged), the scale transferred
    again, and the re-oriented copies. The pairs themselves are left as they are, so
    before/after views of one strip agree on everything but the correction (Duan Fig. 8, 9).
    """
    oriented: list[PairData] = []
    for pair in pairs:
        copy = replace(pair)
        orient_pair(copy, kappa1_applied, focal_px, robust_scale_px, tolerance=VIEW_TOLERANCE)
        s = scale_transfer(oriented[-1], copy) if oriented else None
        copy.scale = oriented[-1].scale * (s if s is not None else 1.0) if oriented else 1.0
        oriented.append(copy)
    return chain(oriented), oriented


class FlightAnalysis:
    """The replay's record of one flight and the estimates made from all of it."""

    def __init__(self, params: Params):
        self.params = params
        self.pair_records: list[PairRecord] = []
        self.estimates: list[Estimate] = []
        self.frame_status: dict[int, str] = {}
        self.pose_stamps: list[int] = []
        self.pose_east_north: list[tuple[float, float]] = []
        self.lens_changes: list[LensChangeRecord] = []
        self._pairs: list[PairData] = []
        self.model_fits: list[ModelFit] = []  # with compare_models, after adjusted
        self.model_chosen = ''
        self.model_seconds = 0.0

    # -- fed during the run -------------------------------------------------------------------
    def keep_pair(self, pair: PairData) -> None:
        """Keep a pair the pipeline's window took (pass as the pipeline's ``on_pair``)."""
        self._pairs.append(pair)

    def add_pose_position(self, stamp_ns: int, position_m: np.ndarray) -> None:
        """Keep a pose's position for the map of image centres (non-finite ones are left out)."""
        if np.all(np.isfinite(position_m)):
            self.pose_stamps.append(stamp_ns)
            self.pose_east_north.append((float(position_m[0]), float(position_m[1])))

    def saw_frame(self, stamp_ns: int) -> None:
        """Note that a frame arrived; it stays 'skipped' unless an event says otherwise."""
        self.frame_status.setdefault(stamp_ns, SKIPPED)

    def collect(self, events) -> None:
        """Record the pipeline's events: pairs, estimates, rejections."""
        for event in events:
            if isinstance(event, PairRecord):
                self.pair_records.append(event)
                self.frame_status[event.stamp_left_ns] = KEYFRAME
                self.frame_status[event.stamp_right_ns] = KEYFRAME
            elif isinstance(event, Estimate):
                self.estimates.append(event)
            elif isinstance(event, LensChangeRecord):
                self.lens_changes.append(event)
            elif isinstance(event, Rejection) and \
                    self.frame_status.get(event.stamp_ns) != KEYFRAME:
                self.frame_status[event.stamp_ns] = event.reason

    # -- after the run ------------------------------------------------------------------------
    def current_lens_pairs(self) -> list[PairData]:
        """Return the kept pairs of the lens the flight ended with (after the last lens change)."""
        if not self.lens_changes:
            return self._pairs
        start = self.lens_changes[-1].after_ns
        return [q for q in self._pairs if q.stamp_left_ns >= start]

    def strips(self) -> dict[int, list[PairData]]:
        """Return the pairs of the current lens by strip id, in flight order."""
        strips: dict[int, list[PairData]] = {}
        for pair in self.current_lens_pairs():
            strips.setdefault(pair.strip_id, []).append(pair)
        return strips

    def combined_estimates(self, camera: Camera | None
                           ) -> tuple[list[dict], Estimate | None, RefinedEstimate | None]:
        """
        Estimate each strip, the whole flight, and the flight's self-calibrating adjustment.

        :meth:`trend_estimates`, then :meth:`adjusted`: (per strip, flight, adjustment).
        """
        per_strip, estimate, attitude = self.trend_estimates(camera)
        return per_strip, estimate, self.adjusted(camera, estimate, attitude)

    def trend_estimates(self, camera: Camera | None
                        ) -> tuple[list[dict], Estimate | None, AttitudeDecision | None]:
        """
        Estimate each strip and the whole flight from the trends: (per strip, flight, attitude).

        Each strip of two pairs or more on its own, then all pairs of the flight together
        (the per-pair increments combine across strips, Duan eq. 10 summed over strips), with
        the flight's attitude reference for :meth:`adjusted`. After a lens change only the
        pairs of the new lens count. ``test_passed`` is each one's detection test, without
        hysteresis.
        """
        pairs_now = self.current_lens_pairs()
        if camera is None or len(pairs_now) < 2:
            return [], None, None
        stamp = pairs_now[-1].stamp_right_ns
        per_strip = []
        for strip_id, pairs in sorted(self.strips().items()):
            if len(pairs) < 2:
                continue
            est = estimate_window(pairs, camera, self.params, stamp).estimate
            per_strip.append({'strip': strip_id, 'pairs': len(pairs), 'kappa1': est.kappa1,
                              'kappa1_std': est.kappa1_std, 'kappa1_bz_std': est.kappa1_bz_std,
                              'corner_distortion_px': est.corner_distortion_px,
                              'test_passed': est.test_passed})
        flight = estimate_window(pairs_now, camera, self.params, stamp)
        return per_strip, flight.estimate, flight.attitude

    def adjusted(self, camera: Camera | None, estimate: Estimate | None,
                 attitude: AttitudeDecision | None) -> RefinedEstimate | None:
        """
        Run the flight's self-calibrating adjustment and the model comparison, if asked.

        The adjustment of the flight (``refine_adjustment``, its longest strips) starts from the
        trends' ``estimate`` and ``attitude`` (:meth:`trend_estimates`); it is published instead
        of the trends when it is trusted and agrees with them
        (:func:`~radist_ros.core.publish.choose_published`). With ``compare_models`` each model
        is fitted too (:attr:`model_fits`, :attr:`model_chosen`).
        """
        if estimate is None:
            return None
        pairs_now, refined = self.current_lens_pairs(), None
        if self.params.refine_adjustment:
            refined = refine_window(adjustment_pairs(pairs_now), camera, self.params,
                                    estimate, attitude,
                                    self.params.flight_adjustment_max_tracks)
        if self.params.compare_models:
            started = time.perf_counter()
            self.model_fits, self.model_chosen = compare_window(pairs_now, camera, self.params,
                                                                estimate, attitude)
            self.model_seconds = time.perf_counter() - started
        return refined

    def report_data(self, title: str, summary: dict, truth_kappa1: float | None,
                    camera: Camera | None, best: Estimate | None, t0_ns: int,
                    names: dict[int, str] | None = None) -> ReportData:
        """
        Gather what the report draws.

        The estimates over time, the map of frames by status (and photo file ``names`` by stamp),
        each strip's trends before and after correction with ``best``, the radial profiles.
        """
        data = ReportData(title=title, summary=summary, truth_kappa1=truth_kappa1)
        if self.estimates:
            data.estimate_times_s = np.array([(e.stamp_ns - t0_ns) / 1e9
                                              for e in self.estimates])
            data.estimate_kappa1 = np.array([e.kappa1 for e in self.estimates])
            data.estimate_std = np.array([e.kappa1_std for e in self.estimates])
            data.estimate_detected = np.array([e.detected for e in self.estimates])
        data.lens_change_times_s = np.array([(c.after_ns - t0_ns) / 1e9
                                             for c in self.lens_changes])
        self._frame_map(data, names or {})
        if camera is None or best is None:
            return data
        f = camera.K[0, 0]
        data.kappa1_to_corner_px = corner_distortion_px(1.0, camera.width, camera.height,
                                                        camera.K)
        as_imaged, corrected = [], []
        for strip_id, pairs in sorted(self.strips().items()):
            before, before_pairs = chain_corrected(pairs, 0.0, f, self.params.robust_scale_px)
            after, after_pairs = chain_corrected(pairs, best.kappa1, f,
                                                 self.params.robust_scale_px)
            data.trends.append(StripTrend(strip_id, before, after))
            as_imaged += before_pairs
            corrected += after_pairs
        corner = corner_radius_norm(camera.width, camera.height, camera.K) * f
        data.residuals = residual_profile(as_imaged, corrected, f, corner)
        data.profiles = radial_profiles(camera, best, truth_kappa1)
        return data

    def _frame_map(self, data: ReportData, names: dict[int, str]) -> None:
        """
        Place the image centres on the map, from the pose track, in flight order.

        Image centres interpolated from the pose track, in flight order, with each frame's
        status and file name.
        """
        stamps = sorted(self.frame_status)
        if not stamps or not self.pose_stamps:
            return
        en = np.array(self.pose_east_north)
        t = np.array(self.pose_stamps, dtype=float)
        order = np.argsort(t)
        inside = (np.array(stamps) >= t[order[0]]) & (np.array(stamps) <= t[order[-1]])
        data.frames_east_m = np.where(inside, np.interp(stamps, t[order], en[order, 0]), np.nan)
        data.frames_north_m = np.where(inside, np.interp(stamps, t[order], en[order, 1]),
                                       np.nan)
        data.frames_status = [self.frame_status[s] for s in stamps]
        data.frames_name = [names.get(s, '') for s in stamps]


def radial_profiles(camera: Camera, best: Estimate, truth_kappa1: float | None
                    ) -> list[Profile]:
    """
    Return the radial profiles: the estimate's, the calibration's, and the truth's.

    The estimate's radial profile (on top of the CameraInfo calibration) with its 1-sigma
    band, the calibration's own, and the truth when known, from the centre to the corner.
    """
    f = camera.K[0, 0]
    radii = np.linspace(0.0, corner_radius_norm(camera.width, camera.height, camera.K) * f, 200)
    prior = np.asarray(camera.D, float)[[0, 1, 4]]
    profiles = [
        Profile(f'estimate{" (CameraInfo calibration + residual)" if camera.has_prior else ""}, '
                f'kappa1 {best.kappa1:.4g} +- {best.kappa1_std:.2g}',
                radii, polynomial_profile_px(prior, radii, f, best.kappa1),
                np.abs(radial_profile_px(best.kappa1_std, radii, f))),
        Profile('calibration in CameraInfo' + ('' if camera.has_prior else ' (none: D = 0)'),
                radii, polynomial_profile_px(prior, radii, f), style='--'),
    ]
    if truth_kappa1 is not None:
        profiles.append(Profile('truth (simulation)', radii,
                                radial_profile_px(truth_kappa1, radii, f), style=':'))
    return profiles
