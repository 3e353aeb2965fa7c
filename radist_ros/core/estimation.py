"""
kappa1 from the phi and b_z trends of a continuous relative orientation, and the detection test.

Duan eq. (9)-(11): after relative orientation of a vertical pair with image-scale baseline ``b``
(f = 1), radial distortion shows as ``phi' = -2 b kappa1`` and ``b_z = -b^2 kappa1``; chained
along a strip, ``(phi)_n = -2 B_n kappa1`` (a line) and ``(b_z)_n = -B_n^2 kappa1`` (a parabola)
with ``B_n`` the cumulative baseline.

The live estimator fits the *per-pair increments* (independent errors; the cumulative values are
a random walk, whose generalised least squares is exactly this increment fit), each pair solved
after correcting its points with ``kappa1_applied`` (eq. 2), so the residual ``phi_j = -2 b_j
(kappa1 - kappa1_applied)`` is small and the second-order bias of the linear formula vanishes
(see :mod:`radist_ros.core.refinement`).

The two trends see the real attitude differently. In the phi trend a real rotation looks
exactly like distortion, so a reference attitude ``phi_ref`` (from the pose topic) is subtracted
when it is trusted, and otherwise straight, vertical flight is assumed (``phi_ref = 0``) and the
wander is noise. In the chained b_z the real rotations cancel (the baseline of each pair is
carried through the same rotations the images measured), leaving one tilt per strip; its noise
is the orientation noise and departures from level flight. Those departures are subtracted with
the pose altitude when it agrees with the image scale and departs from a straight line beyond
its stated accuracy (its reference); otherwise level flight (or a steady climb) is assumed.
The best estimate is the inverse-variance mean of the two, and the detection test is applied
to it.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import special

from .conventions import rotation_from_phi_omega_kappa
from .records import PairObservation


@dataclass
class TrendFit:
    """A weighted least-squares kappa1 with its standard error and goodness of fit."""

    kappa1: float
    std: float
    chi2_reduced: float
    r2: float
    dof: int

    @property
    def usable(self) -> bool:
        """Tell whether an estimate is finite, with a finite, non-zero standard error."""
        return bool(np.isfinite(self.kappa1) and 0 < self.std < np.inf)


@dataclass
class AttitudeDecision:
    """Which phi reference the estimate used, and why."""

    used: bool
    reason: str
    rms_deg: float = float('nan')


@dataclass
class AltitudeDecision:
    """Which b_z reference the estimate used (the pose altitude or level flight), and why."""

    used: bool
    reason: str
    rms_m: float = float('nan')


@dataclass
class DetectionTest:
    """The stated test of Sec. 'detection' in the README; ``failed`` names what did not hold."""

    passed: bool
    p_value: float
    trend_r2: float
    bz_agrees: bool
    corner_px: float
    failed: list[str] = field(default_factory=list)


def fit_kappa1_phi(pairs: list[PairObservation], reference_sigma_rad: float,
                   use_reference: bool) -> TrendFit:
    """
    Weighted fit of ``phi_j - phi_ref_j = -2 b_j (kappa1 - kappa1_applied_j)``.

    Each pair's variance is its orientation variance plus ``reference_sigma_rad^2`` (the
    accuracy of the relative attitude reference, or the wander allowed by the straight-flight
    assumption). The standard error is inflated by the Birge ratio when the scatter exceeds
    that prior, so it covers unmodelled attitude changes.
    """
    b = np.array([p.b for p in pairs])
    ref = np.array([(p.pose_phi_rad or 0.0) if use_reference else 0.0 for p in pairs])
    y = np.array([p.phi_rad for p in pairs]) - ref
    kc = np.array([p.kappa1_applied for p in pairs])
    sigma2 = np.array([p.phi_std_rad**2 for p in pairs]) + reference_sigma_rad**2
    per_pair = kc - y / (2.0 * b)
    w = (2.0 * b)**2 / sigma2
    kappa1 = float(np.sum(w * per_pair) / np.sum(w))
    chi2 = float(np.sum(w * (per_pair - kappa1)**2))
    dof = len(pairs) - 1
    chi2_red = chi2 / dof if dof > 0 else 1.0
    std = float(np.sqrt(max(1.0, chi2_red) / np.sum(w)))
    # uncentred R^2 of the equivalent uncorrected trend z_j = -2 b_j kappa1 (through the origin)
    total = float(np.sum(w * per_pair**2))
    r2 = 1.0 - chi2 / total if total > 0 else 0.0
    return TrendFit(kappa1, std, chi2_red, r2, dof)


def pose_height_gain(p: PairObservation) -> float:
    """Height gain of the pair's right camera by the pose (z up), in its model units (b = b_x)."""
    z_left, z_right = p.pose_heights_m
    return (z_right - z_left) * p.b / p.pose_base_m


