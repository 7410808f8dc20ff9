"""cloudtrack.jit: a compiled kernel does the arithmetic of the Python and numpy it replaced, bit
for bit (the offline reference runs rely on it), and a second process loads it from the disk
cache instead of compiling it again."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import math

from cloudtrack.jit import hypot, matmul3, njit, pow

ROOT = Path(__file__).resolve().parents[1]


@njit
def _squares(x, out):  # pragma: no cover (compiled)
    for i in range(len(x)):
        out[i] = pow(x[i], 2.0)


@njit
def _products(x, out):  # pragma: no cover (compiled)
    for i in range(len(x)):
        out[i] = x[i] * x[i]


def test_pow_in_a_kernel_is_pythons_float_power_bit_for_bit():
    # Given 200 000 seeded floats of every magnitude a position or speed has
    rng = np.random.default_rng(3)
    x = rng.uniform(-300.0, 300.0, 200_000) * rng.choice([1e-3, 1.0, 1e3], 200_000)
    # When they are squared in a kernel with jit.pow, in Python with **, and in a kernel as x * x
    got, product = np.empty_like(x), np.empty_like(x)
    _squares(x, got)
    _products(x, product)
    python = np.array([v ** 2 for v in x.tolist()])
    # Then pow gives Python's every bit, which x * x does not (libm's pow rounds a few of them
    # the other way: the reason jit.pow exists)
    assert np.array_equal(got.view(np.int64), python.view(np.int64))
    assert np.count_nonzero(product != python) > 0


def test_matmul3_is_numpys_matmul_of_3x3_bit_for_bit():
    # Given 2 000 seeded pairs of 3 x 3 matrices, some of them rotations as the model has them
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(2000, 3, 3)), rng.normal(size=(2000, 3, 3))
    a[:1000] = np.linalg.qr(a[:1000])[0]
    # When each product is taken by matmul3 and by numpy's matmul of the stack
    got = np.empty_like(a)
    for i in range(len(a)):
        matmul3(a[i], b[i], got[i])
    # Then every entry is the same double (numpy's OpenBLAS rounds each k-step once, as fma)
    assert np.array_equal(got.view(np.int64), (a @ b).view(np.int64))


def test_hypot_in_a_kernel_is_pythons_math_hypot_bit_for_bit():
    # Given 200 000 seeded pairs of every magnitude an acceleration has, one of each pair up to
    # 1e8 times the other, and some subnormal pairs, zeros, infinities and NaNs
    rng = np.random.default_rng(6)
    x = rng.normal(0.0, 1.0, 200_000) * rng.choice([1e-3, 1.0, 30.0, 1e3], 200_000)
    y = x * rng.normal(0.0, 1.0, 200_000) * rng.choice([1e-8, 1e-2, 1.0, 1e2], 200_000)
    x[:2000] *= 1e-308
    y[:2000] *= 1e-308
    edge = [(0.0, 0.0), (-0.0, 3.0), (math.inf, math.nan), (math.nan, 1.0), (-math.inf, 2.0),
            (5e-324, 5e-324), (1e308, 1e308)]
    pairs = list(zip(x.tolist(), y.tolist())) + edge
    # When each is taken by jit.hypot and by math.hypot
    got = np.array([hypot(a, b) for a, b in pairs])
    python = np.array([math.hypot(a, b) for a, b in pairs])
    # Then every result is the same double, which libm's hypot (numpy's) does not give: it
    # rounds a few of them the other way (the reason jit.hypot exists)
    assert np.array_equal(got.view(np.int64), python.view(np.int64))
    assert np.count_nonzero(np.hypot(x, y) != python[:len(x)]) > 0


def test_a_second_process_loads_the_kernels_from_the_cache():
    # Given a process that has imported the safety filter's, the vehicle model's, Eq. (40)'s
    # and Eq. (34)'s kernels
    # (compiled at import for their signatures: cloudtrack.jit.njit)
    code = ("from companion.control import allocation, avoidance\n"
            "from companion.control.safety import one\n"
            "from sitl import vehicle_model as vm\n"
            "fs = (one._screen, one._held, one._path, one._chord_min, one._limits, vm._step,\n"
            "      vm._clip_one, vm._expm_one, vm._reorthonormalise_one, avoidance._repulsion,\n"
            "      avoidance._eq40, allocation._body_rates)\n"
            "print(sum(sum(f.stats.cache_hits.values()) for f in fs),\n"
            "      sum(sum(f.stats.cache_misses.values()) for f in fs))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = lambda: subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,  # noqa: E731
                                 capture_output=True, text=True, timeout=300, check=True)
    run()
    # When a second process imports them
    hits, misses = map(int, run().stdout.split()[-2:])
    # Then every one comes from the disk cache, none from the compiler
    assert (hits, misses) == (12, 0)
