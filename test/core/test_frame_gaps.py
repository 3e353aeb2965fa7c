"""Frames lost before the node, counted from the gaps in the stamps of those that arrived."""

import numpy as np
import pytest

from radist_ros.core.frame_gaps import FrameGaps

PERIOD_NS = 1_000_000_000  # a 1 Hz camera


def feed(stamps_ns) -> FrameGaps:
    gaps = FrameGaps()
    for stamp in stamps_ns:
        gaps.add(int(stamp))
    return gaps


def test_a_complete_stream_loses_nothing_and_measures_its_rate():
    rng = np.random.default_rng(1)
    stamps = np.arange(40) * PERIOD_NS + rng.normal(0, 0.02 * PERIOD_NS, 40)  # 2 % jitter
    gaps = feed(stamps)
    assert gaps.lost == 0 and gaps.steady
    assert gaps.period_s == pytest.approx(1.0, rel=0.05)


@pytest.mark.parametrize('missing', [[1], [2, 3], [1, 2, 5, 7, 8, 9], [20, 21, 22, 30]])
def test_missing_frames_are_counted_exactly(missing):
    """Losses early (before the period is known) and late count alike; half lost still works."""
    kept = [i for i in range(40) if i not in missing]
    gaps = feed(np.array(kept) * PERIOD_NS)
    assert gaps.lost == len(missing)


def test_half_of_a_short_strip_lost_is_counted():
    """The live failure this exists for: 6 of 12 frames arrive."""
    gaps = feed(np.array([0, 1, 3, 4, 7, 11]) * PERIOD_NS)
    assert gaps.lost == 6


def test_stamps_that_do_not_advance_are_left_alone():
    gaps = feed(np.array([0, 1, 2, 2, 1, 3, 4, 5]) * PERIOD_NS)
    assert gaps.lost == 0


def test_an_irregular_trigger_is_not_steady():
    rng = np.random.default_rng(2)
    gaps = feed(np.cumsum(rng.uniform(0.6, 2.4, 30)) * PERIOD_NS)
    assert not gaps.steady
