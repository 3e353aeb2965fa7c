"""Processes that share the cores: one BLAS and OpenCV thread each, the refiner in background."""

import os

# the live refiner's niceness: the kernel then gives the node's per-keyframe path (niceness 0)
# about nine tenths of a core the two contend for (CFS weights 1024 against 110)
BACKGROUND_NICENESS = 10


def use_one_thread() -> None:
    """
    Run this process's BLAS and OpenCV thread pools on one thread.

    Both are sized for the whole machine, and processes side by side then run more threads
    than there are cores: two replay workers with two threads each on two cores took 1.7
    times as long as the same two bags one after the other, and two window adjustments side
    by side (Seneca C, all tie points) 50 s each with two BLAS threads against 10 s with one
    (docs/benchmarks.md). Each parallel replay worker calls it.
    """
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    threadpool_limits(1)


def run_in_background() -> None:
    """
    Run this process on one thread at a background priority (niceness raised to 10).

    The live node's refiner process calls it: the window adjustment takes seconds, the
    per-keyframe estimate must keep up with the camera, and on a loaded companion computer the
    refiner at the same priority took half the core the node's worker needed, so that frames
    queued up and were dropped (test/ros/test_live.py). The refinement only comes later.
    """
    use_one_thread()
    os.nice(BACKGROUND_NICENESS)
