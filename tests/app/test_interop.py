"""jax-cfd interoperability and spectral resampling."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.app import interop


@pytest.mark.parametrize(
    "grid",
    [jv.Grid((32, 32), 0.0, 2 * math.pi), jv.Grid((16, 32), (-1.0, 0.0), (1.0, 4.0)), jv.Grid((8, 8, 16), 0.0, (1, 1, 2))],
)
def test_grid_roundtrip(grid):
    cfd = interop.to_jax_cfd_grid(grid)
    assert tuple(cfd.shape) == grid.shape
    np.testing.assert_allclose(np.array(cfd.domain), np.array(list(zip(grid.lower, grid.upper))))
    np.testing.assert_allclose(cfd.step, grid.spacing, rtol=1e-14)
    assert interop.from_jax_cfd_grid(cfd) == grid


def test_from_independent_jax_cfd_grid():
    from jax_cfd.base import grids

    cfd = grids.Grid((24, 24), domain=((0.0, 3.0), (1.0, 4.0)))
    g = interop.from_jax_cfd_grid(cfd)
    assert g == jv.Grid((24, 24), (0.0, 1.0), (3.0, 4.0), "periodic")


def test_to_jax_cfd_rejects_unbounded():
    with pytest.raises(ValueError, match="boundary"):
        interop.to_jax_cfd_grid(jv.Grid((16, 16), 0.0, 1.0, "unbounded"))


def test_filtered_vorticity_is_curl_of_jax_cfd_velocity():
    from jax_cfd.base import initial_conditions

    g = jv.Grid((32, 32), 0.0, 2 * math.pi)
    w = interop.filtered_vorticity(g, seed=3, max_velocity=2.0, peak_wavenumber=3.0)
    assert w.shape == g.shape
    assert w.dtype == jnp.float32
    v = initial_conditions.filtered_velocity_field(jax.random.PRNGKey(3), interop.to_jax_cfd_grid(g), 2.0, 3.0)
    u, vv = (np.asarray(c.data, np.float64) for c in v)
    k = 2 * np.pi * np.fft.fftfreq(32, g.h)
    k[16] = 0.0  # odd derivative: no Nyquist
    kx, ky = k[:, None], k[None, :]
    ref_hat = 1j * kx * np.fft.fft2(vv) - 1j * ky * np.fft.fft2(u)
    ref_hat[16, :] = 0.0  # the documented band limit: no Nyquist row or column
    ref_hat[:, 16] = 0.0
    ref = np.real(np.fft.ifft2(ref_hat))
    np.testing.assert_allclose(w, ref, atol=1e-5 * np.max(np.abs(ref)))


@pytest.mark.x64  # asks for float64
def test_filtered_vorticity_mean_dtype_and_seed():
    g = jv.Grid((32, 32), 0.0, 2 * math.pi)
    w = interop.filtered_vorticity(g, seed=0, dtype=jnp.float64)
    assert w.dtype == jnp.float64 and w.shape == (32, 32)
    assert abs(float(jnp.mean(w))) < 1e-12 * float(jnp.max(jnp.abs(w)))
    assert float(jnp.std(w)) > 0
    np.testing.assert_array_equal(w, interop.filtered_vorticity(g, seed=0, dtype=jnp.float64))
    assert float(jnp.max(jnp.abs(w - interop.filtered_vorticity(g, seed=1, dtype=jnp.float64)))) > 0.1


def test_filtered_vorticity_rejects_bad_grids():
    with pytest.raises(ValueError, match="ndim"):
        interop.filtered_vorticity(jv.Grid((8, 8, 8), 0.0, 1.0))
    with pytest.raises(ValueError, match="boundary"):
        interop.filtered_vorticity(jv.Grid((16, 16), 0.0, 1.0, "unbounded"))


def band_limited(shape, L=2 * math.pi):
    x, y = np.meshgrid(*(np.arange(n) * L / n for n in shape), indexing="ij")
    return np.sin(3 * x) * np.cos(2 * y) + 0.7 * np.cos(x - 4 * y + 0.3) + 0.2


@pytest.mark.parametrize("src,dst", [((16, 16), (32, 48)), ((15, 17), (24, 30)), ((12, 16), (13, 33))])
def test_spectral_resample_up_is_exact_and_down_inverts(src, dst):
    f = band_limited(src)
    up = interop.spectral_resample(f, dst)
    assert up.shape == dst
    np.testing.assert_allclose(up, band_limited(dst), atol=1e-12)
    np.testing.assert_allclose(interop.spectral_resample(up, src), f, atol=1e-12)


def test_spectral_resample_identity_and_truncation():
    f = band_limited((16, 16))
    np.testing.assert_allclose(interop.spectral_resample(f, (16, 16)), f, atol=1e-13)
    # down to 8 x 8 keeps |k| < 4 only: the mean and the (3, 2) mode survive, the (1, -4) mode goes
    x, y = np.meshgrid(*(np.arange(8) * 2 * math.pi / 8,) * 2, indexing="ij")
    np.testing.assert_allclose(interop.spectral_resample(f, (8, 8)), np.sin(3 * x) * np.cos(2 * y) + 0.2, atol=1e-12)


def test_spectral_resample_3d_and_bad_shape():
    x, y, z = np.meshgrid(*(np.arange(8) * 2 * math.pi / 8,) * 3, indexing="ij")
    f = np.sin(x) * np.cos(2 * z) + np.cos(y)
    up = interop.spectral_resample(f, (16, 12, 10))
    X, Y, Z = np.meshgrid(*(np.arange(n) * 2 * math.pi / n for n in (16, 12, 10)), indexing="ij")
    np.testing.assert_allclose(up, np.sin(X) * np.cos(2 * Z) + np.cos(Y), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        interop.spectral_resample(f, (16, 16))
