"""One thread per process for BLAS and OpenCV, where processes share the cores."""


def use_one_thread() -> None:
    """
    Run this process's BLAS and OpenCV thread pools on one thread.

    Both are sized for the whole machine, and processes side by side then run more threads
    than there are cores: two replay workers with two threads each on two cores took 1.7
    times as long as the same two bags one after the other, and two window adjustments side
    by side (Seneca C, all tie points) 50 s each with two BLAS threads against 10 s with one
    (docs/benchmarks.md). Each parallel replay worker calls it, and so does the live node's
    refiner process, which leaves the node's per-keyframe path a core.
    """
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    threadpool_limits(1)
