"""The one way this project compiles a scalar kernel: numba's `njit`, cached on disk, with the
arithmetic of the plain Python it replaces (no fast-math, so no reassociation and no fused
multiply-add), and Python's own float power.

- `njit`: numba.njit(cache=True). The first process to import a kernel compiles it and writes
  the machine code beside its module (`__pycache__/*.nbi, *.nbc`); every later process loads it
  (the README gives both times). Where the package tree is read-only numba keeps the cache in
  the user's cache folder instead (NUMBA_CACHE_DIR, else ~/.cache/numba), where neither is
  writable it compiles in memory at every start.
- `pow`: libm's pow, which Python's `x ** y` of two floats calls. numba's own `x ** 2` and
  math.pow become x * x (LLVM simplifies pow(x, 2.0)), which differs from libm's pow in the
  last bit for about one square in a thousand; glibc exports pow also as `powf64` (its
  _Float64 name), which LLVM does not know, so the call stays a call.

Pure: no I/O, no clock.
"""

from __future__ import annotations

import ctypes.util

import llvmlite.binding
import numba
from numba import types

_LIBM = ctypes.util.find_library("m")
if _LIBM is not None:  # the process has libm already (CPython's math module); say where
    llvmlite.binding.load_library_permanently(_LIBM)

njit = numba.njit(cache=True)
"""A kernel compiled at its first call and cached on disk (module docstring)."""

pow = types.ExternalFunction("powf64", types.float64(types.float64, types.float64))  # noqa: A001
"""libm's pow(x, y) inside a kernel: Python's float x ** y, bit for bit (module docstring)."""
