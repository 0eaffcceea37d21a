"""Remeshing kernels: interpolation, moments, smoothness, and re-derivation from their defining conditions.

The identities that define the kernels (moments to 1e-11, the coefficients re-derived to 1e-9, smoothness
probed 1e-9 from the knots) are checked in float64 (``x64``); the values the solver uses are checked in
float32 (``test_float32_values_within_horner_bound``).
"""

import functools
import math

import jax
import numpy as np
import pytest
from conftest import EPS32
from hypothesis import given
from hypothesis import strategies as st

import jvortex as jv

NAMES = ["linear", "m4p", "lambda42", "lambda64"]
# name -> (smoothness r, moment order, half support)
SPEC = {"linear": (0, 1, 1), "m4p": (1, 2, 2), "lambda42": (2, 4, 3), "lambda64": (4, 6, 4)}


@functools.lru_cache(maxsize=None)
def _jitted(kernel):
    return jax.jit(kernel.__call__)


def moment(kernel, x, m):
    """sum_j (x - j)^m W(x - j) over all j the kernel can reach."""
    hs = kernel.half_support
    x = np.asarray(x, float)[..., None]
    j = np.floor(x) + np.arange(-hs - 1, hs + 2)
    d = x - j
    return np.sum(d**m * np.asarray(_jitted(kernel)(d)), axis=-1)


def poly_derivative(coeffs, t, n):
    """n-th derivative at t of sum_c coeffs[c] t^c."""
    total = 0.0
    for c, a in enumerate(coeffs):
        if c >= n:
            total += a * math.factorial(c) / math.factorial(c - n) * t ** (c - n)
    return total


@pytest.mark.parametrize("name", NAMES)
def test_metadata(name):
    k = jv.get_kernel(name)
    r, order, hs = SPEC[name]
    assert k.name == name
    assert k.order == order
    assert k.half_support == hs
    assert k.support == 2 * hs
    assert len(k.pieces) == hs
    assert all(len(p) == 2 * r + 2 for p in k.pieces)


@pytest.mark.x64
@pytest.mark.parametrize("name", NAMES)
def test_moments_preserved_at_random_points(name):
    k = jv.get_kernel(name)
    x = np.random.default_rng(0).uniform(-3, 3, size=200)
    for m in range(k.order + 1):
        np.testing.assert_allclose(moment(k, x, m), 1.0 if m == 0 else 0.0, atol=1e-11, err_msg=f"moment {m}")


@pytest.mark.x64
@pytest.mark.parametrize("name", NAMES)
@given(x=st.floats(-5, 5, allow_nan=False))
def test_moments_hypothesis(name, x):
    k = jv.get_kernel(name)
    for m in range(k.order + 1):
        assert abs(moment(k, x, m) - (1.0 if m == 0 else 0.0)) < 1e-11


@pytest.mark.parametrize("name", NAMES)
def test_next_moment_not_preserved(name):
    k = jv.get_kernel(name)
    x = np.linspace(0.01, 0.99, 99)
    assert np.max(np.abs(moment(k, x, k.order + 1))) > 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_interpolating(name):
    k = jv.get_kernel(name)
    j = np.arange(-6, 7).astype(float)
    w = np.asarray(k(j))
    np.testing.assert_array_equal(w, (j == 0).astype(float))


@pytest.mark.parametrize("name", NAMES)
def test_even_and_compact(name):
    k = jv.get_kernel(name)
    hs = k.half_support
    x = np.random.default_rng(1).uniform(0, hs + 3, 500)
    np.testing.assert_allclose(np.asarray(k(x)), np.asarray(k(-x)), atol=0, rtol=0)
    outside = np.concatenate([np.linspace(hs, hs + 5, 101), [hs, hs + 1e-12]])
    assert np.all(np.asarray(k(outside)) == 0)
    assert np.all(np.asarray(k(-outside)) == 0)
    inside = np.linspace(0, hs - 1e-3, 50)
    inside = inside[np.abs(inside - np.round(inside)) > 1e-6]
    assert np.all(np.asarray(k(inside)) != 0)


@pytest.mark.parametrize("name", NAMES)
def test_smoothness_at_knots(name):
    """C^r at every knot (incl. vanishing at the support end) and evenness at 0, from ``pieces``."""
    k = jv.get_kernel(name)
    r, _, hs = SPEC[name]
    pieces = k.pieces
    for n in range(r + 1):
        for i in range(hs - 1):
            left = poly_derivative(pieces[i], 1.0, n)
            right = poly_derivative(pieces[i + 1], 0.0, n)
            assert abs(left - right) < 1e-9 * max(1.0, abs(left)), (n, i, left, right)
        end = poly_derivative(pieces[hs - 1], 1.0, n)
        assert abs(end) < 1e-9, (n, end)
        if n % 2 == 1:
            assert abs(poly_derivative(pieces[0], 0.0, n)) < 1e-12, n


@pytest.mark.x64
@pytest.mark.parametrize("name", ["m4p", "lambda42", "lambda64"])
def test_smoothness_by_autodiff(name):
    """The r-th derivative of W (by jax.grad) does not jump across the knots."""
    k = jv.get_kernel(name)
    r, _, hs = SPEC[name]
    f = k.__call__
    for _ in range(r):
        f = jax.grad(f)
    f = jax.jit(f)
    eps = 1e-9
    for knot in range(-hs, hs + 1):
        lo, hi = float(f(float(knot) - eps)), float(f(float(knot) + eps))
        assert abs(lo - hi) < 1e-5 * max(1.0, abs(lo)), (knot, lo, hi)


