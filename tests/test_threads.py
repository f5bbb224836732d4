"""run.threads.single_threaded: BLAS and OpenCV on the calling thread, restored after."""

import cv2
import pytest
from threadpoolctl import threadpool_info

from drake_rodservo.run.threads import single_threaded


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_single_threaded_sets_one_thread_and_restores_the_settings_even_on_an_error():
    original = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        before = _blas_threads()
        with single_threaded():
            assert cv2.getNumThreads() == 1
            assert all(n == 1 for n in _blas_threads())
        assert cv2.getNumThreads() == 3 and _blas_threads() == before
        with pytest.raises(RuntimeError), single_threaded():
            raise RuntimeError("a failed run")
        assert cv2.getNumThreads() == 3 and _blas_threads() == before
    finally:
        cv2.setNumThreads(original)
