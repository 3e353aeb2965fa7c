"""kappa1 from the phi and b_z trends of a continuous relative orientation, and the detection test.

Duan eq. (9)-(11): after relative orientation of a vertical pair with image-scale baseline ``b``
(f = 1), radial distortion shows as ``phi' = -2 b kappa1`` and ``b_z = -b^2 kappa1``; chained
along a strip, ``(phi)_n = -2 B_n kappa1`` (a line) and ``(b_z)_n = -B_n^2 kappa1`` (a parabola)
with ``B_n`` the cumulative baseline.

The live estimator fits the *per-pair increments* (independent errors; the cumulative values are
a random walk, whose generalised least squares is exactly this increment fit), each pair solved
after correcting its points with ``kappa_c`` (eq. 2), so the residual ``phi_j = -2 b_j (kappa1 -
kappa_c)`` is small and the second-order bias of the linear formula vanishes (see
:mod:`radist_ros.refinement`). A reference attitude ``phi_ref`` (from the pose topic) is
subtracted when it is trusted; otherwise straight, vertical flight is assumed (``phi_ref = 0``).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import stats


@dataclass
class PairObservation:
    """What the estimator needs from one oriented pair (angles in rad, lengths normalized)."""

    strip_id: int
    b: float                 # image-scale baseline of the pair (its bx), base / height
    phi_rad: float           # relative phi after correcting the points with kappa_c
    phi_std_rad: float
    bz: float                # relative b_z (pair model units) after the same correction
    bz_std: float
    omega_rad: float
    kappa_rad: float
    kappa_c: float = 0.0     # kappa1 (paper convention) the points were corrected with
    pose_phi_rad: float | None = None     # same angles from the pose topic, if any
    pose_omega_rad: float | None = None
    pose_kappa_rad: float | None = None


@dataclass
class TrendFit:
    """A weighted least-squares kappa1 with its standard error and goodness of fit."""

    kappa1: float
    std: float
    chi2_reduced: float
    r2: float
    dof: int


@dataclass
class AttitudeDecision:
    """Which phi reference the estimate used, and why."""

    used: bool
    reason: str
    rms_deg: float = float('nan')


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
    """Weighted fit of ``phi_j - phi_ref_j = -2 b_j (kappa1 - kappa_c_j)``.

    Each pair's variance is its orientation variance plus ``reference_sigma_rad^2`` (the
    accuracy of the relative attitude reference, or the wander allowed by the straight-flight
    assumption). The standard error is inflated by the Birge ratio when the scatter exceeds
    that prior, so it covers unmodelled attitude changes.
    """
    b = np.array([p.b for p in pairs])
    ref = np.array([(p.pose_phi_rad or 0.0) if use_reference else 0.0 for p in pairs])
    y = np.array([p.phi_rad for p in pairs]) - ref
    kc = np.array([p.kappa_c for p in pairs])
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


def fit_kappa1_bz(pairs: list[PairObservation], use_reference: bool) -> TrendFit:
    """Fit the parabola of the relative flight height from per-pair increments.

    In pair j's own units the chained height gains ``e_j = b_zj + b_j Phi_(j-1)``, with
    ``Phi`` the strip's cumulative phi since the window start (rotated baseline, Duan Fig. 4).
    Its model is ``e_j = -kappa1 a_j + c_j`` with ``a_j = b_j^2 + 2 b_j sum_(i<j) b_i`` and
    ``c_j`` the same sums weighted by each pair's correction ``kappa_c``.
    """
    a_list, y_list, var_list = [], [], []
    strip = None
    for p in pairs:
        if p.strip_id != strip:
            strip, phi_cum, phi_var_cum, b_cum, bkc_cum = p.strip_id, 0.0, 0.0, 0.0, 0.0
        ref = (p.pose_phi_rad or 0.0) if use_reference else 0.0
        e = p.bz + p.b * phi_cum
        a = p.b**2 + 2.0 * p.b * b_cum
        c = p.kappa_c * p.b**2 + 2.0 * p.b * bkc_cum
        a_list.append(a)
        y_list.append(c - e)
        var_list.append(p.bz_std**2 + p.b**2 * phi_var_cum)
        phi_cum += p.phi_rad - ref
        phi_var_cum += p.phi_std_rad**2
        b_cum += p.b
        bkc_cum += p.b * p.kappa_c
    a, y = np.array(a_list), np.array(y_list)
    w = 1.0 / np.maximum(np.array(var_list), 1e-18)
    kappa1 = float(np.sum(w * a * y) / np.sum(w * a * a))
    dof = len(pairs) - 1
    chi2 = float(np.sum(w * (y - kappa1 * a)**2))
    chi2_red = chi2 / dof if dof > 0 else 1.0
    std = float(np.sqrt(max(1.0, chi2_red) / np.sum(w * a * a)))
    total = float(np.sum(w * y * y))
    r2 = 1.0 - chi2 / total if total > 0 else 0.0
    return TrendFit(kappa1, std, chi2_red, r2, dof)


def endpoint_kappa1(phi_n: float, bz_n: float, steps: int, f: float, b: float
                    ) -> tuple[float, float]:
    """The paper's estimator, eq. (11): ``(kappa1 from (phi)_n, kappa1 from (b_z)_n)``.

    :param steps: n - 1, the number of pairs from image 1 to image n.
    :param f: focal length and ``b`` the per-pair baseline, in the same units as b_z.
    """
    kappa_phi = -phi_n / (2.0 * steps * f * b)
    kappa_bz = -bz_n / (steps**2 * f * b**2)
    return kappa_phi, kappa_bz


def decide_attitude_reference(pairs: list[PairObservation], attitude_accuracy_deg: float,
                              straight_flight_sigma_deg: float, check_factor: float,
                              enabled: bool = True) -> AttitudeDecision:
    """Use the pose attitude as the phi reference only if it is worth it and agrees with images.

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


