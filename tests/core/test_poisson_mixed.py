"""Velocity from vorticity on mixed grids: Fourier series on the periodic axes, free space on the others.

References are independent of the solver: manufactured fields (a random vector potential, periodic on the
periodic axes and Gaussian on the free ones, differentiated by hand), closed forms (a shear layer, a vortex
column, a single mode by the erfc convolution of the unsmoothed Green's function) and, for the kernels
themselves, direct quadrature of their Fourier (Hankel) integrals.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32
from scipy.integrate import quad
from scipy.special import erf, erfc, j0, j1, k0, k1

import jvortex as jv
from jvortex.core import poisson
from jvortex.solver.config import constants

P, U = "periodic", "unbounded"


def _factor(x, periodic, length, rng):
    """(f, f', f'') of one axis of a product term: cos(k x + phase) on a periodic axis (mode 0, 1 or 2),
    a Gaussian exp(-(x - c)^2 / s^2) on a free one."""
    if periodic:
        k = 2 * np.pi * rng.integers(0, 3) / length
        ph = rng.uniform(0, 2 * np.pi)
        c, s = np.cos(k * x + ph), np.sin(k * x + ph)
        return c, -k * s, -(k**2) * c
    c, s = rng.uniform(-0.2, 0.2), rng.uniform(0.3, 0.4)
    z = x - c
    e = np.exp(-(z**2) / s**2)
    return e, -2 * z / s**2 * e, (4 * z**2 / s**4 - 2 / s**2) * e


def _potential(grid, rng, n_terms=4):
    """A random field f (sum of product terms) and its first and second derivatives d1[a], d2[a][b]."""
    X = grid.mesh()
    nd = grid.ndim
    f = np.zeros(grid.shape)
    d1 = [np.zeros(grid.shape) for _ in range(nd)]
    d2 = [[np.zeros(grid.shape) for _ in range(nd)] for _ in range(nd)]
    for _ in range(n_terms):
        amp = rng.standard_normal()
        fac = [_factor(X[a], grid.periodic[a], grid.length[a], rng) for a in range(nd)]

        def prod(orders):
            out = amp * np.ones(grid.shape)
            for a, o in enumerate(orders):
                out = out * fac[a][o]
            return out

        f += prod([0] * nd)
        for a in range(nd):
            d1[a] += prod([1 if b == a else 0 for b in range(nd)])
            for b in range(nd):
                d2[a][b] += prod([(a == c) + (b == c) for c in range(nd)])
    return f, d1, d2


def manufactured(grid, rng):
    """``(omega, u)`` exact: 2-D u = (d_y f, -d_x f), omega = -lap f; 3-D u = curl A, omega = grad div A - lap A."""
    if grid.ndim == 2:
        f, d1, d2 = _potential(grid, rng, n_terms=8)
        return -(d2[0][0] + d2[1][1]), np.stack([d1[1], -d1[0]])
    A = [_potential(grid, rng) for _ in range(3)]
    d1 = [a[1] for a in A]  # d1[c][j] = d_j A_c
    d2 = [a[2] for a in A]
    u = np.stack([d1[2][1] - d1[1][2], d1[0][2] - d1[2][0], d1[1][0] - d1[0][1]])
    omega = np.stack([sum(d2[j][i][j] for j in range(3)) - sum(d2[i][j][j] for j in range(3)) for i in range(3)])
    return omega, u


def rel(got, want):
    return float(np.linalg.norm(np.asarray(got) - want) / np.linalg.norm(want))


def slopes(errs):
    return np.log2(np.array(errs[:-1]) / np.array(errs[1:]))


# --------------------------------------------------------------------------- the kernels themselves
def _zeta_hat(order, s):
    return np.exp(-s) * sum(s**j / math.factorial(j) for j in range(order // 2))


@pytest.mark.parametrize("order", [2, 4, 6])
def test_one_free_axis_kernel_is_its_fourier_integral(order):
    """G and dG/dy of (a^2 - d_y^2) G = zeta_eps against (1/pi) int cos(ky) zeta_hat / (k^2 + a^2) dk (adaptive
    quadrature to k = 60/eps, where zeta_hat is e^-1800): within 1e-13 (measured 5e-15), a = 0 included."""
    eps = 0.2
    y = np.array([-0.7, 0.0, 0.05, 0.3, 1.0, 3.0])
    for a in (0.0, 0.3, 2.0, 15.0):
        G, dG = poisson._kernel_1(order, eps, np.array([[a]]), y)
        f = lambda k: _zeta_hat(order, (k * k + a * a) * eps**2 / 2) / (k * k + a * a)  # noqa: E731
        for i, yi in enumerate(y):
            want = -quad(lambda k: k * f(k) * np.sin(k * yi), 0, 60 / eps, limit=2000, epsabs=1e-15)[0] / np.pi
            assert abs(dG[0, i] - want) < 1e-13, (a, yi, dG[0, i], want)
            if a > 0:
                want = quad(lambda k: f(k) * np.cos(k * yi), 0, 60 / eps, limit=2000, epsabs=1e-15)[0] / np.pi
                assert abs(G[0, i] - want) < 1e-13, (a, yi, G[0, i], want)


@pytest.mark.parametrize("order", [2, 4])
def test_two_free_axis_kernel_is_its_hankel_integral(order):
    """G and dG/dr on two free axes (heat-kernel quadrature near, K0/K1 beyond r_s) against
    (1/2 pi) int J0(kr) k zeta_hat / (k^2 + a^2) dk: within 1e-13; and the two forms agree at the switch radius
    r_s = (8 + a eps) eps to 1e-13 relative (measured 1.2e-14)."""
    eps = 0.2
    r = np.array([0.0, 1e-3, 0.05, 0.3, 0.8, 1.5, 4.0])
    for a in (0.05, 0.5, 3.0, 15.0):
        G, dG = poisson._kernel_2(order, eps, a, r)
        f = lambda k: _zeta_hat(order, (k * k + a * a) * eps**2 / 2) / (k * k + a * a)  # noqa: E731
        for i, ri in enumerate(r):
            want_G = quad(lambda k: j0(k * ri) * k * f(k), 0, 60 / eps, limit=2000, epsabs=1e-15)[0] / (2 * np.pi)
            want_d = -quad(lambda k: j1(k * ri) * k * k * f(k), 0, 60 / eps, limit=2000, epsabs=1e-15)[0] / (2 * np.pi)
            assert abs(G[i] - want_G) < 1e-13, (a, ri, G[i], want_G)
            assert abs(dG[i] - want_d) < 1e-13, (a, ri, dG[i], want_d)
    for a in (0.01, 0.5, 3.0, 15.0, 40.0, 60.0):  # a eps up to 12 (the Nyquist mode at sigma = 3.8)
        rs = np.array([(poisson._SWITCH + a * eps) * eps])
        G, dG = poisson._proper_time(a, rs, eps)
        assert abs(G[0] / (k0(a * rs[0]) / (2 * np.pi)) - 1) < 1e-13, a
        assert abs(dG[0] / (-a * k1(a * rs[0]) / (2 * np.pi)) - 1) < 1e-13, a


# --------------------------------------------------------------------------- random modes
@pytest.mark.x64
@pytest.mark.parametrize("boundary", [(P, U), (U, P)], ids=["x-periodic", "y-periodic"])
@pytest.mark.parametrize("order", [2, 4, 6])
def test_2d_random_modes_converge_at_the_kernel_order(boundary, order):
    """Random modes (0-2 periods) times Gaussians 0.3-0.4 wide on the free axis, eps = 2h, h = 1/16, 1/32, 1/64:
    relative L2 error of u falls at the kernel's order (measured, x-periodic: 2.0e-2 / 3.5e-4 / 6.0e-6 at h = 1/64,
    slopes 1.76, 1.93 / 3.52, 3.87 / 5.27, 5.80; y-periodic alike)."""
    errs = []
    for n in (32, 64, 128):
        shape, lower, upper = [n, 2 * n], [0.0, -2.0], [2.0, 2.0]
        if boundary[0] == U:
            shape, lower, upper = shape[::-1], lower[::-1], upper[::-1]
        g = jv.Grid(shape, lower, upper, boundary)
        omega, u = manufactured(g, np.random.default_rng(7))
        errs.append(rel(jv.make_velocity_solver(g, order=order)(jnp.asarray(omega)), u))
    s = slopes(errs)
    assert errs[-1] < {2: 0.06, 4: 2e-3, 6: 5e-5}[order], errs
    assert s[-1] >= order - 0.5 and s[0] >= order - 1.5, (errs, s)


def _box(boundary, n):
    """A grid with ``n`` nodes on [-2, 2] along the free axes and n/2 on [-1, 1] along the periodic ones."""
    shape = tuple(n // 2 if x == P else n for x in boundary)
    lower = tuple(-1.0 if x == P else -2.0 for x in boundary)
    return jv.Grid(shape, lower, tuple(-v for v in lower), boundary)


@pytest.mark.x64
@pytest.mark.parametrize("boundary", [(U, U, P), (P, P, U),
                                      pytest.param((P, U, U), marks=pytest.mark.slow),
                                      pytest.param((U, P, P), marks=pytest.mark.slow)])
def test_3d_random_modes_converge(boundary):
    """A random vector potential, u = curl A, omega = curl u, order 4, sigma = 1, h = 1/8 and 1/16 (periodic axes:
    0-2 periods over 2): relative L2 error 7e-3 to 9e-3 at h = 1/16, slopes 3.4-3.6 (the fields are second
    derivatives of Gaussians 2.4-3.2 h wide at h = 1/8: not yet asymptotic). Order 2: slopes 1.7. The cases cover
    one and two free axes, and a periodic or a free last axis (which rfft halves)."""
    for order, top, slope in ((4, 1.2e-2, 3.2), (2, 0.15, 1.5)):
        errs = []
        for n in (32, 64):
            g = _box(boundary, n)
            omega, u = manufactured(g, np.random.default_rng(3))
            got = jv.make_velocity_solver(g, order=order, sigma=1.0)(jnp.asarray(omega))
            assert got.shape == (3,) + g.shape
            errs.append(rel(got, u))
        assert errs[-1] < top and slopes(errs)[0] >= slope, (order, errs)


# --------------------------------------------------------------------------- analytic cases
@pytest.mark.parametrize("boundary", [(P, U), (U, P)], ids=["x-periodic", "y-periodic"])
def test_2d_shear_layer_is_the_mean_mode(boundary):
    """omega = f(y) (a Gaussian 0.5 wide, circulation 1 per unit span, independent of x): u_x = -erf(y/s)/2
    exactly, -+1/2 at the edges of the box, u_y = 0: the mean over the periodic axis (a = 0) induces the vortex
    sheet's velocity. Order 6, eps/s = 1/8: measured 1.4e-6 (float32)."""
    shape, lower, upper = (16, 128), (0.0, -2.0), (0.5, 2.0)
    if boundary[0] == U:
        shape, lower, upper = shape[::-1], lower[::-1], upper[::-1]
    g = jv.Grid(shape, lower, upper, boundary)
    free = boundary.index(U)
    along = 1 - free  # the periodic axis
    y = g.mesh()[free]
    s = 0.5
    omega = np.exp(-(y**2) / s**2) / (math.sqrt(math.pi) * s)
    u = np.asarray(jv.make_velocity_solver(g)(jnp.asarray(omega, jnp.float32)))
    # u = (d_1 psi, -d_0 psi) with psi(y), d_y psi = -erf(y/s)/2
    sign = -1 if free == 1 else 1
    want = np.zeros((2,) + g.shape)
    want[along] = 0.5 * sign * erf(y / s)
    np.testing.assert_allclose(u, want, rtol=0, atol=5e-6)
    assert np.all(u[1 - along] == 0)  # no velocity across the layer (its periodic derivative is zero)
    top = np.moveaxis(u[along], free, 0)
    np.testing.assert_allclose(top[[0, -1]], 0.5 * sign * np.array([-1, 1])[:, None] * np.ones_like(top[[0, -1]]),
                               atol=1e-6)  # -+ 1/2 at the edges (erf(4) = 1 - 1.5e-8)


