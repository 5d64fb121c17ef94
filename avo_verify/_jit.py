"""The one numba configuration every compiled kernel of the toolkit uses.

``cache=True`` keeps compiled code on disk between runs; ``nogil`` lets threads (Dask
workers) run kernels side by side; ``error_model="numpy"`` makes a division by zero give
inf/NaN like numpy instead of raising, which also removes a branch from every division.
``fastmath`` stays off: kernels rely on inf and NaN, and results must not depend on how the
compiler reassociates sums.

numba keys a cached kernel by its own source file only: a kernel that inlines functions of
another module (the fused episode loop inlines the decision, the Kalman step, the
measurement and the rover step) is not recompiled when only that other module changes. An
installed package is replaced whole; in an editable checkout, after editing a kernel, remove
the stale caches (``find avo_verify comparators -name '*.nbi' -delete``).
"""

from __future__ import annotations

from numba import njit

__all__ = ["inlined_kernel", "inlined_refcount_free_kernel", "kernel", "refcount_free_kernel"]

kernel = njit(cache=True, nogil=True, error_model="numpy")

inlined_kernel = njit(cache=True, nogil=True, error_model="numpy", inline="always")
"""For a large function called once per episode from a batch loop: numba inlines it into
the caller at the IR level, where LLVM would not (halves the per-episode cost of AVO)."""

# numba's stubs omit its private ``_nrt`` option
refcount_free_kernel = njit(cache=True, nogil=True, error_model="numpy", _nrt=False)  # type: ignore[call-overload]
"""For a per-episode function called from a batch loop that takes arrays and allocates none:
compiled without numba's reference counting (its ``_nrt=False`` option; allocating inside is
then a compile error). Numba increfs every array a function binds and decrefs it where it
dies; in a large, branchy body (AVO's decision) its pruning pass leaves about ten atomic
refcount updates per episode, most of what an AVO decision cost
(``avo-verify bench``, ``avo_decision_us_per_episode``), and it does not prune across a call
either. Without refcounts the arrays are borrowed from the caller, which owns them for the
whole call."""

inlined_refcount_free_kernel = njit(  # type: ignore[call-overload]  # _nrt: see above
    cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always"
)
""":data:`inlined_kernel` for the loop of a :data:`refcount_free_kernel`: inlined into a
caller that has no refcounts either, the per-episode call costs nothing; inlined into an
ordinary kernel it gets the refcounts back."""
