"""Particle <-> grid remeshing and interpolation, stencil and scatter forms.

Agreement checks (against direct sums, between the two forms, transposes, exactness for polynomials) run in
float32 with the tolerance ``TOL32``; the invariants (total and moments to 1e-12) and the derivative checks
against finite differences run in float64 (``x64``).
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32

import jvortex as jv
from jvortex.core.remesh import stencil_overflow

KERNELS = ["linear", "m4p", "lambda42", "lambda64"]
METHODS = ["stencil", "scatter"]
PERIODIC = jv.Grid((16, 16), (0.0, 0.0), (2 * math.pi, 2 * math.pi), "periodic")
UNBOUNDED = jv.Grid((24, 24), (-1.0, -1.0), (1.0, 1.0), "unbounded")
# float32 tolerance of a kernel-weighted sum, relative to the field's largest value: the particle positions (up to
# ~20 cells from the origin) are rounded to float32, which moves each weight by ~20 ulp of its slope, and up to 64
# terms add their rounding; lambda64's float32 weights are themselves off by up to ~40 ulp (test_kernels). 128 ulp
# bounds all of it (measured: at most ~40 ulp, lambda64); an error of the method is 1e-3 or more.
TOL32 = 128 * EPS32


@functools.lru_cache(maxsize=None)
def remesher(grid, kernel, method, max_shift=2):
    """(remesh, interpolate), jitted for the stencil form; the scatter form runs eagerly because
    compiling its unrolled taps (64 for lambda64 in 2-D) costs far more than running them here."""
    rm = jv.make_remesher(grid, kernel, method, max_shift)
    if method == "stencil":
        return jax.jit(rm.remesh), jax.jit(rm.interpolate)
    return rm.remesh, rm.interpolate


def random_disp(grid, rng, amplitude=1.4, bulk=(0.0, 0.0)):
    """Displacement in physical units: a bulk part plus uniform excursions of at most ``amplitude`` cells."""
    s = rng.uniform(-amplitude, amplitude, (grid.ndim,) + grid.shape)
    s -= s.mean(axis=tuple(range(1, s.ndim)), keepdims=True)  # the rounded mean is exactly the bulk shift
    s += np.reshape(bulk, (-1,) + (1,) * grid.ndim)
    return jnp.asarray(s * grid.h)


def brute_weights(grid, kernel, disp):
    """Per axis, the (particles x nodes) weight matrix W((x_p - x_j)/h), with periodic images."""
    k = jv.get_kernel(kernel)
    idx = np.indices(grid.shape).reshape(grid.ndim, -1)
    pos = idx + np.asarray(disp).reshape(grid.ndim, -1) / grid.h
    mats = []
    for a, n in enumerate(grid.shape):
        delta = pos[a][:, None] - np.arange(n)[None, :]
        if grid.periodic[a]:
            delta = np.mod(delta + n / 2, n) - n / 2
        mats.append(np.asarray(k(delta)))
    return mats


def brute_remesh(grid, kernel, q, disp):
    w0, w1 = brute_weights(grid, kernel, disp)
    return np.einsum("p,pi,pj->ij", np.asarray(q).ravel(), w0, w1)


def brute_interp(grid, kernel, f, disp):
    w0, w1 = brute_weights(grid, kernel, disp)
    return np.einsum("ij,pi,pj->p", np.asarray(f), w0, w1).reshape(grid.shape)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("method", METHODS)
def test_matches_direct_sum_periodic(kernel, method, rng):
    q = jnp.asarray(rng.standard_normal(PERIODIC.shape))
    disp = random_disp(PERIODIC, rng, bulk=(3.0, -2.0))
    rem, interp = remesher(PERIODIC, kernel, method)
    atol = TOL32 * float(jnp.max(jnp.abs(q)))
    np.testing.assert_allclose(rem(q, disp), brute_remesh(PERIODIC, kernel, q, disp), atol=atol)
    np.testing.assert_allclose(interp(q, disp), brute_interp(PERIODIC, kernel, q, disp), atol=atol)


@pytest.mark.parametrize("kernel", ["m4p", "lambda64"])
@pytest.mark.parametrize("method", METHODS)
def test_matches_direct_sum_unbounded(kernel, method, rng):
    """Free space: what leaves the box is dropped; no bulk shift."""
    q = jnp.asarray(rng.standard_normal(UNBOUNDED.shape))
    disp = random_disp(UNBOUNDED, rng)
    rem, interp = remesher(UNBOUNDED, kernel, method)
    atol = TOL32 * float(jnp.max(jnp.abs(q)))
    np.testing.assert_allclose(rem(q, disp), brute_remesh(UNBOUNDED, kernel, q, disp), atol=atol)
    np.testing.assert_allclose(interp(q, disp), brute_interp(UNBOUNDED, kernel, q, disp), atol=atol)


@pytest.mark.parametrize("method", METHODS)
def test_matches_direct_sum_unbounded_bulk_shift(method, rng):
    """Free space with a common displacement of several cells (e.g. a free stream): a field that
    fills the box is carried in by the bulk shift, exactly as the direct sum says."""
    q = jnp.asarray(rng.standard_normal(UNBOUNDED.shape))
    disp = random_disp(UNBOUNDED, rng, amplitude=0.4, bulk=(3.0, -2.0))
    rem, interp = remesher(UNBOUNDED, "m4p", method)
    atol = TOL32 * float(jnp.max(jnp.abs(q)))
    np.testing.assert_allclose(rem(q, disp), brute_remesh(UNBOUNDED, "m4p", q, disp), atol=atol)
    np.testing.assert_allclose(interp(q, disp), brute_interp(UNBOUNDED, "m4p", q, disp), atol=atol)


@pytest.mark.x64
@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("method", METHODS)
def test_conserves_total(kernel, method, rng):
    q = jnp.asarray(rng.standard_normal(PERIODIC.shape)) + 0.3
    disp = random_disp(PERIODIC, rng, bulk=(3.0, -2.0))
    rem, _ = remesher(PERIODIC, kernel, method)
    out = rem(q, disp)
    assert abs(float(jnp.sum(out)) - float(jnp.sum(q))) < 1e-12 * float(jnp.sum(jnp.abs(q)))


@pytest.mark.x64
@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("method", METHODS)
def test_conserves_moments_compact_field(kernel, method, rng):
    """Moments x^a y^b with a, b <= order are preserved (tensor-product kernel); free space, compact field."""
    g = UNBOUNDED
    order = jv.get_kernel(kernel).order
    q = np.zeros(g.shape)
    q[8:16, 8:16] = rng.standard_normal((8, 8))
    disp = random_disp(g, rng, amplitude=0.9)
    rem, _ = remesher(g, kernel, method)
    out = np.asarray(rem(jnp.asarray(q), disp))
    i, j = (np.indices(g.shape) - 12.0) / 12.0
    pi, pj = (i + np.asarray(disp[0]) / g.h / 12.0), (j + np.asarray(disp[1]) / g.h / 12.0)
    for a in range(order + 1):
        for b in range(order + 1):
            before = np.sum(q * pi**a * pj**b)
            after = np.sum(out * i**a * j**b)
            assert abs(after - before) < 1e-12 * np.sum(np.abs(q)), (a, b, before, after)
    # and the next moment is not preserved in general
    a = order + 1
    assert abs(np.sum(out * i**a) - np.sum(q * pi**a)) > 1e-13 * np.sum(np.abs(q))


@pytest.mark.parametrize("kernel", ["m4p", "lambda42"])
def test_stencil_equals_scatter(kernel, rng):
    """Both forms agree for excursions within max_shift, with leading component axes."""
    q = jnp.asarray(rng.standard_normal((2,) + PERIODIC.shape))
    disp = random_disp(PERIODIC, rng, amplitude=1.9, bulk=(1.0, 0.0))
    rs, is_ = remesher(PERIODIC, kernel, "stencil")
    rc, ic = remesher(PERIODIC, kernel, "scatter")
    atol = TOL32 * float(jnp.max(jnp.abs(q)))
    np.testing.assert_allclose(rs(q, disp), rc(q, disp), atol=atol)
    np.testing.assert_allclose(is_(q, disp), ic(q, disp), atol=atol)
    out = rs(q, disp)
    assert out.shape == q.shape
    np.testing.assert_allclose(out[1], rs(q[1], disp), atol=1e-14)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("grid", [PERIODIC, UNBOUNDED], ids=["periodic", "unbounded"])
def test_interpolate_is_transpose_of_remesh(grid, kernel, method, rng):
    q = jnp.asarray(rng.standard_normal(grid.shape))
    f = jnp.asarray(rng.standard_normal(grid.shape))
    bulk = (3.0, -2.0) if grid.all_periodic else (0.0, 0.0)
    disp = random_disp(grid, rng, bulk=bulk)
    rem, interp = remesher(grid, kernel, method)
    lhs = float(jnp.vdot(rem(q, disp), f))
    rhs = float(jnp.vdot(q, interp(f, disp)))
    assert abs(lhs - rhs) < TOL32 * float(jnp.sum(jnp.abs(q)) * jnp.max(jnp.abs(f)))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("method", METHODS)
def test_interpolation_exact_for_polynomials(kernel, method, rng):
    g = UNBOUNDED
    order = jv.get_kernel(kernel).order
    c = rng.standard_normal((order + 1, order + 1))
    x, y = (m / 0.8 for m in g.mesh())
    f = np.polynomial.polynomial.polyval2d(x, y, c)
    disp = random_disp(g, rng, amplitude=1.4)
    _, interp = remesher(g, kernel, method)
    out = np.asarray(interp(jnp.asarray(f), disp))
    xp, yp = x + np.asarray(disp[0]) / 0.8, y + np.asarray(disp[1]) / 0.8
    exact = np.polynomial.polynomial.polyval2d(xp, yp, c)
    m = jv.get_kernel(kernel).half_support + 2
    inner = (slice(m, -m), slice(m, -m))
    np.testing.assert_allclose(out[inner], exact[inner], atol=TOL32 * np.max(np.abs(f)))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("grid", [PERIODIC, UNBOUNDED], ids=["periodic", "unbounded"])
def test_zero_displacement_is_identity(grid, kernel, method, rng):
    q = jnp.asarray(rng.standard_normal(grid.shape))
    zero = jnp.zeros((2,) + grid.shape)
    rem, interp = remesher(grid, kernel, method)
    np.testing.assert_allclose(rem(q, zero), q, atol=1e-15)
    np.testing.assert_allclose(interp(q, zero), q, atol=1e-15)


@pytest.mark.parametrize("kernel", ["m4p", "lambda64"])
def test_large_uniform_displacement(kernel, rng):
    """7.3 and -4.6 cells: the stencil form handles it through the bulk shift; both forms equal
    the exact result for a uniform translation, a kernel-weighted sum of rolled copies."""
    g = PERIODIC
    s = (7.3, -4.6)
    q = jnp.asarray(rng.standard_normal(g.shape))
    disp = jnp.asarray(np.reshape(s, (2, 1, 1)) * np.ones((2,) + g.shape) * g.h)
    k = jv.get_kernel(kernel)
    offsets = np.arange(-15, 16)
    w0, w1 = np.asarray(k(s[0] - offsets)), np.asarray(k(s[1] - offsets))
    ref = np.zeros(g.shape)
    for o0, a in zip(offsets, w0):
        for o1, b in zip(offsets, w1):
            if a * b:
                ref += a * b * np.roll(np.asarray(q), (o0, o1), axis=(0, 1))
    assert not bool(stencil_overflow(g, disp, 2))
    for method in METHODS:
        rem, _ = remesher(g, kernel, method)
        np.testing.assert_allclose(rem(q, disp), ref, atol=TOL32 * float(jnp.max(jnp.abs(q))), err_msg=method)


def check_gradient(kernel, method, max_shift, rng):
    g = PERIODIC
    rm = jv.make_remesher(g, kernel, method, max_shift)
    wts = jnp.asarray(rng.standard_normal(g.shape))

    def loss(q, disp):
        r = rm.remesh(q, disp)
        return jnp.sum(wts * r**2) + jnp.sum(jnp.sin(rm.interpolate(r, disp)))

    q = jnp.asarray(rng.standard_normal(g.shape))
    disp = random_disp(g, rng, amplitude=max_shift - 0.2, bulk=(1.0, 0.0))
    dq = jnp.asarray(rng.standard_normal(g.shape))
    dd = jnp.asarray(rng.standard_normal((2,) + g.shape)) * g.h
    jit = method == "stencil"  # see remesher()
    f = jax.jit(loss) if jit else loss
    grad = jax.grad(loss, argnums=(0, 1))
    gq, gd = (jax.jit(grad) if jit else grad)(q, disp)
    eps = 1e-6
    fd_q = (f(q + eps * dq, disp) - f(q - eps * dq, disp)) / (2 * eps)
    fd_d = (f(q, disp + eps * dd) - f(q, disp - eps * dd)) / (2 * eps)
    np.testing.assert_allclose(float(jnp.vdot(gq, dq)), float(fd_q), rtol=1e-6)
    np.testing.assert_allclose(float(jnp.vdot(gd, dd)), float(fd_d), rtol=1e-6)


@pytest.mark.x64
@pytest.mark.parametrize("method,max_shift", [("stencil", 1), ("scatter", 2)])
def test_gradient_matches_finite_differences(method, max_shift, rng):
    """d/d(strengths) and d/d(positions) of a scalar of remesh and interpolate, m4p."""
    check_gradient("m4p", method, max_shift, rng)


@pytest.mark.slow
@pytest.mark.x64
@pytest.mark.parametrize("kernel", ["linear", "lambda42", "lambda64"])
@pytest.mark.parametrize("method", METHODS)
def test_gradient_matches_finite_differences_all_kernels(kernel, method, rng):
    check_gradient(kernel, method, 2, rng)


@pytest.mark.x64
def test_3d_periodic_conservation_and_agreement(rng):
    g = jv.Grid((8, 8, 8), 0.0, 1.0, "periodic")
    q = jnp.asarray(rng.standard_normal(g.shape))
    disp = random_disp(g, rng, amplitude=1.5, bulk=(1.0, 0.0, -1.0))
    a = jv.make_remesher(g, "m4p", "stencil", 2)
    b = jv.make_remesher(g, "m4p", "scatter")
    ra, rb = jax.jit(a.remesh)(q, disp), b.remesh(q, disp)
    np.testing.assert_allclose(ra, rb, atol=1e-12)
    assert abs(float(jnp.sum(ra) - jnp.sum(q))) < 1e-12 * float(jnp.sum(jnp.abs(q)))


@pytest.mark.x64
@pytest.mark.parametrize("method", METHODS)
def test_float32_stays_float32(method, rng):
    """With x64 on, float32 strengths and displacements stay float32 (in float32 mode this would be vacuous)."""
    q = jnp.asarray(rng.standard_normal(PERIODIC.shape), jnp.float32)
    disp = random_disp(PERIODIC, rng).astype(jnp.float32)
    rem, interp = remesher(PERIODIC, "m4p", method)
    out = rem(q, disp)
    assert out.dtype == jnp.float32
    assert interp(q, disp).dtype == jnp.float32
    assert abs(float(jnp.sum(out)) - float(jnp.sum(q))) < 1e-4


@pytest.mark.parametrize(
    "shape,kernel,method,max_shift",
    [((8, 8), "lambda64", "stencil", 2), ((6, 6), "lambda64", "scatter", 2), ((4, 16), "m4p", "stencil", 1),
     ((16, 16), "lambda64", "stencil", 5)],
)
def test_too_small_grid_raises(shape, kernel, method, max_shift):
    g = jv.Grid(shape, 0.0, (shape[0], shape[1]), "periodic")
    with pytest.raises(ValueError, match="shape"):
        jv.make_remesher(g, kernel, method, max_shift)


def test_smallest_grid_accepted():
    g = jv.Grid((12, 12), 0.0, 1.0, "periodic")
    jv.make_remesher(g, "lambda64", "stencil", 2)  # reach 5 -> 12 nodes suffice
    jv.make_remesher(jv.Grid((8, 8), 0.0, 1.0), "lambda64", "scatter")


def test_bad_method_and_max_shift():
    with pytest.raises(ValueError, match="method='gather'"):
        jv.make_remesher(PERIODIC, "m4p", "gather")
    with pytest.raises(ValueError, match="max_shift=-1"):
        jv.make_remesher(PERIODIC, "m4p", "stencil", -1)
    with pytest.raises(ValueError, match="kernel='nope'"):
        jv.make_remesher(PERIODIC, "nope")


def test_stencil_overflow_flag(rng):
    g = PERIODIC
    disp = random_disp(g, rng, amplitude=1.9, bulk=(5.0, 0.0))
    assert not bool(stencil_overflow(g, disp, 2))
    bad = disp.at[0, 3, 4].add(2.5 * g.h)
    assert bool(stencil_overflow(g, bad, 2))
    assert bool(stencil_overflow(g, disp, 1))
    assert not bool(stencil_overflow(g, bad, 5))


# ----------------------------------------------------------------- derivatives
# The stencil form has custom JVP rules (jvortex.core.remesh, "Derivatives"): the tangent is the same
# shifted-product sum with the kernel derivative W' from Kernel.derivative, and reverse mode is JAX's
# transpose of it. These tests check it against finite differences, against the transpose, at second
# order, and that reverse mode stays cheap in memory.


def directional_pair(grid, rng, lead=(), amplitude=1.4, bulk=(0.0, 0.0)):
    q = jnp.asarray(rng.standard_normal(lead + grid.shape))
    disp = random_disp(grid, rng, amplitude=amplitude, bulk=bulk)
    dq = jnp.asarray(rng.standard_normal(q.shape))
    dd = jnp.asarray(rng.standard_normal(disp.shape)) * grid.h
    return q, disp, dq, dd


@pytest.mark.x64
@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_derivative_matches_finite_differences(kernel, rng):
    """W^(m) against central differences of W^(m-1), away from the knots; jax.grad of W is W'."""
    k = jv.get_kernel(kernel)
    x = rng.uniform(-k.half_support - 0.5, k.half_support + 0.5, 400)
    x = x[np.abs(x - np.round(x)) > 1e-3]
    eps = 1e-6
    for m in (1, 2):
        fd = (np.asarray(k.derivative(x + eps, m - 1)) - np.asarray(k.derivative(x - eps, m - 1))) / (2 * eps)
        np.testing.assert_allclose(np.asarray(k.derivative(x, m)), fd, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(jax.vmap(jax.grad(k))(jnp.asarray(x))), np.asarray(k.derivative(x)))
    np.testing.assert_array_equal(np.asarray(k.derivative(x, 0)), np.asarray(k(x)))


