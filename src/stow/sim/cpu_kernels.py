"""The numeric kernels generation runs on, pinned so that one seed makes the same data on any x86-64 CPU.

OpenBLAS (inside NumPy and SciPy) picks its kernels for the CPU it runs on, and NumPy and OpenCV
run AVX-512 code where the CPU has it (NumPy's float64 sin, exp, log: numpy/numpy#23523). Their
results differ from the AVX2 kernels' in the last bits. The generator's small matrix products feed
OpenBLAS's bits into the physics, which amplifies them until objects settle elsewhere (forced onto
another OpenBLAS kernel, an AMD EPYC moves the objects of the first tabletop test sequence from
frame 6 on), the likely reason the same seed made another 15-frame tabletop test set on an Intel
Xeon than on an AMD EPYC (docs/results.md).
The libraries read their choice from the environment when they load, so `generate` makes its
sequences in worker processes whose environment names the AVX2 kernels (`reference_environment`),
unless this process already runs them.
"""

from __future__ import annotations

import contextlib
import os

import cv2
import threadpoolctl

try:
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
except ImportError:  # NumPy 1
    from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__

REFERENCE_OPENBLAS = "Haswell"  # OpenBLAS's AVX2 + FMA kernels: its choice on AMD Zen 1-3 and Intel Haswell to Comet Lake
NUMPY_AVX512 = tuple(t for t in __cpu_dispatch__ if "AVX512" in t or t == "X86_V4")  # NumPy's names for its AVX-512 code


def _opencv_avx512(in_use: bool) -> list[str]:
    """OpenCV's AVX-512 code paths (all of them, or those in use), from its feature line: '*NAME' is
    dispatched, '*NAME?' dispatched but unavailable or disabled."""
    dispatched = [f for f in cv2.getCPUFeaturesLine().split() if f.startswith("*") and "AVX512" in f]
    return [f.strip("*?") for f in dispatched if not (in_use and f.endswith("?"))]


def reference_environment() -> dict[str, str] | None:
    """Environment variables that make a new process compute with the reference kernels, or None
    where this CPU cannot run them (no AVX2 and FMA: not x86-64, or older than 2013)."""
    if not (__cpu_features__.get("AVX2") and __cpu_features__.get("FMA3")):
        return None
    env = {"OPENBLAS_CORETYPE": REFERENCE_OPENBLAS}
    if __cpu_features__.get("AVX512F"):  # elsewhere, naming the AVX-512 code paths only makes OpenCV complain
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(NUMPY_AVX512)
        env["OPENCV_CPU_DISABLE"] = ",".join(_opencv_avx512(in_use=False))
    return env


def runs_reference_kernels() -> bool:
    """Whether this process already computes with the reference kernels: every loaded OpenBLAS
    runs its Haswell kernels, and neither NumPy nor OpenCV any AVX-512 code."""
    openblas = [lib for lib in threadpoolctl.threadpool_info() if lib["internal_api"] == "openblas"]
    return (reference_environment() is not None
            and all(lib.get("architecture") == REFERENCE_OPENBLAS for lib in openblas)
            and not any(__cpu_features__.get(t) for t in NUMPY_AVX512) and not _opencv_avx512(in_use=True))


@contextlib.contextmanager
def environment(variables: dict[str, str]):
    """Set `variables` in os.environ for the block (processes started in it inherit them), then restore."""
    before = {k: os.environ.get(k) for k in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
