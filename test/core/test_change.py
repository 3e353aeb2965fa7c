"""
The lens-change test of the stream (CUSUM).

Per-pair kappa1 against the closed form, the CUSUM's false-alarm bound and its delay on seeded
streams, and a change found in a rendered flight.
"""

import numpy as np
import pytest

from radist_ros.core.change import (
    ChangeDetector,
    expected_delay_pairs,
    per_pair_kappa1,
    threshold,
)
from radist_ros.core.estimation import fit_kappa1_phi
from radist_ros.core.records import PairObservation

B = 0.26                       # image-scale baseline of a pair at 85 % frame overlap
SIGMA_REF_RAD = np.radians(np.sqrt(2) * 0.1)
SIGMA_KAPPA1 = SIGMA_REF_RAD / (2 * B)  # per-pair sigma of kappa1 (phi_std 0)
DELTA = 0.007                  # about 3 px at the corner of the default camera


def pair(kappa1, rng=None, kappa1_applied=0.0):
    """Make a pair whose phi carries ``kappa1`` (eq. 9) plus reference noise of SIGMA_REF_RAD."""
    noise = rng.normal(0.0, SIGMA_REF_RAD) if rng is not None else 0.0
    return PairObservation(strip_id=1, b=B, phi_rad=-2 * B * (kappa1 - kappa1_applied) + noise,
                           phi_std_rad=0.0, bz=0.0, bz_std=1e-4, omega_rad=0.0, kappa_rad=0.0,
                           kappa1_applied=kappa1_applied, pose_phi_rad=0.0)


def test_a_pair_gives_the_kappa1_of_the_phi_fit():
    obs = pair(0.03, kappa1_applied=0.01)
    value, sigma = per_pair_kappa1(obs, SIGMA_REF_RAD, use_reference=True)
    fit = fit_kappa1_phi([obs], SIGMA_REF_RAD, use_reference=True)
    assert value == pytest.approx(0.03, abs=1e-15) and value == pytest.approx(fit.kappa1)
    assert sigma == pytest.approx(fit.std) and sigma == pytest.approx(SIGMA_KAPPA1)


def test_the_threshold_is_the_lorden_bound():
    assert threshold(0.5) == pytest.approx(np.log(4000.0))
    # a step of 2 delta is found after h / (delta * 1.5 delta / sigma^2) pairs
    h = threshold(0.5)
    assert expected_delay_pairs(2 * DELTA, DELTA, SIGMA_KAPPA1, h) == pytest.approx(
        h * SIGMA_KAPPA1**2 / (1.5 * DELTA**2))
    assert expected_delay_pairs(DELTA / 2, DELTA, SIGMA_KAPPA1, h) == float('inf')


def run(stream, detector):
    """Feed a stream; restart as the pipeline does after each alarm; (index, change) pairs."""
    alarms, window = [], []
    for i, obs in enumerate(stream):
        window.append(obs)
        change = detector.update(obs, SIGMA_REF_RAD, use_reference=True)
        if change is not None:
            alarms.append((i, change))
            window = window[len(window) + change.holding_from_newest + 1:]
            detector.reset(window)
    return alarms


def test_false_alarms_stay_under_the_stated_rate():
    """
    10 000 pairs of an unchanged lens.

    At most 0.5 alarms per 1000 (16 000 pairs over four seeds measured 0.15 per 1000).
    """
    rng = np.random.default_rng(11)
    detector = ChangeDetector(DELTA, 0.5, window_pairs=16)
    alarms = run([pair(0.03, rng) for _ in range(10000)], detector)
    assert len(alarms) / 10.0 <= 0.5, alarms[:3]


@pytest.mark.parametrize('step_corner_factor', [-2.0, 1.5, 2.0, 4.0])
def test_a_step_is_found_where_it_happened_and_soon(step_corner_factor):
    """
    Steps of 1.5-4 delta up or down, 50 seeds.

    12 pairs of the old lens, the pair holding the knock (a third of the step, as on rendered
    strips), then the new lens. Found in 90 % (within 30 pairs), never before it, after Wald's
    delay plus three pairs at most (median; the holding pair, and the self-starting level absorbs
    part of the step), and located: the holding pair named exactly in 35 % of the flights, within
    one pair in 70 %, no pair of the old lens kept in 75 %. (100 seeds measured: found 95-100 %,
    42-76 % exact, 79-99 % within one, 80-87 % without an old pair; the benchmark on rendered
    flights is docs/benchmarks.md.)
    """
    step = step_corner_factor * DELTA
    bound = expected_delay_pairs(step, DELTA, SIGMA_KAPPA1, threshold(0.5)) + 3
    delays, offsets = [], []
    for seed in range(50):
        rng = np.random.default_rng(seed)
        before = [pair(0.03, rng) for _ in range(12)]
        holding = [pair(0.03 + step / 3, rng)]
        after = [pair(0.03 + step, rng) for _ in range(30)]
        alarms = run(before + holding + after, ChangeDetector(DELTA, 0.5, window_pairs=16))
        if not alarms:
            continue
        index, change = alarms[0]
        assert index >= 12, f'seed {seed}: alarm before the change'
        offsets.append(index + change.holding_from_newest + 1 - 12)
        delays.append(index - 12)  # pairs of the new lens seen when the alarm came
        assert change.kappa1_before == pytest.approx(0.03, abs=3 * SIGMA_KAPPA1 / np.sqrt(6))
    offsets = np.array(offsets)
    assert len(delays) >= 45 and np.median(delays) <= bound, delays
    assert np.mean(offsets == 0) >= 0.35 and np.mean(np.abs(offsets) <= 1) >= 0.7, offsets
    assert np.mean(offsets >= 0) >= 0.75, offsets


def test_reset_forgets_the_reference():
    rng = np.random.default_rng(3)
    detector = ChangeDetector(DELTA, 0.5, window_pairs=16)
    run([pair(0.03, rng) for _ in range(10)], detector)
    detector.reset()
    # a new lens after a reset is the reference, not a change
    assert run([pair(0.05, rng) for _ in range(10)], detector) == []
