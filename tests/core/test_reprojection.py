"""The box reprojection (:mod:`jvortex.core.reprojection`): exact discrete properties on a random field (float64,
unbounded and mixed grids),
second-order removal of a smooth gradient field and second-order keeping of a solenoidal ring, and its errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.core import diagnostics
from jvortex.core.reprojection import box_divergence, box_solenoidal


def _random(grid, seed=0):
    return jnp.asarray(np.random.default_rng(seed).standard_normal((3,) + grid.shape))


@pytest.mark.x64
def test_random_field_is_made_solenoidal_and_keeps_its_sum_and_impulse():
    """An uneven box (20 x 17 x 23) of white noise: the central divergence 52 -> round-off, the projection
    idempotent, the node sum of every component and the linear impulse unchanged to round-off (the conservation
    form of the gradient; module docstring)."""
    g = jv.Grid((20, 17, 23), (0.0, 0.0, 0.0), (2.0, 1.7, 2.3), "unbounded")
    w = _random(g)
    project = jax.jit(lambda f: box_solenoidal(g, f))  # one compile (op by op it is slow in float64)
    ws = project(w)
    assert float(jnp.abs(box_divergence(g, w)).max()) > 10.0
    assert float(jnp.abs(box_divergence(g, ws)).max()) < 1e-12
    assert float(jnp.abs(project(ws) - ws).max()) < 1e-12
    assert float(jnp.abs(ws - w).max()) > 0.1  # it did change the field
    np.testing.assert_allclose(np.asarray(ws.sum(axis=(1, 2, 3))), np.asarray(w.sum(axis=(1, 2, 3))), atol=1e-11)
    np.testing.assert_allclose(np.asarray(diagnostics.impulse(g, ws)), np.asarray(diagnostics.impulse(g, w)),
                               atol=1e-13)


@pytest.mark.x64
@pytest.mark.parametrize("boundary", [("unbounded", "periodic", "unbounded"), ("periodic", "periodic", "unbounded"),
                                      ("unbounded", "unbounded", "periodic")])
def test_mixed_grids_are_made_solenoidal_and_keep_sum_and_impulse(boundary):
    """Mixed grids (spectral differences along the periodic axes, odd and even sizes there): white noise's
    divergence (module docstring, ~70-90) to round-off, idempotent, the node sums and the node-sum impulse
    unchanged to round-off."""
    g = jv.Grid((20, 16, 23), (0.0, 0.0, 0.0), (2.0, 1.6, 2.3), boundary)
    w = _random(g)
    project = jax.jit(lambda f: box_solenoidal(g, f))
    ws = project(w)
    assert float(jnp.abs(box_divergence(g, w)).max()) > 10.0
    assert float(jnp.abs(box_divergence(g, ws)).max()) < 1e-12
    assert box_divergence(g, w).shape == tuple(n if p else n - 2 for n, p in zip(g.shape, g.periodic))
    assert float(jnp.abs(project(ws) - ws).max()) < 1e-12
    assert float(jnp.abs(ws - w).max()) > 0.1
    np.testing.assert_allclose(np.asarray(ws.sum(axis=(1, 2, 3))), np.asarray(w.sum(axis=(1, 2, 3))), atol=1e-11)
    np.testing.assert_allclose(np.asarray(diagnostics.impulse(g, ws)), np.asarray(diagnostics.impulse(g, w)),
                               atol=1e-13)


@pytest.mark.x64
def test_second_order_on_a_gradient_field_and_a_ring():
    """A Gaussian gradient field (width 0.25) is removed and a Gaussian ring (core 0.15) kept, each to O(h^2):
    measured 2.4e-2 -> 5.7e-3 (slope 2.10) and 1.4e-2 -> 3.5e-3 (slope 1.99) of their peaks from 24^3 to 48^3 on
    [-1, 1]^3."""
    left, kept = [], []
    for n in (24, 48):
        g = jv.Grid((n, n, n), -1.0, 1.0, "unbounded")
        project = jax.jit(lambda f: box_solenoidal(g, f))
        x, y, z = g.mesh()
        e = np.exp(-(x**2 + y**2 + z**2) / 0.25**2)
        grad = np.stack([-2 * x * e, -2 * y * e, -2 * z * e]) / 0.25**2
        rho = np.maximum(np.hypot(x, y), 1e-12)
        wt = np.exp(-((rho - 0.45) ** 2 + z**2) / 0.15**2)
        ring = np.stack([-y / rho * wt, x / rho * wt, 0 * wt])
        left.append(float(jnp.abs(project(jnp.asarray(grad))).max()) / np.abs(grad).max())
        kept.append(float(jnp.abs(project(jnp.asarray(ring)) - ring).max()) / np.abs(ring).max())
    assert left[0] < 0.05 and kept[0] < 0.03
    assert np.log2(left[0] / left[1]) > 1.8 and np.log2(kept[0] / kept[1]) > 1.8, (left, kept)


def test_float32_jit_and_vmap():
    """float32 stays float32; the jitted and vmapped projection equals the plain one."""
    g = jv.Grid((8, 9, 10), (0.0, 0.0, 0.0), (0.8, 0.9, 1.0), "unbounded")
    w = jnp.stack([_random(g, 1), _random(g, 2)]).astype(jnp.float32)
    out = jax.jit(jax.vmap(lambda f: box_solenoidal(g, f)))(w)
    assert out.dtype == jnp.float32
    np.testing.assert_allclose(out[1], box_solenoidal(g, w[1]), atol=1e-5)
    assert float(jnp.abs(box_divergence(g, out[0])).max()) < 1e-4 * float(jnp.abs(box_divergence(g, w[0])).max())


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="grid=.*at least one unbounded axis"):
        box_solenoidal(jv.Grid((8, 8, 8), 0.0, 1.0), jnp.zeros((3, 8, 8, 8)))
    with pytest.raises(ValueError, match="at least 5 nodes along each unbounded axis"):
        box_solenoidal(jv.Grid((8, 4, 8), 0.0, (1.0, 0.5, 1.0), ("periodic", "unbounded", "periodic")),
                      jnp.zeros((3, 8, 4, 8)))
    g = jv.Grid((8, 8, 8), 0.0, 1.0, "unbounded")
    with pytest.raises(ValueError, match=r"omega.shape=\(3, 8, 8\)"):
        box_solenoidal(g, jnp.zeros((3, 8, 8)))
    with pytest.raises(ValueError, match="reprojection='fft'"):
        jv.Config(g, reprojection="fft")