@pytest.mark.x64  # the one-sided limits are probed 1e-9 from the knots: float32 rounds them onto the knot
@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_derivative_at_knots(kernel):
    """At interior knots (integer |x| < half_support, where particles sit before they move) W' and W''
    are the mean of the one-sided limits -- the exact derivative where it is continuous (W' of m4p,
    lambda42, lambda64), a convention where it jumps (the hat's W'(0), m4p's W''(+-1)); at the support
    end they are zero (compact support), which is also the limit where W is smooth enough."""
    k = jv.get_kernel(kernel)
    hs = k.half_support
    inner = np.arange(-hs + 1, hs, dtype=float)
    eps = 1e-9
    for m in (1, 2):
        left, right = np.asarray(k.derivative(inner - eps, m)), np.asarray(k.derivative(inner + eps, m))
        np.testing.assert_allclose(np.asarray(k.derivative(inner, m)), (left + right) / 2, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(k.derivative(np.array([-hs, hs], float), m)), 0.0)
    if kernel != "linear":  # C1: W' is continuous at the support end too
        np.testing.assert_allclose(np.asarray(k.derivative(np.array([-hs + eps, hs - eps]))), 0.0, atol=1e-6)
    else:
        np.testing.assert_array_equal(np.asarray(k.derivative(np.array([-1.0, 0.0, 1.0]))), 0.0)


