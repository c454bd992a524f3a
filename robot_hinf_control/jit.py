"""One place that decides how numerical kernels are compiled.

Kernels are written as plain scalar Python over numpy arrays so that they run
unchanged with ``NUMBA_DISABLE_JIT=1`` (for debugging and coverage) and compiled by
numba otherwise.  ``cache=True`` keeps the machine code in ``__pycache__`` so only the
first process on a machine pays the compilation.
"""
try:
    import numba as _numba
except ImportError:  # pragma: no cover - numba is pinned; this keeps the core importable
    _numba = None


def kernel(fn):
    """Compile ``fn`` in nopython mode with on-disk caching (identity without numba)."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, nogil=True, error_model='numpy')(fn)