def test_2d_gaussian_vortex_is_a_row_of_point_vortices():
    """A Gaussian vortex (s = 0.1) in a box periodic in x (L = 1), unbounded in y: outside 6 s its velocity is that of
    the row of point vortices u - iv = Gamma/(2iL) cot(pi z/L), with no images in y (measured 2.8e-7 of max|u|,
    float32 round-off), tending to -+Gamma/(2L) at the top and bottom edges."""
    g = jv.Grid((32, 128), (-0.5, -2.0), (0.5, 2.0), (P, U))
    x, y = g.mesh()
    s, gamma = 0.1, 1.0
    omega = gamma / (np.pi * s**2) * np.exp(-(x**2 + y**2) / s**2)
    u = np.asarray(jv.make_velocity_solver(g)(jnp.asarray(omega, jnp.float32)))
    far = np.hypot(x, y) > 6 * s
    w = gamma / 2j / np.tan(np.pi * (x[far] + 1j * y[far]))
    np.testing.assert_allclose(u[:, far], np.stack([w.real, -w.imag]), rtol=0, atol=2e-6)


def _single_mode(g, k, s):
    """omega = cos(k x) exp(-y^2/s^2) (x periodic, y free) and the exact velocity: psi = cos(k x) (E * g)(y) with
    E = exp(-k|y|)/(2k), the convolution of a Gaussian of variance t^2 = s^2/2 by erfc."""
    x, y = g.mesh()
    t = s / math.sqrt(2)
    c = s * math.sqrt(math.pi) / 4 * math.exp(k**2 * t**2 / 2)
    A, B = (k * t**2 - y) / (t * math.sqrt(2)), (k * t**2 + y) / (t * math.sqrt(2))
    psi = c / k * (np.exp(-k * y) * erfc(A) + np.exp(k * y) * erfc(B))
    dpsi = c * (-np.exp(-k * y) * erfc(A) + np.exp(k * y) * erfc(B))
    omega = np.cos(k * x) * np.exp(-(y**2) / s**2)
    return omega, np.stack([np.cos(k * x) * dpsi, k * np.sin(k * x) * psi])


