"""The numeric kernels generation runs on, pinned so that CPUs of different kinds make the same data.

OpenBLAS (inside NumPy, SciPy and OpenCV) picks its kernels for the CPU it runs on, and NumPy and
OpenCV run AVX-512 code where the CPU has it (e.g. NumPy's float64 exp and log: numpy/numpy#23523).
Their results differ from the AVX2 kernels' in the last bits. The generator's small matrix
products feed OpenBLAS's bits into the physics, which amplifies them until objects settle
elsewhere: forced onto another OpenBLAS kernel, an AMD EPYC changes the first tabletop test
sequence from frame 6 on, and by frame 9 its objects stand elsewhere. That is the likely reason,
not confirmed on such a machine, why an Intel Xeon made another 15-frame tabletop test set from
the same seed (docs/results.md). The libraries read their choice from the environment when they
load, so `generate` makes its sequences in worker processes whose environment names the AVX2
kernels (`reference_environment`).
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

REFERENCE_OPENBLAS = "Haswell"  # OpenBLAS's AVX2 + FMA kernels; NumPy's OpenBLAS picks them itself on AMD Zen 1-3
NUMPY_AVX512 = tuple(t for t in __cpu_dispatch__ if "AVX512" in t or t == "X86_V4")  # NumPy's names for its AVX-512


def opencv_avx512(features_line: str, in_use: bool) -> list[str]:
    """OpenCV's AVX-512 code paths (all of them, or those in use) from its `cv2.getCPUFeaturesLine()`,
    where '*NAME' is dispatched and '*NAME?' dispatched but unavailable or disabled."""
    dispatched = [f for f in features_line.split() if f.startswith("*") and "AVX512" in f]
    return [f.strip("*?") for f in dispatched if not (in_use and f.endswith("?"))]


def reference_environment() -> dict[str, str] | None:
    """Environment variables that make a new process compute with the reference kernels, or None
    where this CPU cannot run them (no AVX2 and FMA: not x86-64, or older than 2013)."""
    if not (__cpu_features__.get("AVX2") and __cpu_features__.get("FMA3")):
        return None
    env = {"OPENBLAS_CORETYPE": REFERENCE_OPENBLAS}
    if __cpu_features__.get("AVX512F"):  # elsewhere, naming the AVX-512 code paths only makes OpenCV complain
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(NUMPY_AVX512)
        env["OPENCV_CPU_DISABLE"] = ",".join(opencv_avx512(cv2.getCPUFeaturesLine(), in_use=False))
    return env


def loaded_blas() -> list[dict]:
    """threadpoolctl's record of each BLAS library this process has loaded."""
    return [lib for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]


def runs_reference_kernels() -> bool:
    """Whether this process computes with the reference kernels: every loaded BLAS is an OpenBLAS
    on its Haswell kernels, and neither NumPy nor OpenCV runs AVX-512 code. False, for instance,
    for a NumPy built on MKL, which picks its own kernels whatever OPENBLAS_CORETYPE says."""
    blas = loaded_blas()
    return (reference_environment() is not None and bool(blas)
            and all(lib["internal_api"] == "openblas" and lib.get("architecture") == REFERENCE_OPENBLAS for lib in blas)
            and not any(__cpu_features__.get(t) for t in NUMPY_AVX512)
            and not opencv_avx512(cv2.getCPUFeaturesLine(), in_use=True))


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