def fit_kappa1_bz(pairs: list[PairObservation], altitude_sigma_m: float | None = None
                  ) -> TrendFit:
    """
    Fit the parabola of the relative flight height, free of the real attitude changes.

    Each pair's baseline ``B_j = (b_j, b_yj, b_zj)`` is carried into the first camera frame of
    its strip by the product of the image rotations before it (as in
    :mod:`radist_ros.core.chaining`), so the height gain ``e_j = [R_1 ... R_(j-1) B_j]_z`` contains
    the real attitude changes exactly and they cancel: over level flight only the tilt
    ``theta_s`` of the strip's first camera along the baseline is left, ``e_j = -theta_s b_j``.
    Radial distortion adds ``-kappa1 a_j + c_j`` with ``a_j = b_j^2 + 2 b_j sum_(i<j) b_i``
    (Duan eq. 10-11 per increment) and ``c_j`` the same sums weighted by each pair's correction
    ``kappa1_applied``. kappa1 and one ``theta_s`` per strip are fitted by weighted least squares.
    Strips of a single pair carry no information and are left out; with no degree of freedom
    left the fit is not made (NaN). The standard error is inflated by the Birge ratio. Unlike
    the phi trend, this needs no attitude reference: the attitude wander of a strip does not
    reach it, only departures from level flight do (a steady climb looks like the tilt).

    With ``altitude_sigma_m`` (the pose altitude is the reference, see
    :func:`decide_altitude_reference`) those departures are subtracted: each pair's pose height
    gain in model units, ``(z_right - z_left) b_j / |B_j|`` (the pose base ``|B_j|`` in m), with
    the variance of two such heights, ``2 (sigma_z b_j / |B_j|)^2``, added to the pair's.
    """
    rows: list[tuple[int, float, float, float, float]] = []  # strip, a, b, y, variance
    strip, counts = None, {}
    for p in pairs:
        if p.strip_id != strip:
            strip, rotation = p.strip_id, np.eye(3)
            phi_var_cum, b_cum, bkc_cum = 0.0, 0.0, 0.0
        e = float((rotation @ np.array([p.b, p.by, p.bz]))[2])
        a = p.b**2 + 2.0 * p.b * b_cum
        c = p.kappa1_applied * p.b**2 + 2.0 * p.b * bkc_cum
        variance = p.bz_std**2 + p.b**2 * phi_var_cum
        if altitude_sigma_m is not None:
            e -= pose_height_gain(p)
            variance += 2.0 * (altitude_sigma_m * p.b / p.pose_base_m)**2
        rows.append((p.strip_id, a, p.b, c - e, variance))
        counts[p.strip_id] = counts.get(p.strip_id, 0) + 1
        rotation = rotation @ rotation_from_phi_omega_kappa(p.phi_rad, p.omega_rad, p.kappa_rad)
        phi_var_cum += p.phi_std_rad**2
        b_cum += p.b
        bkc_cum += p.b * p.kappa1_applied
    strips = sorted(s for s, n in counts.items() if n > 1)
    rows = [r for r in rows if r[0] in strips]
    dof = len(rows) - 1 - len(strips)
    if dof < 1:  # no scatter to check the fit against
        return TrendFit(float('nan'), float('inf'), float('nan'), 0.0, 0)
    sqrt_w = 1.0 / np.sqrt(np.maximum([r[4] for r in rows], 1e-18))
    tilt_columns = np.array([[r[2] if r[0] == s else 0.0 for s in strips] for r in rows])
    design = np.column_stack([[r[1] for r in rows], tilt_columns]) * sqrt_w[:, None]
    y = np.array([r[3] for r in rows]) * sqrt_w
    solution, *_ = np.linalg.lstsq(design, y, rcond=None)
    chi2 = float(np.sum((y - design @ solution)**2))
    tilt_only, *_ = np.linalg.lstsq(design[:, 1:], y, rcond=None)
    chi2_tilt_only = float(np.sum((y - design[:, 1:] @ tilt_only)**2))
    chi2_red = chi2 / dof
    cov = np.linalg.pinv(design.T @ design)
    std = float(np.sqrt(max(1.0, chi2_red) * cov[0, 0]))
    r2 = 1.0 - chi2 / chi2_tilt_only if chi2_tilt_only > 0 else 0.0
    return TrendFit(float(solution[0]), std, chi2_red, r2, dof)


