"""Optional just-in-time compilation of the numerical kernels.

Every kernel in the project is written once, as plain Python on float64 NumPy arrays with
explicit scalar loops. That source is the reference definition. When numba is installed (the
``fast`` extra) and ``HELIFORM_JIT`` is not ``0``, :func:`kernel` compiles it with
``numba.njit(cache=True)``; otherwise the same function runs as ordinary Python. Tests run
both paths and compare them (``tests/test_jit_paths.py``).

``fastmath`` stays off, so the compiled code follows IEEE semantics of the Python code.

Compiled kernels are cached on disk. numba's own cache notices a change to a kernel's file
but not to the files of the kernels it calls (a caller compiled with an old callee would be
reused), so unless ``NUMBA_CACHE_DIR`` is set, the cache lives in a directory named by a hash
of every source file of the kernel packages: any edit starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

F = TypeVar("F", bound=Callable)

_REQUESTED = os.environ.get("HELIFORM_JIT", "1").strip().lower() not in ("0", "false", "no", "off")

_KERNEL_PACKAGES = ("heliform", "fcs", "sitl")


def _source_digest() -> str:
    """Hash of every ``.py`` file of the packages that define kernels."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha1()
    for package in _KERNEL_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> str:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "heliform" / f"numba-{_source_digest()}")


if _REQUESTED and "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = _cache_dir()

try:  # pragma: no cover - depends on the environment
    if not _REQUESTED:
        raise ImportError("disabled by HELIFORM_JIT=0")
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

#: True when kernels are compiled by numba.
ENABLED: bool = _numba is not None


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba when available; return it unchanged otherwise.

    Parameters
    ----------
    fn : callable
        A function that uses only scalar float arithmetic, ``math`` functions and
        indexing of float64 NumPy arrays (the subset numba's nopython mode accepts).

    Returns
    -------
    callable
        The compiled dispatcher, or ``fn`` itself.
    """
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True)(fn)  # type: ignore[return-value]


def inlined_kernel(fn: F) -> F:
    """:func:`kernel` for a small helper of other kernels, inlined into its compiled callers at numba's IR
    level (``inline="always"``) rather than compiled as a module of its own: numba's pipeline costs a
    fraction of a second per compiled function, which a tree of many small ones pays on a cold cache.
    Called from Python it is an ordinary kernel."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True, inline="always")(fn)  # type: ignore[return-value]


def backend() -> str:
    """Name of the kernel backend in use: ``"numba"`` or ``"python"``."""
    return "numba" if ENABLED else "python"