def test_kernel_derivative_order_validation():
    k = jv.get_kernel("m4p")
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="order="):
            k.derivative(0.3, bad)


@pytest.mark.x64
@pytest.mark.parametrize("grid", [PERIODIC, UNBOUNDED], ids=["periodic", "unbounded"])
def test_jvp_matches_finite_differences_and_vjp(grid, rng):
    """Forward mode against central differences (along strengths and displacement together), and
    <w, J v> = <J^T w, v> (the reverse pass is the transpose of the tangent), for remesh and
    interpolate (two components) at once; stencil form, m4p, max_shift=1."""
    bulk = (3.0, -2.0) if grid.all_periodic else (0.0, 0.0)
    q, disp, dq, dd = directional_pair(grid, rng, amplitude=0.9, bulk=bulk)
    u, du = (jnp.asarray(rng.standard_normal((2,) + grid.shape)) for _ in range(2))
    rm = jv.make_remesher(grid, "m4p", "stencil", 1)
    wr, wi = jnp.asarray(rng.standard_normal(q.shape)), jnp.asarray(rng.standard_normal(u.shape))

    def f(q, u, d):
        return rm.remesh(q, d), rm.interpolate(u, d)

    (r, i), (tr, ti) = jax.jit(lambda *a: jax.jvp(f, a[:3], a[3:]))(q, u, disp, dq, du, dd)
    fj = jax.jit(f)
    np.testing.assert_array_equal(r, fj(q, u, disp)[0])  # the rules' primal outputs are the plain values
    np.testing.assert_array_equal(i, fj(q, u, disp)[1])
    eps = 1e-6
    plus, minus = fj(q + eps * dq, u + eps * du, disp + eps * dd), fj(q - eps * dq, u - eps * du, disp - eps * dd)
    for t, p_, m_ in zip((tr, ti), plus, minus):
        np.testing.assert_allclose(t, (p_ - m_) / (2 * eps), atol=1e-7 * float(jnp.max(jnp.abs(t))))
    grads = jax.jit(jax.grad(lambda *a: jnp.vdot(wr, f(*a)[0]) + jnp.vdot(wi, f(*a)[1]), argnums=(0, 1, 2)))
    gq, gu, gd = grads(q, u, disp)
    lhs = float(jnp.vdot(wr, tr) + jnp.vdot(wi, ti))
    rhs = float(jnp.vdot(gq, dq) + jnp.vdot(gu, du) + jnp.vdot(gd, dd))
    assert abs(lhs - rhs) < 1e-12 * float(jnp.sum(jnp.abs(wr * tr)) + jnp.sum(jnp.abs(wi * ti))), (lhs, rhs)


