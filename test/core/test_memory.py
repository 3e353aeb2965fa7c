"""Memory stays flat over a long flight: thousands of frames through one Pipeline."""

import os

import cv2
import numpy as np
import pytest

from radist_ros.core.conventions import camera_matrix, quaternion_xyzw_from_matrix
from radist_ros.core.params import make_params
from radist_ros.core.pipeline import Pipeline
from radist_ros.core.records import Camera

W, H, F, ALT, SHIFT_PX = 160, 120, 150.0, 80.0, 24
NADIR_Q = quaternion_xyzw_from_matrix(np.diag([1.0, -1.0, -1.0]))


def rss_mb() -> float:
    """Resident set size of this process, MB (no tracing overhead, unlike tracemalloc)."""
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') / 1e6


def long_texture(frames: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    width = W + SHIFT_PX * frames
    tex = np.zeros((H, width), np.float32)
    for cell in (16, 4):
        grid = rng.random((H // cell + 2, width // cell + 2)).astype(np.float32)
        tex += cv2.resize(grid, (width, H), interpolation=cv2.INTER_CUBIC) * 120
    return np.clip(tex, 0, 255).astype(np.uint8)


@pytest.mark.slow
def test_memory_does_not_grow_with_flight_length():
    """
    RSS sampled every 100 frames after a warm-up.

    Its slope over 1200 frames must stay far below what keeping the pairs would cost (one pair's
    points are ~16 kB, ~16 MB per 1000 keyframes). The bound is the earlier 3000-frame test's, 8 MB
    over 2500 frames.
    """
    frames, warm_up = 1200, 200
    tex = long_texture(frames)
    gsd = ALT / F
    pipe = Pipeline(make_params({'feature_scale': 1.0, 'window_pairs': 8}),
                    Camera(W, H, camera_matrix(F, F, (W - 1) / 2, (H - 1) / 2)))
    period_ns = 1_000_000_000
    samples = []
    for i in range(frames):
        stamp = (i + 1) * period_ns
        east = i * SHIFT_PX * gsd
        pipe.add_pose(stamp - 10_000_000, [east - 0.13, 0.0, ALT], NADIR_Q)
        pipe.add_pose(stamp + 10_000_000, [east + 0.13, 0.0, ALT], NADIR_Q)
        pipe.add_image(stamp, np.ascontiguousarray(tex[:, i * SHIFT_PX:i * SHIFT_PX + W]))
        if i >= warm_up and i % 100 == 0:
            samples.append((i, rss_mb()))
    assert pipe.keyframes > frames // 3  # the frames were really processed as keyframes
    assert len(pipe.window) == 8
    frame, mb = np.array(samples).T
    slope_mb_per_1000 = 1000 * np.polyfit(frame, mb, 1)[0]
    assert slope_mb_per_1000 < 8.0 / 2.5, f'memory grows {slope_mb_per_1000:.2f} MB / 1000 frames'
