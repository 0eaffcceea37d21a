"""Gradient and diffusion operators."""

import math

import jax.numpy as jnp
import numpy as np
from conftest import EPS32

import jvortex as jv
from jvortex.core.operators import wavenumbers

# float32 tolerances: a spectral operator is a forward and an inverse FFT, each ~log2(N) ulp of the field's
# largest value (N <= 1024 points here), so 16 ulp of the scale; a finite-difference stencil of rounded values
# errs by ~(sum of its |weights|) ulp of the field over h.
FFT32 = 16 * EPS32


def test_wavenumbers():
    g = jv.Grid((8, 6), 0.0, (2.0, 1.5))
    kx, ky = wavenumbers(g)
    assert kx.shape == (8, 1) and ky.shape == (1, 4)
    np.testing.assert_allclose(kx.ravel(), 2 * np.pi * np.fft.fftfreq(8, 0.25))
    np.testing.assert_allclose(ky.ravel(), 2 * np.pi * np.arange(4) / 1.5)
    kx0, ky0 = wavenumbers(g, zero_nyquist=True)
    assert kx0.ravel()[4] == 0 and ky0.ravel()[3] == 0  # Nyquist of the even axes
    np.testing.assert_array_equal(kx0.ravel()[:4], kx.ravel()[:4])
    kx_full, ky_full = wavenumbers(g, rfft=False)
    assert ky_full.shape == (1, 6)


def test_spectral_gradient_exact():
    g = jv.Grid((16, 24), (0.0, -1.0), (2.0, 2.0))
    x, y = g.mesh()
    a, b = 2 * np.pi / 2.0, 2 * np.pi / 3.0
    f = np.sin(3 * a * x) * np.cos(2 * b * y) + np.cos(a * x + 5 * b * y)
    fx = 3 * a * np.cos(3 * a * x) * np.cos(2 * b * y) - a * np.sin(a * x + 5 * b * y)
    fy = -2 * b * np.sin(3 * a * x) * np.sin(2 * b * y) - 5 * b * np.sin(a * x + 5 * b * y)
    grad = jv.make_gradient(g)
    d = grad(jnp.asarray(f))
    assert d.shape == (2,) + g.shape
    np.testing.assert_allclose(d[0], fx, atol=FFT32 * np.max(np.abs(fx)))
    np.testing.assert_allclose(d[1], fy, atol=FFT32 * np.max(np.abs(fy)))
    # leading axes: (components, ndim, *shape)
    dd = grad(jnp.stack([jnp.asarray(f), 2 * jnp.asarray(f)]))
    assert dd.shape == (2, 2) + g.shape
    np.testing.assert_allclose(dd[1], 2 * d, atol=FFT32 * np.max(np.abs(fx)))


def test_spectral_gradient_kills_nyquist():
    g = jv.Grid((8, 8), 0.0, 1.0)
    i = np.arange(8)
    f = np.cos(np.pi * i)[:, None] * np.ones((1, 8))  # the Nyquist mode along x
    d = jv.make_gradient(g)(jnp.asarray(f))
    np.testing.assert_allclose(d, 0.0, atol=1e-13)


def test_fd_gradient_fourth_order():
    errs = []
    for n in (64, 128):
        g = jv.Grid((n, n), -4.0, 4.0, "unbounded")
        x, y = g.mesh()
        f = np.exp(-(x**2 + 2 * y**2))
        d = np.asarray(jv.make_gradient(g)(jnp.asarray(f)))
        errs.append(max(np.max(np.abs(d[0] + 2 * x * f)), np.max(np.abs(d[1] + 4 * y * f))))
    assert errs[1] < 2e-4
    assert np.log2(errs[0] / errs[1]) > 3.7, errs


def test_fd_gradient_exact_for_cubics_up_to_the_edge():
    """Cubic ghost extrapolation: cubics are differentiated exactly on every node, edges included."""
    g = jv.Grid((16, 16), -1.0, 1.0, "unbounded")
    x, y = g.mesh()
    f = x**3 - 2 * x * y**2 + y
    d = np.asarray(jv.make_gradient(g)(jnp.asarray(f)))
    np.testing.assert_allclose(d[0], 3 * x**2 - 2 * y**2, atol=1e-11)
    np.testing.assert_allclose(d[1], -4 * x * y + 1, atol=1e-11)


def test_velocity_gradient_of_lamb_oseen_at_the_edge():
    """The velocity does not vanish at an unbounded box's edge: max|grad u| must not be faked there."""
    g = jv.Grid((128, 128), -1.5, 1.5, "unbounded")
    x, y = g.mesh()
    s = 0.04
    w = np.exp(-(x**2 + y**2) / s) / (math.pi * s)
    u = jv.make_velocity_solver(g)(jnp.asarray(w))
    gmax = float(jnp.max(jnp.abs(jv.make_gradient(g)(u))))
    exact = 1 / (2 * math.pi * s)  # |d u_y / dx| at the centre = omega_max / 2
    assert abs(gmax - exact) / exact < 0.02