def second_order_case(rng):
    g = PERIODIC
    rm = jv.make_remesher(g, "m4p", "stencil", 1)
    wts = jnp.asarray(rng.standard_normal(g.shape))

    def loss(x):
        q, d = x
        r = rm.remesh(q, d)
        return jnp.sum(wts * r**2) + jnp.sum(jnp.sin(rm.interpolate(r, d)))

    q, disp, dq, dd = directional_pair(g, rng, amplitude=0.8, bulk=(1.0, 0.0))
    return loss, (q, disp), (dq, dd)


@pytest.mark.x64
def test_second_order_forward(rng):
    """jvp of jvp (the rules recurse to the next kernel derivative) against central differences of the jvp."""
    loss, x, v = second_order_case(rng)
    first = jax.jit(lambda x: jax.jvp(loss, (x,), (v,))[1])
    second = float(jax.jit(lambda x: jax.jvp(first, (x,), (v,))[1])(x))
    eps = 1e-5
    shift = lambda s: jax.tree_util.tree_map(lambda a, b: a + s * b, x, v)  # noqa: E731
    fd = (float(first(shift(eps))) - float(first(shift(-eps)))) / (2 * eps)
    np.testing.assert_allclose(second, fd, rtol=1e-6)


@pytest.mark.slow
@pytest.mark.x64
def test_second_order_reverse(rng):
    """Hessian-vector products: forward-over-reverse (jvp of grad) equals reverse-over-forward (grad of
    jvp), and both equal the second directional derivative (jvp of jvp)."""
    loss, x, v = second_order_case(rng)
    first = lambda x: jax.jvp(loss, (x,), (v,))[1]  # noqa: E731
    second = float(jax.jit(lambda x: jax.jvp(first, (x,), (v,))[1])(x))
    fwd_rev = jax.jit(lambda x: jax.jvp(jax.grad(loss), (x,), (v,))[1])(x)
    rev_fwd = jax.jit(jax.grad(first))(x)
    for a, b in zip(fwd_rev, rev_fwd):
        np.testing.assert_allclose(a, b, atol=1e-10 * float(jnp.max(jnp.abs(b))))
    assert abs(float(sum(jnp.vdot(a, b) for a, b in zip(fwd_rev, v))) - second) < 1e-9 * abs(second)