def combine_trends(phi_fit: TrendFit, bz_fit: TrendFit, model_error_rel: float = 0.0,
                   model_error_kappa1: float = 0.0) -> TrendFit:
    """
    Inverse-variance mean of the phi and b_z estimates, the best kappa1 of a window.

    The two are nearly independent: the phi trend's error is the attitude reference's (or the
    real wander under the straight-flight assumption), the b_z trend's is the orientation noise
    and any departure from level flight. When they disagree beyond their errors the standard
    error is inflated by the Birge ratio. Then the model's own (type B) uncertainty is added in
    quadrature, ``model_error_rel * |kappa1|`` and ``model_error_kappa1``: what no scatter
    shows, such as the image-scale baseline's common scale error or the residual the
    refinement tolerance leaves to the linear formula. R^2 is the same weighted mean; the
    degrees of freedom are those of the fit that carries more weight.
    """
    fits = [f for f in (phi_fit, bz_fit) if f.usable]
    if not fits:
        return phi_fit
    w = np.array([1.0 / f.std**2 for f in fits])
    k = np.array([f.kappa1 for f in fits])
    kappa1 = float(np.sum(w * k) / np.sum(w))
    chi2_red = float(np.sum(w * (k - kappa1)**2)) / (len(fits) - 1) if len(fits) > 1 else 1.0
    std = float(np.sqrt(max(1.0, chi2_red) / np.sum(w) + (model_error_rel * kappa1)**2
                        + model_error_kappa1**2))
    r2 = float(np.sum(w * [f.r2 for f in fits]) / np.sum(w))
    return TrendFit(kappa1, std, chi2_red, r2, fits[int(np.argmax(w))].dof)


@dataclass
class TrendFits:
    """The phi and b_z fits of one window and their combination, ``best``."""

    phi: TrendFit
    bz: TrendFit
    best: TrendFit

    @property
    def kappa1(self) -> float:
        return self.best.kappa1

    @property
    def names(self) -> str:
        """Which trends the best estimate uses, e.g. ``phi_trend+bz_trend``."""
        return '+'.join(name for name, f in (('phi_trend', self.phi), ('bz_trend', self.bz))
                        if f.usable) or 'phi_trend'


def fit_trends(pairs: list[PairObservation], reference_sigma_rad: float, use_reference: bool,
               model_error_rel: float = 0.0, model_error_kappa1: float = 0.0,
               altitude_sigma_m: float | None = None) -> TrendFits:
    """Both trend fits of ``pairs`` and their combination (see :func:`combine_trends`)."""
    phi_fit = fit_kappa1_phi(pairs, reference_sigma_rad, use_reference)
    bz_fit = fit_kappa1_bz(pairs, altitude_sigma_m)
    return TrendFits(phi_fit, bz_fit, combine_trends(phi_fit, bz_fit, model_error_rel,
                                                     model_error_kappa1))


def endpoint_kappa1(phi_n: float, bz_n: float, steps: int, f: float, b: float
                    ) -> tuple[float, float]:
    """
    Apply the paper's estimator, eq. (11): kappa1 from (phi)_n and from (b_z)_n.

    :param steps: n - 1, the number of pairs from image 1 to image n.
    :param f: focal length and ``b`` the per-pair baseline, in the same units as b_z.
    """
    kappa_phi = -phi_n / (2.0 * steps * f * b)
    kappa_bz = -bz_n / (steps**2 * f * b**2)
    return kappa_phi, kappa_bz


