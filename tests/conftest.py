"""Shared pytest configuration: markers live in pyproject.toml (``--strict-markers``).

BLAS and OpenCV run single-threaded, as the CLI does (`labdrone.executive.cli`): on 2 cores
OpenBLAS's threads turn the face pipeline's small solves from 0.1 ms into 100 ms under load, and
OpenCV's cost a simulated mission 40 % more CPU for a slower flight.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENCV_FOR_THREADS_NUM"):
    os.environ.setdefault(_var, "1")
