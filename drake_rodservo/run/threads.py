"""The numerics of a run on the calling thread: BLAS and OpenCV without their pools."""

from __future__ import annotations

from contextlib import contextmanager

import cv2
from threadpoolctl import threadpool_limits


@contextmanager
def single_threaded():
    """BLAS and OpenCV run on the calling thread meanwhile (their settings restored
    after). A frame's matrices and images are small, and the pools' idle threads compete
    with the renderer's for the cores: OpenBLAS threads spinning on the second core
    slowed the CPU renderer from 13 to 20 ms a frame, and OpenCV's pool, which yields in
    a loop between calls, made the perception 20 % slower (2026-12-20: the median of 12
    passes over 21 frames of the default run, 3.2 against 4.0 ms, the same centerlines)."""
    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        cv2.setNumThreads(previous)
