"""One place that decides how numerical kernels are compiled.

Kernels are written as plain scalar Python over numpy arrays so that they run
unchanged with ``NUMBA_DISABLE_JIT=1`` (for debugging and coverage) and compiled by
numba otherwise, with the machine code cached on disk so only the first process on a
machine pays the compilation.

Why a cache folder keyed by a hash of the package's sources: numba's cache only
checks the timestamp of the file that defines a kernel, not of the kernels it calls in
other modules, so after an edit of ``laws.py`` the cached loop of ``simulate.py`` would
silently keep the old law. Keying the whole cache by the sources of every module that
defines kernels makes any edit of one of them start a fresh cache (edits elsewhere, e.g. in
the nodes, keep it). ``NUMBA_CACHE_DIR`` set by the user wins. An empty cache is announced
on stderr when this module is imported (:data:`COLD_NOTICE`): a node's first start then
compiles for about a minute before it is ready, and must not look hung.
"""

from __future__ import annotations

import hashlib
import os
from typing import Any, Callable, TypeVar

_PKG = os.path.dirname(os.path.abspath(__file__))


def _source_hash() -> str:
    h = hashlib.sha256()
    for folder, dirs, files in sorted(os.walk(_PKG)):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__')
        for name in sorted(files):
            if name.endswith('.py'):
                with open(os.path.join(folder, name), 'rb') as f:
                    src = f.read()
                if b'@kernel' in src or name == 'jit.py':
                    h.update(name.encode() + b'\0' + src)
    return h.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'robot_hinf_control', 'numba-' + _source_hash())


if 'NUMBA_CACHE_DIR' not in os.environ:
    os.environ['NUMBA_CACHE_DIR'] = _cache_dir()

try:
    import numba as _numba
    from numba.core import config as _config

    _config.CACHE_DIR = os.environ['NUMBA_CACHE_DIR']  # type: ignore[attr-defined]  # in case numba was imported before us
except ImportError as _exc:  # pragma: no cover - numba is pinned; this keeps the core importable
    # say so: every kernel then runs as plain Python, about 15x slower (a stray module named
    # like one of numba's imports on sys.path did this silently once)
    import sys as _sys

    print(
        f'robot_hinf_control: numba unavailable ({_exc}): kernels run as plain Python, much slower',
        file=_sys.stderr,
    )
    _numba = None  # type: ignore[assignment]


def cache_is_cold(folder: str | None = None) -> bool:
    """True while the kernel cache (``NUMBA_CACHE_DIR``) holds no compiled kernel: the first
    process of this source version compiles them all (about a minute on a busy 2-core
    machine), a later one loads them (about a second)."""
    folder = folder or os.environ['NUMBA_CACHE_DIR']
    for _root, _dirs, files in os.walk(folder):
        if any(f.endswith('.nbi') for f in files):
            return False
    return True


COLD_NOTICE = (
    'robot_hinf_control: the numba kernel cache {dir} is empty: compiling the '
    'kernels now (about a minute on a busy 2-core machine, once per source '
    'version; `python -m robot_hinf_control.warmup` or scripts/bootstrap.sh does '
    'it ahead)'
)

if _numba is not None and cache_is_cold():
    # a cold start must not look like a hung node: say what the minute is spent on
    import sys as _sys

    print(COLD_NOTICE.format(dir=os.environ['NUMBA_CACHE_DIR']), file=_sys.stderr, flush=True)


_F = TypeVar('_F', bound=Callable[..., Any])


def kernel(fn: _F) -> _F:
    """Compile ``fn`` in nopython mode with on-disk caching (identity without numba)."""
    if _numba is None:
        return fn
    # the compiled dispatcher is called like fn: to a type checker it is fn
    return _numba.njit(cache=True, nogil=True, error_model='numpy')(fn)  # type: ignore[return-value]