def detection_test(phi_fit: TrendFit, bz_fit: TrendFit, corner_px: float, p_max: float,
                   r2_min: float, corner_min_px: float, min_pairs: int,
                   n_pairs: int) -> DetectionTest:
    """The trend test: significant, linear phi trend; b_z curvature of the same sign; big enough.

    - the phi slope differs from zero: two-sided t-test, ``p < p_max`` (dof = pairs - 1);
    - the trend is linear: ``R^2 >= r2_min`` of the increments about the fitted line;
    - the b_z parabola bends the same way (sign of kappa1 from b_z equals that from phi);
    - the implied corner distortion ``|kappa1 r^3 f|`` is at least ``corner_min_px``.
    """
    failed = []
    if n_pairs < min_pairs:
        failed.append(f'{n_pairs} pairs < {min_pairs}')
    if phi_fit.std > 0 and np.isfinite(phi_fit.std):
        t = phi_fit.kappa1 / phi_fit.std
        p_value = float(2.0 * stats.t.sf(abs(t), max(phi_fit.dof, 1)))
    else:
        p_value = 1.0
    if not p_value < p_max:
        failed.append(f'p {p_value:.3g} >= {p_max:g}')
    if phi_fit.r2 < r2_min:
        failed.append(f'R2 {phi_fit.r2:.2f} < {r2_min:g}')
    bz_agrees = bool(np.sign(bz_fit.kappa1) == np.sign(phi_fit.kappa1))
    if not bz_agrees:
        failed.append('b_z curvature disagrees in sign')
    if abs(corner_px) < corner_min_px:
        failed.append(f'corner {abs(corner_px):.2f} px < {corner_min_px:g} px')
    return DetectionTest(not failed, p_value, phi_fit.r2, bz_agrees, corner_px, failed)


class Hysteresis:
    """Debounces the detection flag: it rises after ``on_count`` passes in a row, falls after
    ``off_count`` failures in a row, so one noisy keyframe does not flip it."""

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
