"""One BLAS and OpenCV thread for a process that shares the cores (a worker, the refiner)."""

import os
import subprocess
import sys

import pytest

from radist_ros.core.threads import BACKGROUND_NICENESS

CHECK = '''
import cv2
import numpy
from threadpoolctl import threadpool_info
from radist_ros.core.threads import use_one_thread
before = cv2.getNumThreads(), max(p['num_threads'] for p in threadpool_info())
use_one_thread()
after = cv2.getNumThreads(), max(p['num_threads'] for p in threadpool_info())
print(*before, *after)
'''


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='one core: the pools start at one')
def test_use_one_thread_leaves_blas_and_opencv_one_thread_each():
    """In a fresh process (the limits are the process's): wider before, one thread after."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')}
    out = subprocess.run([sys.executable, '-c', CHECK], check=True, capture_output=True,
                         text=True, env=env).stdout.split()
    cv_before, blas_before, cv_after, blas_after = map(int, out)
    assert blas_before > 1 and cv_before > 1  # the pools start at the machine's cores
    assert (cv_after, blas_after) == (1, 1)


def test_run_in_background_lowers_the_priority_and_keeps_one_thread():
    """The refiner's initializer: niceness up by ten, one thread each for BLAS and OpenCV."""
    check = CHECK.replace('use_one_thread', 'run_in_background').replace(
        'print(*before, *after)', 'import os\nprint(*after, os.nice(0))')
    before = os.nice(0)
    out = subprocess.run([sys.executable, '-c', check], check=True, capture_output=True,
                         text=True).stdout.split()
    assert list(map(int, out)) == [1, 1, min(before + BACKGROUND_NICENESS, 19)]