def derive_kernel(r, order, hs):
    """Solve the defining linear conditions for the pieces (local coordinate t = |x| - k)."""
    deg = 2 * r + 1
    nc = deg + 1
    n_unknowns = hs * nc
    rows, rhs = [], []

    def dvec(piece, t, n):
        row = np.zeros(n_unknowns)
        for c in range(n, nc):
            row[piece * nc + c] = math.factorial(c) / math.factorial(c - n) * t ** (c - n)
        return row

    # evenness: odd derivatives at 0 vanish up to r
    for n in range(1, r + 1, 2):
        rows.append(dvec(0, 0.0, n))
        rhs.append(0.0)
    # C^r at interior knots and vanishing C^r at the support end
    for n in range(r + 1):
        for i in range(hs - 1):
            rows.append(dvec(i, 1.0, n) - dvec(i + 1, 0.0, n))
            rhs.append(0.0)
        rows.append(dvec(hs - 1, 1.0, n))
        rhs.append(0.0)
    # interpolation
    rows.append(dvec(0, 0.0, 0))
    rhs.append(1.0)
    for i in range(1, hs):
        rows.append(dvec(i, 0.0, 0))
        rhs.append(0.0)
    # moments 0..order as identities in x in (0, 1): enough sample points to pin every polynomial
    xs = 0.5 - 0.5 * np.cos(np.pi * (np.arange(3 * (deg + order + 2)) + 0.5) / (3 * (deg + order + 2)))
    for m in range(order + 1):
        for x in xs:
            row = np.zeros(n_unknowns)
            for j in range(-hs + 1, hs + 1):
                d = x - j
                a = abs(d)
                piece = int(np.floor(a))
                t = a - piece
                for c in range(nc):
                    row[piece * nc + c] += d**m * t**c
            rows.append(row)
            rhs.append(1.0 if m == 0 else 0.0)
    A, b = np.array(rows), np.array(rhs)
    assert np.linalg.matrix_rank(A) == n_unknowns, "conditions do not determine the kernel uniquely"
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    assert np.max(np.abs(A @ sol - b)) < 1e-8, "conditions are inconsistent"
    return sol.reshape(hs, nc)


@pytest.mark.x64
@pytest.mark.parametrize("name", ["m4p", "lambda42", "lambda64"])
def test_rederive_coefficients(name):
    r, order, hs = SPEC[name]
    pieces = derive_kernel(r, order, hs)
    k = jv.get_kernel(name)
    np.testing.assert_allclose(np.array(k.pieces), pieces, rtol=1e-9, atol=1e-9 * np.max(np.abs(pieces)))
    x = np.linspace(-hs - 0.5, hs + 0.5, 2001)
    a = np.abs(x)
    ref = np.zeros_like(x)
    for i in range(hs):
        sel = (a >= i) & (a < i + 1)
        ref[sel] = np.polynomial.polynomial.polyval(a[sel] - i, pieces[i])
    np.testing.assert_allclose(np.asarray(k(x)), ref, atol=1e-9)


def test_linear_is_hat():
    k = jv.get_kernel("linear")
    x = np.linspace(-2, 2, 81).astype(np.float32).astype(float)  # the float32 points the kernel sees
    # float32: 1 - |x| rounded once (half an ulp of 1)
    np.testing.assert_allclose(np.asarray(k(x)), np.maximum(0, 1 - np.abs(x)), atol=EPS32)


@pytest.mark.parametrize("name", NAMES)
def test_float32_values_within_horner_bound(name):
    """W(x) evaluated in float32 against the pieces evaluated in float64 at the same (float32) points.

    Horner's scheme of degree n in the local coordinate t = |x| - k (exact in float32) in [0, 1) errs by at most
    2 n u sum_c |a_c| (u = EPS32 / 2, Higham 2002, eq. 5.3): 5e-7 for M4', 3e-4 for lambda64, whose pieces have
    large alternating coefficients (measured: 1e-7 and 5e-6).
    """
    k = jv.get_kernel(name)
    hs = k.half_support
    x = np.random.default_rng(2).uniform(-hs - 0.5, hs + 0.5, 4000).astype(np.float32)
    got = np.asarray(k(x))
    assert got.dtype == np.float32
    a = np.abs(x.astype(float))
    ref = np.zeros_like(a)
    for i, p in enumerate(k.pieces):
        sel = (a >= i) & (a < i + 1)
        ref[sel] = np.polynomial.polynomial.polyval(a[sel] - i, p)
    n = len(k.pieces[0]) - 1
    bound = 2 * n * (EPS32 / 2) * max(sum(abs(c) for c in p) for p in k.pieces)
    np.testing.assert_allclose(got, ref, rtol=0, atol=bound)


def test_aliases_and_passthrough():
    assert jv.get_kernel("M4'") is jv.get_kernel("m4p")
    assert jv.get_kernel("m6p") is jv.get_kernel("lambda42")
    k = jv.get_kernel("lambda64")
    assert jv.get_kernel(k) is k


def test_unknown_kernel():
    with pytest.raises(ValueError, match="no_such_kernel"):
        jv.get_kernel("no_such_kernel")
