"""
Continuous relative orientation: chain the pairs of a strip against its first image.

Camera n+1 of a strip follows from camera n and pair n: ``R_(n+1) = R_n R_pair`` and
``C_(n+1) = C_n + s_n R_n B_pair``. The scale ``s_n`` is carried from pair to pair through tie
points seen in three consecutive keyframes: their depth below the shared middle camera must be the
same in both models. The strip's unit is the median depth of its first pair, so ``(b_x)_n`` is
the cumulative image-scale baseline ``B_n`` of Duan eq. (11).
"""

from dataclasses import dataclass

import numpy as np

from .conventions import phi_omega_kappa_from_rotation, rotation_from_phi_omega_kappa
from .records import PairData

MIN_TIE_POINTS = 5


def scale_transfer(previous: PairData, current: PairData) -> float | None:
    """
    Scale of ``current``'s model relative to ``previous``'s, or None without tie points.

    The right image of ``previous`` is the left image of ``current``; tie points are keypoints
    of that shared image matched in both pairs.
    """
    common, i_prev, i_cur = np.intersect1d(previous.idx_right, current.idx_left,
                                           return_indices=True)
    if len(common) < MIN_TIE_POINTS:
        return None
    depth_prev = previous.depth_right[i_prev]
    depth_cur = current.depth_left[i_cur]
    good = (depth_prev > 0) & (depth_cur > 0) & np.isfinite(depth_prev) & np.isfinite(depth_cur)
    if good.sum() < MIN_TIE_POINTS:
        return None
    return float(np.median(depth_prev[good] / depth_cur[good]))


@dataclass
class StripState:
    """The chained pose of the newest camera of a strip, in the strip's first camera frame."""

    rotation: np.ndarray
    centre: np.ndarray
    pairs: int = 0

    @classmethod
    def start(cls) -> 'StripState':
        return cls(np.eye(3), np.zeros(3))

    def advance(self, pair: PairData) -> None:
        """Append one oriented pair (its ``scale`` already transferred)."""
        ro = pair.ro
        base = pair.scale * np.array([ro.bx, ro.by, ro.bz])
        self.centre = self.centre + self.rotation @ base
        self.rotation = self.rotation @ rotation_from_phi_omega_kappa(
            ro.phi_rad, ro.omega_rad, ro.kappa_rad)
        self.pairs += 1

    @property
    def angles(self) -> tuple[float, float, float]:
        """(phi)_n, (omega)_n, (kappa)_n of the newest camera, radians."""
        return phi_omega_kappa_from_rotation(self.rotation)


def chain(pairs: list[PairData]) -> np.ndarray:
    """
    Continuous orientation table of one strip: rows (bx, by, bz, phi, omega, kappa) per image.

    The first row is the first image (all zero), as in Duan Table I.
    """
    state = StripState.start()
    rows = [np.zeros(6)]
    for pair in pairs:
        state.advance(pair)
        rows.append(np.concatenate([state.centre, state.angles]))
    return np.array(rows)
