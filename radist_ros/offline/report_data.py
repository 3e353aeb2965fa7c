"""
What the flight report draws: plain data, assembled by :mod:`radist_ros.offline.analysis`.

Kept apart from the analysis (which brings in the core and scipy) so that the processes drawing
the plots (:mod:`radist_ros.offline.plots`) import only numpy to receive it.
"""

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class StripTrend:
    """
    One strip's continuous orientation before and after correction.

    One strip's continuous orientation (rows bx, by, bz, phi, omega, kappa per image,
    against its first image, as :func:`radist_ros.core.chaining.chain`) before and after the
    points are corrected with the estimate.
    """

    strip_id: int
    before: np.ndarray
    after: np.ndarray


@dataclass(frozen=True)
class Profile:
    """A radial profile curve: correction ``r_ideal - r_dist`` (px) at distorted radii (px)."""

    label: str
    radii_px: np.ndarray
    correction_px: np.ndarray
    std_px: np.ndarray | None = None
    style: str = '-'


@dataclass(frozen=True)
class ResidualProfile:
    """
    The tie points' coplanarity residual against the image radius, before and after.

    The tie points' coplanarity residual (their vertical parallax, px) against the image
    radius, before correction (the points as imaged) and after correction with the estimate,
    each pair re-oriented: RMS per band of radius (px, the larger of the point's two radii as
    imaged, bands from the centre to the corner). Gross errors are left out as the relative
    orientation leaves them out (beyond 5 robust sigmas, at least 3 px).
    """

    radii_px: np.ndarray  # band centres
    before_px: np.ndarray
    after_px: np.ndarray
    points: np.ndarray  # tie points per band (before)


@dataclass
class ReportData:
    """Everything the flight report draws (times in s from the first message)."""

    title: str
    summary: dict
    estimate_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    estimate_kappa1: np.ndarray = field(default_factory=lambda: np.zeros(0))
    estimate_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    estimate_detected: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    lens_change_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kappa1_to_corner_px: float = float('nan')
    truth_kappa1: float | None = None
    trends: list[StripTrend] = field(default_factory=list)
    profiles: list[Profile] = field(default_factory=list)
    frames_east_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames_north_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames_status: list[str] = field(default_factory=list)
    frames_name: list[str] = field(default_factory=list)  # photo file names, '' for video
    residuals: ResidualProfile | None = None
