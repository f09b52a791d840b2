"""numpy's and SciPy's BLAS on one thread, process-wide: what the inference core wants.

Why: OpenBLAS threads a product as small as the fit's normal equations (J^T J of a 160 x 61
Jacobian) and its 61 x 61 solves. With both cores free that buys nothing; with the other core
busy (onnxruntime's pool of the same request, a second request, any other process) its
threads wait on each other, and the fit took several times longer on two BLAS threads than
on one (`python -m bench fit-speed`, `bench/results/fit_speed.md`). The core's heavy work
runs in onnxruntime and OpenCV, which keep their own threads, so numpy's BLAS has nothing
to gain from more than one.

The setting is process-wide: OpenBLAS (pthreads) has one, and threadpoolctl lets only the
thread that first sets it change it again, so a per-call limit around each fit (which runs
on the service's worker threads) would be ignored. `handtex.runtime.pipeline.Pipeline` calls
`limit_blas_threads` once when it is built; a caller that wants numpy's BLAS threads back
for its own work sets them with threadpoolctl after.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

BLAS_THREADS = 1


def limit_blas_threads(threads: int = BLAS_THREADS) -> None:
    """Limit every BLAS library loaded in the process (numpy's, SciPy's) to `threads`."""
    threadpool_limits(limits=threads, user_api="blas")
