"""
A lens that changes in flight: a self-starting two-sided CUSUM on each new pair's kappa1.

Every pair gives kappa1 on its own through the phi trend (eq. 9: ``phi_j - phi_ref_j =
-2 b_j kappa1``, :func:`per_pair_kappa1`) with the standard deviation the window's fit states
for it (orientation plus attitude reference). A sliding window blends the pairs before and
after a knock; this test asks of each new pair whether the lens is still the one of the pairs
before it, and finds where it stopped being so.

Self-starting (Hawkins 1987): each pair is compared with the weighted mean of every pair before
it since the window began (the *reference* and the pairs of the current run; the pair then joins
it), so a level estimated from few pairs does not bias a whole run. Its deviation is scaled by
the scatter of the reference about its mean (the stated variances times the measured factor, not
below ``MIN_SCALE2``; a run's own pairs would inflate it and hide the step): a Student t with
the reference's pairs less one as degrees of freedom, mapped to a normal score ``z``. Under no
change these scores are close to independent standard normals although level and scale are
estimated, so the stated sigmas need only be proportional. Page's CUSUM of log-likelihood ratios
for a step of ``+-delta`` (the smallest step worth catching, ``change_min_corner_px`` at the
image corner; ``d = delta / sd`` in score units): per pair and side ``l = d (+-z - d / 2)``, at
most ``h / 2`` (one outlier cannot alarm alone), ``S = max(0, S + l)``; an alarm when ``S > h``.
By Lorden's bound a side's mean run length without change is at least ``exp(h)`` pairs, so ``h =
ln(2000 / false_alarms_per_1000)`` gives at most that many false alarms per 1000 keyframes, both
sides (:func:`threshold`); the tests and the benchmark measure the rate.

On an alarm, the pair holding the knock (its left image has the old lens, its right image the
new one) is the maximum-likelihood split of the alarming run (:func:`_holding_pair`); the
window restarts with the pairs after it, which become the new reference. Pairs whose two sides
are both back at zero are settled into the reference; the others wait, and everything is
recomputed every keyframe from the stored observations, so the refinement of
``kappa1_applied`` and a change of the phi reference leave the test consistent.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri, stdtr

from .records import PairObservation

MIN_REFERENCE_PAIRS = 5  # pairs settled before any pair is tested
REFERENCE_WINDOWS = 4  # the reference holds at most this many windows of pairs
ZMAX = 8.0             # normal scores are clipped here (the t tail beyond is numerical noise)
# the scale of the stated per-pair variances measured from the pairs themselves cannot fall
# below this: pairs that agree by chance must not make every later pair look like a change
MIN_SCALE2 = 0.01


@dataclass(frozen=True)
class LensChange:
    """
    An alarm of the change test.

    ``holding_from_newest`` is the pair holding the knock, counted in the sequence given to
    :meth:`ChangeDetector.update` from the newest (-1 is the newest); the pairs after it have the
    new lens. ``kappa1_*`` are per-pair means (paper convention); ``statistic`` is the CUSUM.
    """

    holding_from_newest: int
    kappa1_before: float
    kappa1_after: float
    statistic: float


def per_pair_kappa1(obs: PairObservation, reference_sigma_rad: float,
                    use_reference: bool) -> tuple[float, float]:
    """kappa1 of one pair from its phi and its standard deviation (as in fit_kappa1_phi)."""
    ref = (obs.pose_phi_rad or 0.0) if use_reference else 0.0
    two_b = 2.0 * obs.b
    value = obs.kappa1_applied - (obs.phi_rad - ref) / two_b
    return value, float(np.sqrt(obs.phi_std_rad**2 + reference_sigma_rad**2) / abs(two_b))


def threshold(false_alarms_per_1000: float) -> float:
    """CUSUM threshold ``h`` for at most this many false alarms per 1000 pairs, both sides."""
    return float(np.log(2000.0 / false_alarms_per_1000))


def expected_delay_pairs(step_kappa1: float, delta_kappa1: float, sigma_kappa1: float,
                         h: float) -> float:
    """Pairs until the alarm after a step of ``step_kappa1`` (Wald's approximation)."""
    drift = delta_kappa1 * (abs(step_kappa1) - delta_kappa1 / 2.0) / sigma_kappa1**2
    return h / drift if drift > 0 else float('inf')


def _holding_pair(run: list[tuple[float, float]], mu: float) -> int:
    """
    Which pair of ``run`` holds the knock.

    Its left image has the old lens and its right image the new one, so its value is neither's. The
    maximum-likelihood split for the level ``mu`` before it and one unknown level after it (a GLR
    change point with that pair left out); the last pair cannot be it (nothing would follow).
    """
    x, sigma = np.array(run).T
    w = 1.0 / sigma**2
    tail_sum = np.cumsum((w * (x - mu))[::-1])[::-1]  # from each pair to the end
    tail_w = np.cumsum(w[::-1])[::-1]
    return int(np.argmax(tail_sum[1:]**2 / tail_w[1:]))


def _normal_score(t: float, dof: int) -> float:
    """
    Return the normal quantile of a Student t value.

    A self-starting CUSUM standardises each pair by the scatter of those before it, so the t
    distribution of that ratio is mapped back to the normal the log-likelihood ratios assume
    (Hawkins 1987).
    """
    return float(np.clip(ndtri(stdtr(dof, t)), -ZMAX, ZMAX))  # t quantile -> normal score


class ChangeDetector:
    """Feed each keyframe's new pair with :meth:`update`; an alarm returns a LensChange."""

    def __init__(self, delta_kappa1: float, false_alarms_per_1000: float, window_pairs: int):
        self.delta = abs(delta_kappa1)
        self.h = threshold(false_alarms_per_1000)
        self._reference: deque[PairObservation] = deque(maxlen=REFERENCE_WINDOWS * window_pairs)
        self._unsettled: deque[PairObservation] = deque(maxlen=REFERENCE_WINDOWS * window_pairs)
        self.statistic = 0.0  # the larger side's CUSUM after the last update

    def reset(self, keep: list[PairObservation] | None = None) -> None:
        """Start again, the pairs ``keep`` (after a change: those after it) as the reference."""
        self._reference.clear()
        self._unsettled.clear()
        self._reference.extend(keep or [])
        self.statistic = 0.0

    def update(self, obs: PairObservation, reference_sigma_rad: float,
               use_reference: bool) -> LensChange | None:
        """Test the newest pair ``obs`` against the reference."""
        if len(self._unsettled) == self._unsettled.maxlen:
            self._reference.append(self._unsettled.popleft())
        self._unsettled.append(obs)
        if len(self._reference) < MIN_REFERENCE_PAIRS:
            self._reference.extend(self._unsettled)
            self._unsettled.clear()
            return None
        reference = np.array([per_pair_kappa1(o, reference_sigma_rad, use_reference)
                              for o in self._reference])
        values = [per_pair_kappa1(o, reference_sigma_rad, use_reference)
                  for o in self._unsettled]
        # the running weighted mean of every pair before the one tested; the scale of the
        # stated variances from the reference alone (a run's pairs would inflate it)
        w = 1.0 / reference[:, 1]**2
        sum_w = float(np.sum(w))
        mean = float(np.sum(w * reference[:, 0]) / sum_w)
        dof = len(reference) - 1
        scale2 = max(float(np.sum(w * (reference[:, 0] - mean)**2)) / dof, MIN_SCALE2)
        levels = []  # the level each pair was tested against
        s_pos = s_neg = 0.0
        start_pos = start_neg = settled = 0
        for i, (x, sigma) in enumerate(values):
            levels.append(mean)
            sd = np.sqrt((sigma**2 + 1.0 / sum_w) * scale2)
            z = _normal_score((x - mean) / sd, dof)
            d = self.delta / sd
            s_pos = max(0.0, s_pos + min(d * (z - d / 2.0), self.h / 2.0))
            s_neg = max(0.0, s_neg + min(d * (-z - d / 2.0), self.h / 2.0))
            start_pos = i + 1 if s_pos == 0.0 else start_pos
            start_neg = i + 1 if s_neg == 0.0 else start_neg
            settled = i + 1 if s_pos == 0.0 and s_neg == 0.0 else settled
            sum_w += 1.0 / sigma**2
            mean += (x - mean) / (sigma**2 * sum_w)
            self.statistic = max(s_pos, s_neg)
            if self.statistic > self.h:
                start = start_pos if s_pos > self.h else start_neg
                lo = max(start - 1, 0)  # the pair holding the knock may not have counted yet
                holding = lo + _holding_pair(values[lo:i + 1], levels[lo])
                if holding + 1 < len(values):  # a pair of the new lens to restart with
                    after = [x for x, _ in values[holding + 1:]]
                    return LensChange(holding_from_newest=holding - len(values),
                                      kappa1_before=levels[holding],
                                      kappa1_after=float(np.mean(after)),
                                      statistic=self.statistic)
        for _ in range(settled):
            self._reference.append(self._unsettled.popleft())
        return None