def decide_attitude_reference(pairs: list[PairObservation], attitude_accuracy_deg: float,
                              straight_flight_sigma_deg: float, check_factor: float,
                              enabled: bool = True) -> AttitudeDecision:
    """
    Use the pose attitude as the phi reference only if it is worth it and agrees with images.

    Radial distortion leaves omega' and kappa' of a vertical pair untouched (eq. 9), so the
    image rotations about x and z test the pose attitude independently of kappa1: their RMS
    difference must stay within ``check_factor`` times the stated relative accuracy.
    """
    if not enabled:
        return AttitudeDecision(False, 'attitude reference disabled by parameter')
    with_pose = [p for p in pairs if p.pose_phi_rad is not None]
    if not with_pose or len(with_pose) < len(pairs):
        return AttitudeDecision(False, 'no pose attitude for every pair')
    relative_sigma_deg = np.sqrt(2.0) * attitude_accuracy_deg
    if relative_sigma_deg >= straight_flight_sigma_deg:
        return AttitudeDecision(False, f'stated attitude accuracy {attitude_accuracy_deg:g} deg '
                                       'is no better than the straight-flight assumption')
    diffs = np.array([[p.omega_rad - p.pose_omega_rad, p.kappa_rad - p.pose_kappa_rad]
                      for p in with_pose])
    rms_deg = float(np.degrees(np.sqrt(np.mean(diffs**2))))
    if rms_deg > check_factor * relative_sigma_deg:
        return AttitudeDecision(False, f'pose attitude disagrees with image rotations: RMS '
                                       f'{rms_deg:.3f} deg over {len(with_pose)} pairs, stated '
                                       f'{attitude_accuracy_deg:g} deg per frame', rms_deg)
    return AttitudeDecision(True, f'pose attitude agrees with image rotations (RMS '
                                  f'{rms_deg:.3f} deg)', rms_deg)


def image_heights_m(pairs: list[PairObservation]) -> np.ndarray:
    """Height above the ground each pair sees, from the image scale: ``|B_j| / b_j`` (m)."""
    return np.array([p.pose_base_m / p.b for p in pairs])


def decide_altitude_reference(pairs: list[PairObservation], altitude_accuracy_m: float,
                              check_factor: float, enabled: bool = True) -> AltitudeDecision:
    """
    Use the pose altitude as the b_z reference only if it agrees with the images and is needed.

    The image scale gives each pair's height above the ground it sees, ``H_j = |B_j| / b_j``
    (:func:`image_heights_m`), independently of kappa1 and of where the pose frame's origin is.
    Along a strip ``H_j`` minus the pose height of the pair must then stay constant (the ground
    height in the pose frame). The RMS of that difference about each strip's mean must stay
    within ``check_factor`` times its expected scatter ``sqrt(sigma_H^2 + sigma_z^2 / 2)``:
    ``sigma_H`` is the image heights' own noise, from the scatter of their steps from pair to
    pair (so a real climb, which moves both, is not counted), ``sigma_z`` the stated accuracy.
    A consumer GPS whose altitude climbs 30 m while the images see the same height fails.

    It is needed when the pose heights depart from a straight line along each strip (level
    flight or a steady climb, which the b_z fit's tilt absorbs) by more than ``check_factor``
    times ``sigma_z``: an altitude hold that hunts. Otherwise level flight is kept, as it is the
    more precise reference (no pose noise enters the fit).
    """
    if not enabled:
        return AltitudeDecision(False, 'altitude reference disabled by parameter')
    if any(p.pose_heights_m is None or not p.pose_base_m for p in pairs):
        return AltitudeDecision(False, 'no pose altitude for every pair')
    heights = image_heights_m(pairs)
    strips = np.array([p.strip_id for p in pairs])
    pose_z = np.array([np.mean(p.pose_heights_m) for p in pairs])
    along = np.array([p.pose_base_m for p in pairs])
    offsets, steps, departures = [], [], []
    for s in np.unique(strips):
        h, z, x = heights[strips == s], pose_z[strips == s], np.cumsum(along[strips == s])
        if len(h) > 2:
            offsets.extend((h - z) - np.mean(h - z))
            steps.extend(np.diff(h) - np.mean(np.diff(h)))
            departures.extend(z - np.polyval(np.polyfit(x, z, 1), x))
    if len(steps) < 2:
        return AltitudeDecision(False, 'no strip of three pairs to check the pose altitude '
                                       'against the image scale')
    sigma_h = float(np.sqrt(np.mean(np.square(steps)) / 2.0))
    rms_m = float(np.sqrt(np.mean(np.square(offsets))))
    allowed_m = check_factor * np.sqrt(sigma_h**2 + altitude_accuracy_m**2 / 2.0)
    if rms_m > allowed_m:
        return AltitudeDecision(False, f'pose altitude disagrees with the image scale: RMS '
                                       f'{rms_m:.2f} m over {len(offsets)} pairs, allowed '
                                       f'{allowed_m:.2f} m', rms_m)
    departure_m = float(np.sqrt(np.mean(np.square(departures))))
    if departure_m <= check_factor * altitude_accuracy_m:
        return AltitudeDecision(False, f'pose altitude agrees with the image scale (RMS '
                                       f'{rms_m:.2f} m) and departs from level flight by '
                                       f'{departure_m:.2f} m RMS, within its stated '
                                       f'{altitude_accuracy_m:g} m: level flight kept', rms_m)
    return AltitudeDecision(True, f'pose altitude agrees with the image scale (RMS {rms_m:.2f}'
                                  f' m) and departs from level flight by {departure_m:.2f} m '
                                  'RMS', rms_m)


