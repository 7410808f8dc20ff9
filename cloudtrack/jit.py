"""The one way this project compiles a scalar kernel: numba's `njit`, cached on disk, with the
arithmetic of the plain Python it replaces (no fast-math, so no reassociation and no fused
multiply-add), and Python's own float power.

- `njit`: numba.njit(cache=True). The first process to import a kernel compiles it and writes
  the machine code beside its module (`__pycache__/*.nbi, *.nbc`); every later process loads it
  (the README gives both times). NUMBA_CACHE_DIR, when set, is used first; where the package
  tree is read-only numba keeps the cache in the user's cache folder (~/.cache/numba); where
  no folder is writable the kernels are compiled in memory at every start (`njit`).
- `pow`: libm's pow, which Python's `x ** y` of two floats calls. numba's own `x ** 2` and
  math.pow become x * x (LLVM simplifies pow(x, 2.0)), which differs from libm's pow in the
  last bit for about one square in a thousand; glibc exports pow also as `powf64` (its
  _Float64 name), which LLVM does not know, so the call stays a call.
- `fma`, `matmul3`: numpy's matmul of 3 x 3 matrices, bit for bit, inside a kernel.
- `f64`: an array as a kernel's signature takes it.
- `py_min`, `py_max`: Python's min / max of two floats; `hypot`: Python's math.hypot of two
  (CPython's own vector_norm, not libm's hypot, which differs in the last bit).

No I/O of its own (numba's cache aside), no clock.
"""

from __future__ import annotations

import ctypes.util
import math

import llvmlite.binding
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_LIBM = ctypes.util.find_library("m")
if _LIBM is not None:  # the process has libm already (CPython's math module); say where
    llvmlite.binding.load_library_permanently(_LIBM)


def njit(fn_or_signature=None):
    """`@njit`: the function compiled at its first call; `@njit("void(f8[:, ::1], ...)")`: at
    import, for that signature only (numba's eager compilation: a kernel a daemon calls in
    flight, so that loading it from the cache (or compiling it) never stalls a tick). Either
    cached on disk (module docstring); where no cache folder is writable (numba then refuses
    cache=True), compiled in memory."""
    if callable(fn_or_signature):
        return _compiled(fn_or_signature, ())
    return lambda fn: _compiled(fn, (fn_or_signature,))


def _compiled(fn, signatures: tuple):
    try:
        return numba.njit(*signatures, cache=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(*signatures)(fn)


def f64(x, dtype=np.float64) -> np.ndarray:
    """x as a kernel's signature takes it: C-contiguous, writeable (a read-only array is
    another type to numba), of dtype (float64 unless told)."""
    a = np.ascontiguousarray(x, dtype=dtype)
    return a if a.flags.writeable else a.copy()


pow = types.ExternalFunction("powf64", types.float64(types.float64, types.float64))  # noqa: A001
"""libm's pow(x, y) inside a kernel: Python's float x ** y, bit for bit (module docstring)."""


@njit("f8(f8, f8)")
def py_min(a, b):  # pragma: no cover (compiled)
    """Python's min(a, b): a unless b compares smaller (so NaN stays where Python left it)."""
    return b if b < a else a


@njit("f8(f8, f8)")
def py_max(a, b):  # pragma: no cover (compiled)
    """Python's max(a, b): a unless b compares larger."""
    return b if b > a else a


@intrinsic
def fma(typingctx, x, y, z):
    """x * y + z rounded once (LLVM's fma: the FMA instruction where the CPU has one, else
    libm's fma): the step of OpenBLAS's dgemm kernels, which numpy's matmul of 3 x 3 stacks
    calls, k = 0, 1, 2 in order (`matmul3`)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, [context.cast(builder, a, t, types.float64)
                                 for a, t in zip(args, signature.args)])

    return sig, codegen


_TWO_TO_MINUS_1024 = 2.0**-1024


@njit("f8(f8, f8)")
def hypot(x, y):  # pragma: no cover (compiled)
    """Python's math.hypot(x, y), bit for bit: CPython 3.11's vector_norm (Modules/mathmodule.c)
    for two coordinates. Scaled by a power of two to the largest's exponent (lossless),
    the squares and their sum are carried as double-length numbers (dl_mul: the product and its
    exact error, fma(x, x, -x * x); dl_fast_sum: Dekker's), the square root of their rounded
    sum then corrected by one Newton step on the residual csum - h^2 (tests/test_jit.py checks
    it against math.hypot)."""
    a, b = abs(x), abs(y)
    big = 0.0
    if a > big:
        big = a
    if b > big:
        big = b
    if math.isinf(big):
        return big
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if big == 0.0:
        return big
    if big < _TWO_TO_MINUS_1024:  # frexp's exponent < -1023: ldexp(1, -e) would overflow,
        csum, frac = 1.0, 0.0  # so CPython 3.11 divides by the largest, summing lossily
        for v in (a, b):
            v = v / big
            v = v * v
            s = csum + v
            frac += (csum - s) + v
            csum = s
        return big * math.sqrt(csum - 1.0 + frac)
    scale = math.ldexp(1.0, -math.frexp(big)[1])
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (a, b):
        v = v * scale
        hi = v * v
        lo = fma(v, v, -hi)
        s = csum + hi
        frac1 += lo
        frac2 += (csum - s) + hi
        csum = s
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi = -h * h
    lo = fma(-h, h, -hi)
    s = csum + hi
    frac1 += lo
    frac2 += (csum - s) + hi
    csum = s
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@njit("void(f8[:, :], f8[:, :], f8[:, :])")
def matmul3(a, b, out):  # pragma: no cover (compiled)
    """out = a @ b of two 3 x 3 arrays as numpy's matmul computes it with OpenBLAS on an FMA
    CPU: each entry fma(a2, b2, fma(a1, b1, a0 * b0)) (tests/test_jit.py checks it against
    numpy's on this machine)."""
    for r in range(3):
        for c in range(3):
            out[r, c] = fma(a[r, 2], b[2, c], fma(a[r, 1], b[1, c], a[r, 0] * b[0, c]))