@pytest.mark.x64
@pytest.mark.parametrize("order", [2, 4, 6])
def test_2d_single_mode_against_the_unsmoothed_solution(order):
    """omega = cos(2 pi x) exp(-y^2/0.35^2): the error against the exact (eps -> 0) solution falls as eps^order
    with h at sigma = 2 (measured slopes 1.80, 1.95 / 3.68, 3.92 / 5.53, 5.87; at h = 1/64: 2.3e-2 / 2.9e-4 /
    3.0e-6). At h = 1/32, sigma = 3, 2, 1 err 1.8e-3, 1.8e-4, 3.1e-6 at order 6: the error is the smoothing's."""
    errs = []
    for n in (16, 32, 64):
        g = jv.Grid((n, 4 * n), (0.0, -2.0), (1.0, 2.0), (P, U))
        omega, u = _single_mode(g, 2 * math.pi, 0.35)
        errs.append(rel(jv.make_velocity_solver(g, order=order)(jnp.asarray(omega)), u))
    s = slopes(errs)
    assert s[-1] >= order - 0.4 and s[0] >= order - 1.2, (errs, s)
    # and at a fixed grid a smaller sigma is more accurate while the kernel is resolved
    g = jv.Grid((32, 128), (0.0, -2.0), (1.0, 2.0), (P, U))
    omega, u = _single_mode(g, 2 * math.pi, 0.35)
    e = [rel(jv.make_velocity_solver(g, order=order, sigma=sg)(jnp.asarray(omega)), u) for sg in (3.0, 2.0, 1.0)]
    assert e[0] > e[1] > e[2], e


