"""The spectral layer: wavenumbers from iota, gradients from a transform, the impulse from a transform,
and how many transforms a step costs."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.app import bench
from jvortex.core import spectral
from jvortex.core.diagnostics import impulse
from jvortex.core.operators import wavenumbers


@pytest.mark.parametrize("shape", [(16, 16), (15, 12), (8, 9, 10)])
def test_wavenumbers_match_numpy(shape):
    grid = jv.Grid(shape, 0.0, tuple(2 * math.pi * n / shape[0] for n in shape), "periodic")
    for zn in (False, True):
        want = wavenumbers(grid, zero_nyquist=zn)
        for a in range(grid.ndim):
            np.testing.assert_allclose(spectral.wavenumber(grid, a, jnp.float32, zero_nyquist=zn), want[a],
                                       rtol=1e-6, atol=1e-6)


def test_gradient_from_the_transform_and_the_impulse_from_the_transform():
    grid = jv.Grid((24, 20), (-1.0, 0.5), (-1.0 + 24 * 0.25, 0.5 + 20 * 0.25), "periodic")
    X, Y = grid.mesh()
    k0, k1 = 2 * math.pi / grid.length[0], 2 * math.pi / grid.length[1]
    f = np.sin(2 * k0 * X) * np.cos(3 * k1 * Y)
    g = spectral.gradient(grid, spectral.rfft(grid, jnp.asarray(f)))
    np.testing.assert_allclose(g[0], 2 * k0 * np.cos(2 * k0 * X) * np.cos(3 * k1 * Y), atol=1e-4)
    np.testing.assert_allclose(g[1], -3 * k1 * np.sin(2 * k0 * X) * np.sin(3 * k1 * Y), atol=1e-4)
    w = jnp.asarray(np.random.default_rng(0).normal(size=grid.shape))
    np.testing.assert_allclose(spectral.impulse(grid, spectral.rfft(grid, w)), impulse(grid, w), rtol=1e-5,
                               atol=1e-4)


def test_a_2d_periodic_rk2_step_costs_7_ffts_in_a_rollout():
    """Counted in the compiled program (after dead-code elimination): 9 real FFTs for one step on its own
    (it must transform its input and return the field), 7 per step inside make_simulate, which keeps the
    transform between steps."""
    counts = bench.fft_counts(64)
    assert counts["step"] == 9, counts
    assert counts["rollout_step"] == 7, counts


def test_two_thirds_mask_keeps_the_band_below_a_third_of_the_nodes():
    g = jv.Grid((12, 9, 16), 0.0, (12 / 16, 9 / 16, 1.0))
    mask = np.asarray(spectral.two_thirds_mask(g, jnp.float32))
    m = [np.fft.fftfreq(12, 1 / 12), np.fft.fftfreq(9, 1 / 9), np.fft.rfftfreq(16, 1 / 16)]
    M = np.meshgrid(*m, indexing="ij")
    expected = (np.abs(M[0]) < 4) & (np.abs(M[1]) < 3) & (np.abs(M[2]) < 16 / 3)
    assert mask.shape == spectral.spectral_shape(g)
    np.testing.assert_array_equal(mask, expected.astype(np.float32))


def _divergence(grid, fh):
    """max |div f| on the nodes from the transform, with the odd-derivative convention (Nyquist dropped)."""
    return float(jnp.max(jnp.abs(sum(spectral.irfft(grid, spectral.derivative(grid, fh[a], a)) for a in range(3)))))


@pytest.mark.x64
def test_solenoidal_removes_the_divergence_and_keeps_a_solenoidal_field():
    """The Leray projection: a random field's divergence goes to round-off; the curl of a field (solenoidal)
    comes back unchanged but for its Nyquist modes; the projection is idempotent; the mean is kept."""
    g = jv.Grid((16, 12, 10), 0.0, (1.6, 1.2, 1.0))
    rng = np.random.default_rng(0)
    f = jnp.asarray(rng.standard_normal((3,) + g.shape))
    fh = spectral.rfft(g, f)
    ph = spectral.solenoidal(g, fh)
    assert _divergence(g, fh) > 1.0
    assert _divergence(g, ph) < 1e-12 * float(jnp.max(jnp.abs(f)))
    np.testing.assert_allclose(np.asarray(spectral.solenoidal(g, ph)), np.asarray(ph), atol=1e-12)
    np.testing.assert_allclose(np.asarray(ph[:, 0, 0, 0]), np.asarray(fh[:, 0, 0, 0]))
    # a smooth curl (no Nyquist content) is left alone
    x, y, z = g.mesh()
    kx, ky, kz = 2 * np.pi / 1.6, 2 * np.pi / 1.2, 2 * np.pi / 1.0
    a = np.stack([np.sin(kx * x) * np.cos(ky * y), np.cos(kz * z) * np.sin(kx * x), np.sin(2 * ky * y)])
    ah = spectral.rfft(g, jnp.asarray(a))
    curl = jnp.stack([spectral.derivative(g, ah[2], 1) - spectral.derivative(g, ah[1], 2),
                      spectral.derivative(g, ah[0], 2) - spectral.derivative(g, ah[2], 0),
                      spectral.derivative(g, ah[1], 0) - spectral.derivative(g, ah[0], 1)])
    np.testing.assert_allclose(np.asarray(spectral.solenoidal(g, curl)), np.asarray(curl), atol=1e-12)
