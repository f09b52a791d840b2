"""numpy's and SciPy's BLAS on one thread, process-wide: what the inference core wants.

Why: OpenBLAS threads a product as small as the fit's normal equations (J^T J of a 160 x 61
Jacobian) and its 61 x 61 solves. With both cores free that buys nothing; with the other core
busy (onnxruntime's pool of the same request, a second request, any other process) its
threads wait on each other. On the 67 dev hands with one other core kept busy
(`python -m bench fit-speed --busy 1`, `bench/results/fit_speed_busy.md`) the fit took
p50 14.5 ms on one BLAS thread against 32.9 on the default two; on the idle machine the two
are level (13.2 / 13.5 ms, `fit_speed.md`). The core's heavy work runs in onnxruntime and
OpenCV, which keep their own threads, so numpy's BLAS has nothing to gain from more than one.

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