@pytest.mark.parametrize("boundary", [(U, U, P), (P, U, U)], ids=["z-periodic", "x-periodic"])
def test_3d_vortex_column_along_the_periodic_axis(boundary):
    """A Gaussian column along the periodic axis: u_theta = Gamma/(2 pi r)(1 - exp(-r^2/s^2)), whichever axis is
    periodic (the last: rfft halves the periodic axis; the first: it halves a doubled free one). Its mean mode is
    the 2-D free-space solve: equal to the 2-D solver to float32 round-off (measured 2.2e-7 of max|u|); order 4,
    sigma = 1, eps/s = 0.13: 6.4e-4 of max|u| from the exact velocity."""
    n, s, gamma = 48, 0.5, 1.3
    ax = boundary.index(P)
    shape = tuple(8 if b == P else n for b in boundary)
    g = jv.Grid(shape, tuple(0.0 if b == P else -1.6 for b in boundary),
                tuple(3.2 * 8 / n if b == P else 1.6 for b in boundary), boundary)
    i, j = [i for i in range(3) if i != ax]
    X = g.mesh()
    a, b = X[i], X[j]
    r2 = a**2 + b**2
    w = gamma / (np.pi * s**2) * np.exp(-r2 / s**2)
    omega = np.zeros((3,) + g.shape)
    omega[ax] = w
    fac = np.where(r2 == 0, 0.0, gamma / (2 * np.pi * np.where(r2 == 0, 1, r2)) * (1 - np.exp(-r2 / s**2)))
    want = np.zeros((3,) + g.shape)
    want[i], want[j] = -b * fac, a * fac  # (ax, i, j) is cyclic: counter-clockwise about the column
    u = np.asarray(jv.make_velocity_solver(g, order=4, sigma=1.0)(jnp.asarray(omega, jnp.float32)))
    assert np.abs(u - want).max() < 1.5e-3 * np.abs(want).max()
    g2 = jv.Grid((n, n), -1.6, 1.6, U)
    section = [slice(None)] * 3
    section[ax] = 0
    u2 = np.asarray(jv.make_velocity_solver(g2, order=4, sigma=1.0)(jnp.asarray(w[tuple(section)], jnp.float32)))
    scale = np.abs(u2).max()
    assert np.abs(np.moveaxis(u[[i, j]], ax + 1, -1) - u2[..., None]).max() < 64 * EPS32 * scale
    assert np.abs(u[ax]).max() < 64 * EPS32 * scale


