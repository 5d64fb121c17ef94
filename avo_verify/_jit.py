"""The one numba configuration every compiled kernel of the toolkit uses.

``cache=True`` keeps compiled code on disk between runs; ``nogil`` lets threads (Dask
workers) run kernels side by side; ``error_model="numpy"`` makes a division by zero give
inf/NaN like numpy instead of raising, which also removes a branch from every division.
``fastmath`` stays off: kernels rely on inf and NaN, and results must not depend on how the
compiler reassociates sums.
"""

from __future__ import annotations

from numba import njit

__all__ = ["inlined_kernel", "kernel"]

kernel = njit(cache=True, nogil=True, error_model="numpy")

inlined_kernel = njit(cache=True, nogil=True, error_model="numpy", inline="always")
"""For a large function called once per episode from a batch loop: numba inlines it into
the caller at the IR level, where LLVM would not (halves the per-episode cost of AVO)."""