def trends_agree(phi_fit: TrendFit, bz_fit: TrendFit) -> bool:
    """
    Tell whether the b_z curvature does not contradict the phi trend.

    A trend that gave no estimate (NaN: too few pairs for the b_z fit's tilt nuisance) cannot
    contradict the other. Otherwise they agree in sign, or one of them is within ``2 sigma`` of
    zero (then its sign says nothing). Without a standard error for b_z (a table from other
    software) only the signs are compared, as in the paper.
    """
    if not (np.isfinite(phi_fit.kappa1) and np.isfinite(bz_fit.kappa1)):
        return True
    if np.sign(bz_fit.kappa1) == np.sign(phi_fit.kappa1):
        return True
    t = [abs(f.kappa1) / f.std for f in (phi_fit, bz_fit) if f.usable]
    return len(t) == 2 and min(t) < 2.0


def detection_test(best: TrendFit, phi_fit: TrendFit, bz_fit: TrendFit, corner_px: float,
                   p_max: float, r2_min: float, corner_min_px: float, min_pairs: int,
                   n_pairs: int, references: tuple[str, str] = ('', '')) -> DetectionTest:
    """
    Run the trend test on the best estimate ``best`` (see :func:`combine_trends`).

    - kappa1 differs from zero: two-sided t-test, ``p < p_max`` (dof of ``best``);
    - the trends explain the data: ``R^2 >= r2_min``;
    - the b_z parabola does not contradict the phi trend (:func:`trends_agree`);
    - the implied corner distortion ``|kappa1 r^3 f|`` is at least ``corner_min_px``.

    When it fails, the last entry of ``failed`` says what the test rested on: each trend with
    its reference (``references``: the phi trend's and the b_z trend's, e.g. ``straight
    flight``, ``pose altitude``), or that it gave no estimate and was left out.
    """
    failed = []
    if n_pairs < min_pairs:
        failed.append(f'{n_pairs} pairs < {min_pairs}')
    if best.usable:
        t = best.kappa1 / best.std
        p_value = float(2.0 * special.stdtr(max(best.dof, 1), -abs(t)))  # Student t, two-sided
    else:
        p_value = 1.0
    if not p_value < p_max:
        failed.append(f'p {p_value:.3g} >= {p_max:g}')
    if best.r2 < r2_min:
        failed.append(f'R2 {best.r2:.2f} < {r2_min:g}')
    bz_agrees = trends_agree(phi_fit, bz_fit)
    if not bz_agrees:
        failed.append('b_z curvature contradicts the phi trend')
    if not abs(corner_px) >= corner_min_px:
        failed.append(f'corner {abs(corner_px):.2f} px < {corner_min_px:g} px')
    if failed:
        used = [f'{name} ({reference})' if fit.usable else f'{name} left out (no estimate)'
                for name, fit, reference in (('phi_trend', phi_fit, references[0]),
                                             ('bz_trend', bz_fit, references[1]))]
        failed.append('tested ' + ', '.join(used).replace(' ()', ''))
    return DetectionTest(not failed, p_value, best.r2, bz_agrees, corner_px, failed)


class Hysteresis:
    """
    Debounces the detection flag.

    It rises after ``on_count`` passes in a row, falls after ``off_count`` failures in a row, so
    one noisy keyframe does not flip it.
    """

    def __init__(self, on_count: int = 2, off_count: int = 3):
        self.on_count, self.off_count = on_count, off_count
        self.state = False
        self._streak = 0

    def update(self, passed: bool) -> bool:
        """Feed one test result; return the debounced flag."""
        if passed != self.state:
            self._streak += 1
            if self._streak >= (self.on_count if passed else self.off_count):
                self.state, self._streak = passed, 0
        else:
            self._streak = 0
        return self.state

    def reset(self) -> None:
        """Forget the history (a lens change, a new flight)."""
        self.state, self._streak = False, 0