@pytest.mark.x64  # the tangent conserves the total and moves the first moment exactly: checked to 1e-12
@pytest.mark.parametrize("kernel", ["linear", "m4p"])
def test_derivative_at_nodes(kernel, rng):
    """At zero displacement every particle sits on a kernel knot. With a C1 kernel the tangent along a
    displacement ds is exact there: it conserves the total and moves the first moment by sum_p q_p ds_p.
    The hat is not differentiable at the knots: by the convention of Kernel.derivative its tangent is
    zero there (autodiff of the old piecewise form gave W'(0) = -1, which does not even conserve the
    total)."""
    g = UNBOUNDED
    q = np.zeros(g.shape)
    q[8:16, 8:16] = rng.standard_normal((8, 8))
    q = jnp.asarray(q)
    dd = jnp.asarray(rng.standard_normal((2,) + g.shape)) * g.h
    x = [jnp.asarray(m) for m in g.mesh()]
    rm = jv.make_remesher(g, kernel, "stencil", 0)
    _, t = jax.jit(lambda d, dd: jax.jvp(lambda d: rm.remesh(q, d), (d,), (dd,)))(jnp.zeros((2,) + g.shape), dd)
    scale = float(jnp.sum(jnp.abs(q)))
    if kernel == "linear":
        np.testing.assert_array_equal(t, 0.0)
        return
    assert abs(float(jnp.sum(t))) < 1e-12 * scale
    for a in range(2):
        assert abs(float(jnp.sum(x[a] * t)) - float(jnp.sum(q * dd[a]))) < 1e-12 * scale, a


