"""
Frames that never arrived, told from gaps in the stamps of those that did.

A node's own queue knows what it dropped; frames lost on the way (a best-effort transport, a
driver that skips) leave only a gap in the stamps. As diagnostic_updater's frequency status does,
the camera's period is measured from the stream itself: the lower quartile of the last steps
between stamps (robust to the long steps the losses make, as long as fewer than three frames in
four are lost). A step of ``n`` periods (rounded) holds ``n - 1`` lost frames. This assumes a
steady frame rate; a camera triggered by distance or by hand makes irregular steps and the count
then means little (``steady`` says whether the recent steps agree with the period).
"""

from collections import deque

import numpy as np

HISTORY = 32          # steps kept to measure the period
MIN_STEPS = 3         # steps needed before any gap is counted
STEADY_SPREAD = 0.25  # a steady step is within this part of a period of a whole number of them


class FrameGaps:
    """Feed every received frame's stamp to :meth:`add`; read ``lost``, ``period_s``."""

    def __init__(self, history: int = HISTORY):
        self._steps_ns: deque[int] = deque(maxlen=history)
        self._last_ns: int | None = None
        self._lost_before = 0  # counted from steps that have left the history

    @property
    def period_s(self) -> float | None:
        """Return the camera's frame period measured from the stamps (s), or None while too few."""
        if len(self._steps_ns) < MIN_STEPS:
            return None
        return float(np.percentile(self._steps_ns, 25)) / 1e9

    @property
    def steady(self) -> bool:
        """Tell whether most recent steps are one period (within STEADY_SPREAD) or a multiple."""
        period = self.period_s
        if period is None:
            return False
        ratio = np.asarray(self._steps_ns) / 1e9 / period
        return bool(np.mean(np.abs(ratio - np.round(ratio)) < STEADY_SPREAD) > 0.75)

    @property
    def lost(self) -> int:
        """
        Frames lost so far.

        Steps still in the history are counted with the current period (so early losses are
        recounted as the period firms up), older ones as they were counted.
        """
        return self._lost_before + self._count(self._steps_ns)

    def _count(self, steps_ns) -> int:
        period = self.period_s
        if period is None:
            return 0
        return int(sum(max(int(round(s / 1e9 / period)) - 1, 0) for s in steps_ns))

    def add(self, stamp_ns: int) -> None:
        """
        Count one received frame.

        Stamps that do not advance are left to the pipeline's ``out_of_order`` test.
        """
        last = self._last_ns
        if last is not None and stamp_ns <= last:
            return
        self._last_ns = stamp_ns
        if last is None:
            return
        if len(self._steps_ns) == self._steps_ns.maxlen:  # the oldest step leaves the history
            self._lost_before += self._count([self._steps_ns[0]])
        self._steps_ns.append(stamp_ns - last)
