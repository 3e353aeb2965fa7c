"""Plain result records the pipeline emits; the ROS and bag adapters translate these.

Stamps are int nanoseconds. kappa1 values are in the paper's convention (correction model,
normalized coordinates, positive = barrel); ``k1_opencv`` is the fitted OpenCV/plumb_bob k1.
"""

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Rejection:
    """A frame the pipeline did not use, and why (a short reason key, see README)."""

    stamp_ns: int
    reason: str


@dataclass(frozen=True)
class PairRecord:
    """One oriented keyframe pair and the strip's continuous orientation up to its right image.

    ``b*`` are normalized (base / height of the strip's first pair), angles in radians;
    ``cum_*`` are the right camera's values relative to the strip's first image.
    """

    stamp_left_ns: int
    stamp_right_ns: int
    strip_id: int
    index_in_strip: int
    bx: float
    by: float
    bz: float
    phi_rad: float
    omega_rad: float
    kappa_rad: float
    inliers: int
    residual_rms_px: float
    kappa_c: float
    cum_bx: float
    cum_bz: float
    cum_phi_rad: float

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Estimate:
    """kappa1 over the current window, with its uncertainty, the method and the verdict."""

    stamp_ns: int
    kappa1: float
    kappa1_std: float
    kappa1_phi: float
    kappa1_phi_std: float
    kappa1_bz: float
    kappa1_bz_std: float
    k1_opencv: float
    corner_distortion_px: float
    corner_distortion_std_px: float
    method: str
    attitude_reason: str
    pairs_in_window: int
    frames_in_window: int
    phi_slope: float
    p_value: float
    trend_r2: float
    bz_agrees: bool
    test_passed: bool
    test_failed: tuple[str, ...]
    detected: bool
    prior_kappa1: float
    total_kappa1: float

    def as_dict(self) -> dict:
        d = asdict(self)
        d['test_failed'] = list(self.test_failed)
        return d
