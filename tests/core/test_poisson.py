"""Velocity from vorticity: periodic spectral solver and the regularised free-space solver (mixed grids:
test_poisson_mixed.py)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32, smooth_periodic_field

import jvortex as jv
from jvortex.core.grid import Grid
from jvortex.core.poisson import make_velocity_solver

# float32 tolerance of the spectral solver: the rounded input, a forward and an inverse FFT (~log2(N) ulp each,
# N <= 4096) and a gradient for the checks that differentiate the result: 64 ulp of the field's largest value.
SPECTRAL32 = 64 * EPS32


def modes_2d(grid, rng, n_modes=5, kmax=5):
    """psi = sum a cos(k.x) + b sin(k.x) and the exact omega = -lap psi, u = (psi_y, -psi_x)."""
    x, y = grid.mesh()
    Lx, Ly = grid.length
    psi = np.zeros(grid.shape)
    omega = np.zeros(grid.shape)
    u = np.zeros((2,) + grid.shape)
    for _ in range(n_modes):
        mx, my = rng.integers(-kmax, kmax + 1, 2)
        if mx == my == 0:
            mx = 1
        kx, ky = 2 * np.pi * mx / Lx, 2 * np.pi * my / Ly
        a, b = rng.standard_normal(2)
        ph = kx * x + ky * y
        c, s = np.cos(ph), np.sin(ph)
        psi += a * c + b * s
        omega += (kx**2 + ky**2) * (a * c + b * s)
        dpsi = -a * s + b * c  # derivative of (a c + b s) w.r.t. the phase
        u[0] += ky * dpsi
        u[1] -= kx * dpsi
    return omega, u


@pytest.mark.parametrize(
    "grid",
    [jv.Grid((32, 32), 0.0, 2 * math.pi), jv.Grid((24, 48), (-1.0, 0.5), (0.0, 2.5)), jv.Grid((33, 33), 0.0, 3.0)],
    ids=["2pi", "offset-rectangle", "odd"],
)
def test_periodic_2d_exact_for_fourier_modes(grid, rng):
    omega, u = modes_2d(grid, rng)
    got = jv.make_velocity_solver(grid)(jnp.asarray(omega))
    assert got.shape == (2,) + grid.shape
    np.testing.assert_allclose(got, u, atol=SPECTRAL32 * np.max(np.abs(u)))


def test_periodic_2d_divergence_free(rng):
    g = jv.Grid((32, 32), 0.0, 1.0)
    omega = jnp.asarray(rng.standard_normal(g.shape))  # white noise, Nyquist modes included
    u = jv.make_velocity_solver(g)(omega)
    gu = jv.make_gradient(g)(u)  # gu[i, j] = d_j u_i
    assert gu.shape == (2, 2) + g.shape
    div = gu[0, 0] + gu[1, 1]
    assert float(jnp.max(jnp.abs(div))) < SPECTRAL32 * float(jnp.max(jnp.abs(gu)))
    umax = float(jnp.max(jnp.abs(u)))
    assert abs(float(jnp.mean(u[0]))) < SPECTRAL32 * umax and abs(float(jnp.mean(u[1]))) < SPECTRAL32 * umax


def test_periodic_2d_curl_recovers_vorticity(rng):
    g = jv.Grid((32, 32), 0.0, 2 * math.pi)
    omega = smooth_periodic_field(g, rng, kmax=6)
    omega -= omega.mean()
    u = jv.make_velocity_solver(g)(jnp.asarray(omega))
    gu = jv.make_gradient(g)(u)
    np.testing.assert_allclose(gu[1, 0] - gu[0, 1], omega, atol=SPECTRAL32 * np.max(np.abs(omega)))


def test_periodic_2d_mean_is_ignored(rng):
    g = jv.Grid((16, 16), 0.0, 2 * math.pi)
    omega = smooth_periodic_field(g, rng)
    v = jv.make_velocity_solver(g)
    # float32: omega + 3 is rounded at the ulp of |omega + 3|, which the solver carries into u
    np.testing.assert_allclose(v(jnp.asarray(omega + 3.0)), v(jnp.asarray(omega)),
                               atol=SPECTRAL32 * np.max(np.abs(omega + 3.0)))


def test_periodic_3d_abc_flow_is_its_own_vorticity():
    """ABC flow is Beltrami with curl u = u, so velocity(u) == u."""
    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    x, y, z = g.mesh()
    A, B, C = 1.0, 0.7, 0.4
    u = np.stack([A * np.sin(z) + C * np.cos(y), B * np.sin(x) + A * np.cos(z), C * np.sin(y) + B * np.cos(x)])
    got = jv.make_velocity_solver(g)(jnp.asarray(u))
    np.testing.assert_allclose(got, u, atol=SPECTRAL32 * np.max(np.abs(u)))


def test_periodic_3d_curl_of_velocity_is_vorticity(rng):
    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    A = jnp.asarray(np.stack([smooth_periodic_field(g, rng, kmax=3) for _ in range(3)]))
    grad = jv.make_gradient(g)

    def curl(v):
        d = grad(v)  # d[i, j] = d_j v_i
        return jnp.stack([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])

    omega = curl(A)  # divergence-free, zero mean
    u = jv.make_velocity_solver(g)(omega)
    assert u.shape == (3,) + g.shape
    scale = float(jnp.max(jnp.abs(omega)))
    np.testing.assert_allclose(curl(u), omega, atol=SPECTRAL32 * scale)
    d = grad(u)
    assert float(jnp.max(jnp.abs(d[0, 0] + d[1, 1] + d[2, 2]))) < SPECTRAL32 * scale


def gaussian_vortex(grid, s=0.3, gamma=1.7):
    x, y = grid.mesh()
    r2 = x**2 + y**2
    omega = gamma / (np.pi * s**2) * np.exp(-r2 / s**2)
    with np.errstate(invalid="ignore", divide="ignore"):
        fac = np.where(r2 == 0, 0.0, gamma / (2 * np.pi * r2) * (1 - np.exp(-r2 / s**2)))
    u = np.stack([-y * fac, x * fac])
    return omega, u


@pytest.mark.parametrize("order,final", [(2, 2e-2), (4, 5e-4), (6, 1e-5)])
def test_unbounded_2d_gaussian_vortex_converges(order, final):
    """Relative L2 error of u on 32^2, 64^2, 128^2 (eps = 2h, the default): O(h^order) once the core is resolved."""
    errs = []
    for n in (32, 64, 128):
        g = jv.Grid((n, n), -2.0, 2.0, "unbounded")
        omega, u = gaussian_vortex(g, s=0.5)
        got = np.asarray(jv.make_velocity_solver(g, order=order)(jnp.asarray(omega)))
        errs.append(np.linalg.norm(got - u) / np.linalg.norm(u))
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] < final, errs
    assert slopes[0] >= order - 1.0, (errs, slopes)
    # the last slope where the finer error is above float32's floor (order 6 reaches 1.1e-7 at 128^2)
    assert errs[-1] < 3e-7 or slopes[-1] >= order - 0.5, (errs, slopes)
    assert slopes[-2 if errs[-1] < 3e-7 else -1] >= order - 0.5, (errs, slopes)


def test_unbounded_2d_far_field_is_point_vortex():
    """Outside the core the velocity is Gamma/(2 pi r) regardless of the box: no periodic images."""
    g = jv.Grid((64, 64), -2.0, 2.0, "unbounded")
    omega, u = gaussian_vortex(g, s=0.2)
    got = np.asarray(jv.make_velocity_solver(g)(jnp.asarray(omega)))
    x, y = g.mesh()
    far = np.hypot(x, y) > 1.5
    # float32: the zero-padded FFT convolution (128^2) errs by ~SPECTRAL32 of the largest velocity everywhere;
    # a periodic image would be off by ~1e-2 of the far-field velocity
    np.testing.assert_allclose(got[:, far], u[:, far], rtol=0, atol=SPECTRAL32 * np.max(np.abs(u)))


def curl_z_gaussian(grid, s=0.5):
    """u = curl(0, 0, f) for f = exp(-r^2/s^2), and omega = curl u, both exact."""
    x, y, z = grid.mesh()
    f = np.exp(-(x**2 + y**2 + z**2) / s**2)
    c = -2 / s**2
    u = np.stack([c * y * f, -c * x * f, np.zeros_like(f)])
    lap_xy = (c + c**2 * x**2) * f + (c + c**2 * y**2) * f
    omega = np.stack([c**2 * x * z * f, c**2 * y * z * f, -lap_xy])
    return omega, u


@pytest.mark.parametrize("order", [2, 4])
def test_unbounded_3d_converges(order):
    errs = []
    for n in (24, 48):
        g = jv.Grid((n, n, n), -2.0, 2.0, "unbounded")
        omega, u = curl_z_gaussian(g)
        got = np.asarray(jv.make_velocity_solver(g, order=order, sigma=1.0)(jnp.asarray(omega)))
        assert got.shape == (3,) + g.shape
        errs.append(np.linalg.norm(got - u) / np.linalg.norm(u))
    assert errs[1] < {2: 0.1, 4: 1e-2}[order], errs
    assert np.log2(errs[0] / errs[1]) >= order - 1.0, errs


def test_unbounded_3d_order_none_is_4_and_6_is_refused():
    g = jv.Grid((16, 16, 16), -2.0, 2.0, "unbounded")
    omega = jnp.asarray(curl_z_gaussian(g)[0])
    np.testing.assert_array_equal(jv.make_velocity_solver(g)(omega), jv.make_velocity_solver(g, order=4)(omega))
    with pytest.raises(ValueError, match="order=6"):
        jv.make_velocity_solver(g, order=6)
    with pytest.raises(ValueError, match="poisson_order=6"):
        jv.Config(g, poisson_order=6)


def _gaussian_gradient_and_ring(g):
    """A pure gradient, grad exp(-r^2/s^2) with s = 3 h, and a solenoidal Gaussian ring (radius 0.45, core 0.15)."""
    x, y, z = g.mesh()
    s = 0.25  # 3 h: its tail at the box edge is exp(-16)
    e = np.exp(-(x**2 + y**2 + z**2) / s**2)
    grad = np.stack([-2 * x / s**2 * e, -2 * y / s**2 * e, -2 * z / s**2 * e])
    rho = np.maximum(np.sqrt(x**2 + y**2), 1e-12)
    wt = np.exp(-((rho - 0.45) ** 2 + z**2) / 0.15**2)
    return grad, np.stack([-y / rho * wt, x / rho * wt, 0 * wt])


@pytest.mark.x64
def test_unbounded_3d_solenoidal_part_removes_a_gradient_and_keeps_a_ring():
    """The free-space reprojection (band-limited Green's function) removes a gradient field 3 h wide to 1e-6 of
    itself (the velocity's own smoothed kernel would leave 48 %), leaves a solenoidal ring as it is (to its
    sampling and the box's truncation: measured 6e-6) and returns the velocity of the plain solve."""
    g = jv.Grid((24, 24, 24), -1.0, 1.0, "unbounded")
    grad, ring = _gaussian_gradient_and_ring(g)
    v = jv.make_velocity_solver(g)
    u, left = v.solenoidal_part(jnp.asarray(grad))
    assert float(jnp.max(jnp.abs(left))) < 1e-6 * np.abs(grad).max()
    u, kept = v.solenoidal_part(jnp.asarray(ring + grad))
    assert float(jnp.max(jnp.abs(kept - ring))) < 2e-5 * np.abs(ring).max()
    np.testing.assert_allclose(u, v(jnp.asarray(ring)), atol=1e-6 * float(jnp.max(jnp.abs(u))))
    with pytest.raises(ValueError, match="unbounded 3-D"):
        jv.make_velocity_solver(jv.Grid((16, 16, 16), 0.0, 1.0)).solenoidal_part(jnp.asarray(ring[:, :16, :16, :16]))


@pytest.mark.parametrize("boundary", ["periodic", "unbounded", ("periodic", "unbounded")])
def test_wrong_omega_shape(boundary):
    g = jv.Grid((16, 16), 0.0, 1.0, boundary)
    v = jv.make_velocity_solver(g)
    with pytest.raises(ValueError, match="omega.shape"):
        v(jnp.zeros((16, 8)))
    with pytest.raises(ValueError, match="omega.shape"):
        v(jnp.zeros((2, 16, 16)))
    g3 = jv.Grid((8, 8, 8), 0.0, 1.0, boundary if isinstance(boundary, str) else boundary + ("unbounded",))
    with pytest.raises(ValueError, match="omega.shape"):
        jv.make_velocity_solver(g3)(jnp.zeros((8, 8, 8)))


def test_bad_unbounded_options():
    g = jv.Grid((16, 16), 0.0, 1.0, "unbounded")
    with pytest.raises(ValueError, match="order=3"):
        jv.make_velocity_solver(g, order=3)
    for sigma in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sigma"):
            jv.make_velocity_solver(g, sigma=sigma)


@pytest.mark.x64
def test_float32_in_float32_out():
    """With x64 on, float32 vorticity gives a float32 velocity that matches the float64 one."""
    for boundary in ("periodic", "unbounded"):
        g = jv.Grid((16, 16), -1.0, 1.0, boundary)
        omega, _ = gaussian_vortex(g)
        solve = jax.jit(jv.make_velocity_solver(g))  # one compile per dtype (op by op the free-space solve is slow)
        u = solve(jnp.asarray(omega, jnp.float32))
        assert u.dtype == jnp.float32
        u64 = solve(jnp.asarray(omega))
        np.testing.assert_allclose(u, u64, atol=1e-5 * float(jnp.max(jnp.abs(u64))))


@pytest.mark.x64
@pytest.mark.parametrize("shape", [(12, 15), (9, 10, 11)])
def test_kernel_transform_built_on_the_device_equals_the_numpy_one(shape):
    """The device-built kernel transform (the radial factor on one octant of the doubled box, mirrored; odd and even
    sizes) equals the numpy float64 one to round-off in float64 and to float32's round-off in float32, each order;
    the solver's cached constant is the device-built one."""
    from jvortex.core import poisson

    g = jv.Grid(shape, -1.0, tuple(-1.0 + n * 0.1 for n in shape), "unbounded")
    for order in poisson.UNBOUNDED_ORDERS[len(shape)]:
        ref = poisson._green_hat(g, order, 1.5)
        scale = np.abs(ref).max()
        for dtype, tol in ((jnp.float64, 1e-14), (jnp.float32, 5e-7)):
            dev = np.asarray(poisson._green_hat_on_device(g, order, 1.5, dtype))
            assert dev.shape == ref.shape
            assert np.abs(dev - ref).max() < tol * scale, (order, dtype)
    cached = jv.make_velocity_solver(g, sigma=1.5).constants(jnp.float64)
    top = max(poisson.UNBOUNDED_ORDERS[len(shape)])
    np.testing.assert_array_equal(np.asarray(cached), np.asarray(poisson._green_hat_on_device(g, top, 1.5, jnp.float64)))


@pytest.mark.x64
def test_central_curl_velocity_has_zero_lamb_vector_sum_on_lattice_solenoidal_vorticity():
    """``curl="central"``: for a compact vorticity with zero central divergence on every lattice node (a noisy ring made
    so by :func:`~jvortex.core.reprojection.compact_solenoidal`), sum u x omega = 0 to round-off (the discrete
    int u x omega = 0; measured 2e-17 of |u| |omega| summed); the kernel's own curl misses it (measured 4e-6); the two
    velocities agree to O(h^2) (measured 4.8 % of max|u| at a/h 1.5)."""
    from jvortex.core.reprojection import compact_solenoidal

    g = jv.Grid((24, 24, 20), (-2.4, -2.4, -2.0), (2.4, 2.4, 2.0), "unbounded")
    x, y, z = g.mesh()
    r = np.maximum(np.hypot(x, y), 1e-12)
    w = np.exp(-((r - 1.0) ** 2 + z**2) / 0.09)
    w = np.stack([-y / r * w, x / r * w, 0 * w]) * (1 + 0.01 * np.random.default_rng(0).standard_normal(w.shape))
    w = jax.jit(lambda f: compact_solenoidal(g, f))(jnp.asarray(w))
    central = make_velocity_solver(g, 4, 1.0, curl="central")
    kernel = make_velocity_solver(g, 4, 1.0)
    uc, uk = jax.jit(central)(w), jax.jit(kernel)(w)
    norm = float(jnp.sum(jnp.linalg.norm(uc, axis=0) * jnp.linalg.norm(w, axis=0)))
    lamb = lambda u: float(jnp.abs(jnp.sum(jnp.cross(u, w, axis=0), axis=(1, 2, 3))).max()) / norm  # noqa: E731
    assert lamb(uc) < 1e-14
    assert lamb(uk) > 1e-9
    assert float(jnp.abs(uc - uk).max()) < 0.08 * float(jnp.abs(uk).max())


def test_central_curl_is_refused_off_unbounded_3d():
    with pytest.raises(ValueError, match="curl='central'"):
        make_velocity_solver(Grid((16, 16, 16), 0.0, 1.0, "periodic"), curl="central")
    with pytest.raises(ValueError, match="curl='spectral'"):
        make_velocity_solver(Grid((16, 16, 16), 0.0, 1.0, "unbounded"), curl="spectral")