def test_fd_gradient_mixed_periodic_axis():
    """Mixed grids: the periodic axis wraps, the unbounded one extrapolates."""
    g = jv.Grid((32, 32), (0.0, -math.pi), (2 * math.pi, math.pi), ("periodic", "unbounded"))
    x, y = g.mesh()
    f = np.sin(x) * np.exp(-2 * y**2)
    d = np.asarray(jv.make_gradient(g)(jnp.asarray(f)))
    h = g.h
    # the periodic axis wraps: the fourth-order stencil on sin x has error exactly (1 - (8 sin h - sin 2h)/(6h))
    factor = (8 * np.sin(h) - np.sin(2 * h)) / (6 * h)
    # float32: the stencil's weights sum to 18/12 in |f| over h (the inputs and the reference both rounded)
    fd32 = 4 * EPS32 * np.max(np.abs(f)) / h
    np.testing.assert_allclose(d[0], factor * np.cos(x) * np.exp(-2 * y**2), atol=fd32)
    # the unbounded axis: the same stencil with cubic-extrapolated ghosts
    lo1 = 4 * f[:, 0] - 6 * f[:, 1] + 4 * f[:, 2] - f[:, 3]
    lo2 = 4 * lo1 - 6 * f[:, 0] + 4 * f[:, 1] - f[:, 2]
    hi1 = 4 * f[:, -1] - 6 * f[:, -2] + 4 * f[:, -3] - f[:, -4]
    hi2 = 4 * hi1 - 6 * f[:, -1] + 4 * f[:, -2] - f[:, -3]
    p = np.concatenate([lo2[:, None], lo1[:, None], f, hi1[:, None], hi2[:, None]], axis=1)
    ref = (8 * (p[:, 3:-1] - p[:, 1:-3]) - (p[:, 4:] - p[:, :-4])) / (12 * h)
    np.testing.assert_allclose(d[1], ref, atol=fd32)


def test_periodic_diffusion_exact():
    g = jv.Grid((16, 16), 0.0, 2 * math.pi)
    x, y = g.mesh()
    f = np.sin(2 * x) * np.cos(3 * y) + 0.5
    out = jv.make_diffusion(g)(jnp.asarray(f), 0.07)
    np.testing.assert_allclose(out, np.sin(2 * x) * np.cos(3 * y) * np.exp(-13 * 0.07) + 0.5, atol=FFT32 * 1.5)


def test_periodic_diffusion_3d_components():
    g = jv.Grid((8, 8, 8), 0.0, 2 * math.pi)
    x, y, z = g.mesh()
    f = np.stack([np.sin(x), np.cos(y) * np.sin(z), np.cos(x + 2 * z)])
    out = jv.make_diffusion(g)(jnp.asarray(f), 0.1)
    np.testing.assert_allclose(out, f * np.exp(-0.1 * np.array([1, 2, 5]))[:, None, None, None], atol=1e-13)


def test_unbounded_diffusion_explicit_step():
    g = jv.Grid((16, 16), -1.0, 1.0, "unbounded")
    f = np.random.default_rng(0).standard_normal(g.shape)
    c = 0.1
    pad = np.pad(f, 1)
    lap = pad[2:, 1:-1] + pad[:-2, 1:-1] + pad[1:-1, 2:] + pad[1:-1, :-2] - 4 * f
    out = jv.make_diffusion(g)(jnp.asarray(f), c * g.h**2)
    # float32: f + c (5-point sum) with c = 0.1: (1 + 8 c) ulp of max |f| (the input and the sum rounded)
    np.testing.assert_allclose(out, f + c * lap, atol=4 * EPS32 * np.max(np.abs(f)))


def test_unbounded_diffusion_of_gaussian():
    """Heat kernel: a Gaussian of variance s^2 per axis stays Gaussian with s^2 + 2 nu t."""
    g = jv.Grid((64, 64), -4.0, 4.0, "unbounded")
    x, y = g.mesh()
    s2, nu, dt, n = 0.25, 0.1, 0.01, 20
    f = jnp.asarray(np.exp(-(x**2 + y**2) / (2 * s2)) / (2 * np.pi * s2))
    diffuse = jv.make_diffusion(g)
    for _ in range(n):
        f = diffuse(f, nu * dt)
    s2t = s2 + 2 * nu * dt * n
    exact = np.exp(-(x**2 + y**2) / (2 * s2t)) / (2 * np.pi * s2t)
    assert np.max(np.abs(np.asarray(f) - exact)) < 5e-3 * np.max(exact)
    np.testing.assert_allclose(float(jnp.sum(f)) * g.cell_volume, 1.0, rtol=1e-10)


def test_mixed_diffusion():
    g = jv.Grid((32, 32), (0.0, -math.pi), (2 * math.pi, math.pi), ("periodic", "unbounded"))
    x, y = g.mesh()
    f = np.cos(2 * x) * np.exp(-2 * y**2)
    out = np.asarray(jv.make_diffusion(g)(jnp.asarray(f), 1e-4))
    # periodic factor exact, unbounded axis one explicit Euler step
    fy = np.exp(-2 * y**2)
    pad = np.pad(fy, ((0, 0), (1, 1)))
    ref_y = fy + 1e-4 / g.h**2 * (pad[:, 2:] - 2 * fy + pad[:, :-2])
    # float32: an FFT pair along x and a 3-point stencil (weights ~1) along y, of a field of max 1
    np.testing.assert_allclose(out, np.cos(2 * x) * np.exp(-4e-4) * ref_y, atol=FFT32)
