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
