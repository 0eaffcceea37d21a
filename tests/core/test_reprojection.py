"""The box reprojection (:mod:`jvortex.core.reprojection`): exact discrete properties on a random field (float64,
unbounded and mixed grids),
second-order removal of a smooth gradient field and second-order keeping of a solenoidal ring, and its errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.core import diagnostics
from jvortex.core.reprojection import box_divergence, box_solenoidal, compact_solenoidal, lattice_divergence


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


# -- the compact projection (Config(conservative=True)) ----------------------------------------------------------

def _noisy_ring(g, seed=0):
    """A sampled Gaussian ring (a/R 0.3) plus 1 % white noise where it lives: non-solenoidal on the lattice."""
    x, y, z = g.mesh()
    r = np.maximum(np.hypot(x, y), 1e-12)
    w = np.exp(-((r - 1.0) ** 2 + z**2) / 0.09)
    w = np.stack([-y / r * w, x / r * w, 0 * w])
    noise = np.random.default_rng(seed).standard_normal(w.shape)
    return w + 0.01 * noise * (np.abs(w) > 1e-3)


@pytest.mark.x64
def test_compact_projection_is_solenoidal_on_every_lattice_node_and_keeps_the_impulse():
    """The compact projection (conjugate gradients): the central divergence on the box and the layer beyond it
    0.04 -> round-off (of max|omega|/h), idempotent, the node sum zero (a compact lattice-solenoidal field has
    none), the impulse unchanged; the box projection leaves the divergence of its faces' layers (measured 1e-3)."""
    g = jv.Grid((24, 22, 20), (-2.4, -2.2, -2.0), (2.4, 2.2, 2.0), "unbounded")
    w = jnp.asarray(_noisy_ring(g))
    scale = float(jnp.abs(w).max()) / g.h
    project = jax.jit(lambda f: compact_solenoidal(g, f))
    ws = project(w)
    assert float(jnp.abs(lattice_divergence(g, w)).max()) / scale > 1e-2
    assert float(jnp.abs(lattice_divergence(g, ws)).max()) / scale < 1e-13
    assert float(jnp.abs(project(ws) - ws).max()) < 1e-13
    assert float(jnp.abs(ws.sum(axis=(1, 2, 3))).max()) / float(jnp.abs(w).max()) < 1e-12
    I0, I1 = np.asarray(diagnostics.impulse(g, w)), np.asarray(diagnostics.impulse(g, ws))
    assert np.abs(I1 - I0).max() < 1e-14 * np.abs(I0).max()
    box = box_solenoidal(g, w)
    assert float(jnp.abs(lattice_divergence(g, box)).max()) / scale > 1e-4


def test_compact_projection_float32_and_errors():
    """float32 in, float32 out, solenoidal to the dtype's round-off (1e-5 of max|omega|/h); mixed and periodic
    grids are refused by name."""
    g = jv.Grid((20, 20, 18), (-2.0, -2.0, -1.8), (2.0, 2.0, 1.8), "unbounded")
    w = jnp.asarray(_noisy_ring(g), jnp.float32)
    ws = jax.jit(lambda f: compact_solenoidal(g, f))(w)
    assert ws.dtype == jnp.float32
    assert float(jnp.abs(lattice_divergence(g, ws)).max()) * g.h / float(jnp.abs(w).max()) < 1e-5
    mixed = jv.Grid((20, 20, 18), 0.0, (1.0, 1.0, 0.9), ("unbounded", "unbounded", "periodic"))
    with pytest.raises(ValueError, match="unbounded 3-D"):
        compact_solenoidal(mixed, jnp.zeros((3, 20, 20, 18)))