@pytest.mark.parametrize("boundary", [(P, P, U), (U, P, P)], ids=["z-free", "x-free"])
def test_3d_shear_layer_with_two_periodic_axes(boundary):
    """omega along a periodic axis, a Gaussian of the free coordinate: the velocity along the other periodic axis
    is +-erf(z/s)/2 (a vortex sheet), the rest zero (the mean mode of one free axis in 3-D)."""
    g = jv.Grid((8, 8, 128), (-0.125, -0.125, -2.0), (0.125, 0.125, 2.0), boundary) if boundary[2] == U else \
        jv.Grid((128, 8, 8), (-2.0, -0.125, -0.125), (2.0, 0.125, 0.125), boundary)
    free = boundary.index(U)
    w_ax, u_ax = [a for a in range(3) if a != free]
    z = g.mesh()[free]
    s = 0.5
    omega = np.zeros((3,) + g.shape)
    omega[w_ax] = np.exp(-(z**2) / s**2) / (math.sqrt(math.pi) * s)
    # u = grad G x omega: u_{u_ax} = e_{u_ax, free, w_ax} d_free psi, d_free psi = -erf(z/s)/2
    levi = {(0, 1, 2): 1, (1, 2, 0): 1, (2, 0, 1): 1, (0, 2, 1): -1, (2, 1, 0): -1, (1, 0, 2): -1}
    want = np.zeros((3,) + g.shape)
    want[u_ax] = -0.5 * levi[(u_ax, free, w_ax)] * erf(z / s)
    u = jv.make_velocity_solver(g, order=4)(jnp.asarray(omega, jnp.float32))
    np.testing.assert_allclose(u, want, rtol=0, atol=2e-4)  # order 4 at eps/s = 1/8: measured 6.4e-5