@pytest.mark.x64  # with x64 on, float32 tangents and cotangents must not widen (in float32 mode nothing can)
def test_reverse_mode_memory_and_dtypes(rng):
    """What jax.vjp keeps for the backward pass of a stencil remesh + interpolation (shapes only, no
    compilation): the weight stacks (W and W' per axis, ``width`` arrays each) and a few fields -- not
    copies of every offset's weight slices for every loop iteration, which made the old reverse pass
    10-30x the forward one (it kept ~60 weight-stack-sized arrays per operation). Also: float32
    tangents and cotangents stay float32, and vmap of grad traces (ensembles)."""
    g = jv.Grid((32, 32), 0.0, 2 * math.pi, "periodic")
    rm = jv.make_remesher(g, "m4p", "stencil", 2)
    width = 2 * (rm.kernel.half_support - 1 + rm.max_shift) + 1
    q, disp, dq, dd = (a.astype(jnp.float32) for a in directional_pair(g, rng))
    u = jnp.asarray(rng.standard_normal((2,) + g.shape), jnp.float32)

    def f(q, d, u):
        return rm.remesh(q, d), rm.interpolate(u, d)

    residuals = jax.tree_util.tree_leaves(jax.eval_shape(lambda *a: jax.vjp(f, *a)[1], q, disp, u))
    stored = sum(math.prod(leaf.shape) for leaf in residuals if leaf.dtype == q.dtype)
    padded = (32 + width - 1) ** 2
    # remesh: W and W' on 2 axes, padded stacks; interpolate: the same at the particles; plus <= 16 fields
    bound = 2 * 2 * width * padded + 2 * 2 * width * g.size + 16 * padded
    assert stored <= bound, (stored / g.size, bound / g.size)
    assert all(leaf.dtype != jnp.float64 for leaf in residuals)
    tangents = jax.eval_shape(lambda *a: jax.jvp(f, a[:3], a[3:])[1], q, disp, u, dq, dd, u)
    assert all(t.dtype == jnp.float32 for t in tangents)
    loss = lambda q, d: jnp.sum(rm.interpolate(rm.remesh(q, d)[None].repeat(2, 0), d) ** 2)  # noqa: E731
    grads = jax.eval_shape(jax.grad(loss, argnums=(0, 1)), q, disp)
    assert [x.dtype for x in grads] == [jnp.float32, jnp.float32]
    batched = jax.eval_shape(jax.vmap(jax.grad(loss), in_axes=(0, None)), jnp.stack([q, q]), disp)
    assert batched.shape == (2,) + g.shape and batched.dtype == jnp.float32
