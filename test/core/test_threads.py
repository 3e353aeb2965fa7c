"""One BLAS and OpenCV thread for a process that shares the cores (a worker, the refiner)."""

import os
import subprocess
import sys

import pytest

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