# --------------------------------------------------------------------------- properties
@pytest.mark.x64
def test_divergence_free_to_the_difference_scheme():
    """The solver's u samples an exactly solenoidal field (the curl of the sampled convolution), so its
    fourth-order finite-difference divergence is the stencil's truncation and falls at fourth order
    (max|div u| / max|grad u|: 8.0e-5 and 5.2e-6 at h = 1/32 and 1/64, slope 3.93)."""
    ratios = []
    for n in (128, 256):
        g = _box((P, U), n)
        omega, _ = manufactured(g, np.random.default_rng(11))
        u = jv.make_velocity_solver(g, order=4, sigma=2.0)(jnp.asarray(omega))
        gu = jv.make_gradient(g, method="fd")(u)
        ratios.append(float(jnp.max(jnp.abs(gu[0, 0] + gu[1, 1])) / jnp.max(jnp.abs(gu))))
    assert ratios[1] < 1e-5 and ratios[1] < ratios[0] / 12, ratios


@pytest.mark.x64
def test_jit_grad_and_constants_as_arguments():
    """u is linear in omega: the gradient of <c, u(omega)> through jit is the adjoint, <grad, w> = <c, u(w)> to
    round-off; the kernel passed as a traced argument gives the cached one's result."""
    g = jv.Grid((16, 32), (0.0, -1.0), (1.0, 1.0), (P, U))
    rng = np.random.default_rng(5)
    v = jv.make_velocity_solver(g)
    c = jnp.asarray(rng.standard_normal((2,) + g.shape))
    w = jnp.asarray(rng.standard_normal(g.shape))
    f = jax.jit(lambda om, green: jnp.sum(c * v(om, green)))
    green = v.constants(jnp.float64)
    grad = jax.grad(f)(jnp.zeros(g.shape), green)
    lhs, rhs = float(jnp.sum(grad * w)), float(jnp.sum(c * v(w)))
    assert abs(lhs - rhs) < 1e-12 * abs(rhs)
    np.testing.assert_allclose(jax.jit(v)(w, green), v(w), rtol=0, atol=1e-14)


def test_mixed_grids_take_the_unbounded_options():
    g = jv.Grid((16, 16), 0.0, 1.0, (P, U))
    assert jv.make_velocity_solver(g).order == 6
    g3 = jv.Grid((8, 8, 8), 0.0, 1.0, (U, P, U))
    assert jv.make_velocity_solver(g3).order == 4
    with pytest.raises(ValueError, match="order=3"):
        jv.make_velocity_solver(g, order=3)
    with pytest.raises(ValueError, match="order=6"):
        jv.make_velocity_solver(g3, order=6)
    for sigma in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sigma"):
            jv.make_velocity_solver(g, sigma=sigma)
    with pytest.raises(ValueError, match="omega.shape"):
        jv.make_velocity_solver(g)(jnp.zeros((16, 8)))
    with pytest.raises(ValueError, match="poisson_order=6"):
        jv.Config(g3, poisson_order=6, reproject_every=0)


def test_mixed_3d_reprojects_in_the_box():
    """Mixed 3-D grids reproject in the box (spectral along the periodic axes) by default, every step; the
    whole-space spectral reprojection is refused there; the velocity solver has no band-limited potential."""
    g = jv.Grid((8, 8, 8), 0.0, 1.0, (P, U, U))
    v = jv.make_velocity_solver(g)
    assert v.potential_constants(jnp.float32) is None
    with pytest.raises(ValueError, match="mixed periodic/unbounded"):
        v.solenoidal_part(jnp.zeros((3, 8, 8, 8)))
    assert jv.Config(g).reproject_period == 1
    with pytest.raises(ValueError, match="reprojection='spectral'"):
        jv.Config(g, reprojection="spectral")
    assert jv.Config(g, reprojection="spectral", reproject_every=0).reproject_period == 0
    assert set(constants(jv.Config(g), jnp.float32)) == {"green"}


def _column_divergence(g, w):
    """max|div w| / max|w| on the interior nodes of a grid free in x and y and periodic in z, written out here with
    numpy: central differences along x and y, the spectral derivative along z (Nyquist dropped), as the box
    reprojection defines it."""
    h = g.spacing[0]
    dx = (w[0, 2:, 1:-1] - w[0, :-2, 1:-1]) / (2 * h)
    dy = (w[1, 1:-1, 2:] - w[1, 1:-1, :-2]) / (2 * h)
    n = g.shape[2]
    k = 2 * np.pi / g.length[2] * np.fft.fftfreq(n, 1.0 / n)
    k[n // 2] = 0.0
    dz = np.fft.ifft(1j * k * np.fft.fft(w[2, 1:-1, 1:-1], axis=-1), axis=-1).real
    return float(np.abs(dx + dy + dz).max() / np.abs(w).max())


@pytest.mark.slow  # 23 s; the mixed grids' projection runs by default (tests/core/test_reprojection.py)
def test_ring_in_a_periodic_column_keeps_its_vorticity_solenoidal():
    """A Gaussian ring travelling along a box periodic in z (free in x and y), 40 float32 steps saved every 10: with
    the default box reprojection every step the saved vorticity's divergence, in the reprojection's own central
    and spectral differences (written out in :func:`_column_divergence`, over max|w|), stays at what one
    step leaves (measured 0.008-0.015, growing with the under-resolved ring); without it (reproject_every=0) it
    drifts from 0.22 to 0.36."""
    g = jv.Grid((24, 24, 16), (-1.2, -1.2, -0.8), (1.2, 1.2, 0.8), (U, U, P))
    x, y, z = g.mesh()
    r = np.maximum(np.hypot(x, y), 1e-12)
    core = 0.2
    w = np.exp(-((r - 0.6) ** 2 + z**2) / core**2) / (np.pi * core**2)
    omega = jnp.asarray(np.stack([-y / r * w, x / r * w, 0 * w]), jnp.float32)
    params = jv.make_params(1e-3, 0.02, dtype=jnp.float32)
    div = {}
    for every in (None, 0):
        cfg = jv.Config(g, reproject_every=every)
        final, traj = jv.simulate(cfg, jv.init_state(cfg, omega), params, 40, 10)
        assert not bool(final.failed)
        div[every] = np.array([_column_divergence(g, np.asarray(f, np.float64)) for f in traj.omega])
    assert div[0][-1] > 1.4 * div[0][0], div[0]  # without: the divergence drifts up
    assert div[None].max() < 0.1 * div[0][-1], div  # with: it stays an order of magnitude below


def test_lamb_oseen_steps_on_a_grid_periodic_in_x():
    """A Gaussian vortex in a box periodic in x and unbounded in y: 5 steps of the full step (diffusion spectral in x
    and explicit in y, remeshing wrapped in x) run without failure and keep the circulation (float32 sums)."""
    g = jv.Grid((32, 64), (-1.0, -2.0), (1.0, 2.0), (P, U))
    cfg = jv.Config(g, scheme="euler")
    x, y = g.mesh()
    s = 0.25
    omega = np.exp(-(x**2 + y**2) / s**2) / (np.pi * s**2)
    state = jv.init_state(cfg, jnp.asarray(omega, jnp.float32))
    final, traj = jv.simulate(cfg, state, jv.make_params(1e-3, 0.02, dtype=jnp.float32), 5, save_every=1)
    assert not bool(final.failed)
    circ = np.asarray(traj.diagnostics["circulation"])
    assert np.all(np.abs(circ - 1.0) < 1e-5), circ
    assert np.all(np.isfinite(np.asarray(final.omega)))
