"""The conservative free-space 3-D step (``Config(conservative=True)``): an inviscid Gaussian ring in float64 keeps
its node sum of vorticity to round-off and its linear impulse to the time step's error, where the default step
does not; derivatives through it against central differences; its configuration errors. The 500-step figures are
the full ``jvortex validate vortex-ring`` (README "3-D", "Conservation")."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.special import erfc

import jvortex as jv
from jvortex.app.cases import vortex_ring
from jvortex.core import diagnostics

pytestmark = pytest.mark.x64


def _grid():
    return vortex_ring.grid_for(0.3, 1.5, 0.3, axial=0.2)  # 24 x 24 x 17, h = 0.2


def _history(config, omega, steps=12, dt=0.01):
    g = config.grid
    peak, volume = float(jnp.abs(omega).max()), float(np.prod(g.length))
    _, traj = jv.simulate(config, jv.init_state(config, omega), jv.make_params(1e-12, dt, ndim=3), steps, 1)
    I0 = np.asarray(diagnostics.impulse(g, omega))
    total = max(float(jnp.abs(w.sum(axis=(1, 2, 3))).max()) * g.cell_volume / (peak * volume) for w in traj.omega)
    change = max(np.abs(np.asarray(diagnostics.impulse(g, w)) - I0).max() / np.abs(I0).max() for w in traj.omega)
    return total, change


def test_the_conservative_step_keeps_the_sum_and_the_impulse():
    """A ring a/R 0.3, a/h 1.5 (24 x 24 x 17), 12 steps of 0.01: conservative, from the lattice-solenoidal ring, node
    sum within 1e-15 of max|omega| x volume and impulse within 1e-8 (measured 8.6e-18 and 6.1e-10); the default step
    misses both by orders of magnitude (``test_the_default_step_does_not``, slow)."""
    g = _grid()
    cons = jv.Config(g, poisson_sigma=1.0, conservative=True)
    total, change = _history(cons, jnp.asarray(vortex_ring.ring_vorticity(g, 0.3, solenoidal=True)))
    print("conservative", total, change)
    assert total < 1e-15 and change < 1e-8


@pytest.mark.slow
def test_the_default_step_does_not():
    """The same ring and steps with the default step (box reprojection) from the sampled ring: node sum and impulse
    above 1e-13 and 1e-6 (measured 6.4e-12 and 5.1e-6; from the lattice-solenoidal ring 1.7e-10 and 5.7e-6), so the
    thresholds above separate the two steps."""
    g = _grid()
    default = jv.Config(g, poisson_sigma=1.0)
    total, change = _history(default, jnp.asarray(vortex_ring.ring_vorticity(g, 0.3)))
    print("default", total, change)
    assert total > 1e-13 and change > 1e-6


def _objective(steps=2):
    g = jv.Grid((16, 16, 14), (-1.6, -1.6, -1.4), (1.6, 1.6, 1.4), "unbounded")
    cfg = jv.Config(g, poisson_sigma=1.0, conservative=True)
    x, y, z = (jnp.asarray(c) for c in g.mesh())
    r = jnp.sqrt(x**2 + y**2 + 1e-12)
    weight = jnp.stack([jnp.cos(x + 0.3) * jnp.exp(-z**2), jnp.sin(y) * jnp.exp(-x**2), jnp.cos(z - x)])

    def J(p):
        R, a, nu = p
        B = jnp.pad(jnp.exp(-z**2 / a**2) * 0.5 * erfc((r - R) / a) / (jnp.sqrt(jnp.pi) * a), 1)
        w = jnp.stack([(B[1:-1, 2:, 1:-1] - B[1:-1, :-2, 1:-1]) / (2 * g.h),
                       -(B[2:, 1:-1, 1:-1] - B[:-2, 1:-1, 1:-1]) / (2 * g.h), 0 * x])
        final, _ = jv.simulate(cfg, jv.init_state(cfg, w), jv.make_params(nu, 0.05, ndim=3), steps, on_failure="flag")
        return jnp.sum(weight * final.omega) * g.cell_volume

    return J


@pytest.mark.parametrize("forward", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_gradients_through_the_conservative_step_match_central_differences(forward):
    """d J / d(R, a, nu) of a conservative step (the compact projection's conjugate gradients differentiated
    implicitly), reverse mode (forward mode: slow), against central differences of step 1e-6 to 1e-6 relative."""
    J = _objective(1)
    p = jnp.asarray([0.8, 0.3, 0.01])
    Jj = jax.jit(J)
    if forward:
        jvp = jax.jit(lambda p, d: jax.jvp(J, (p,), (d,))[1])
        grad = jnp.stack([jvp(p, e) for e in jnp.eye(3)])
    else:
        grad = jax.jit(jax.grad(J))(p)
    for d in (jnp.asarray([1.0, 0, 0]), jnp.asarray([0, 1.0, 0]), jnp.asarray([0, 0, 1.0])):
        s = 1e-6 * float(jnp.max(jnp.abs(p)))
        fd = float((Jj(p + s * d) - Jj(p - s * d)) / (2 * s))
        scale = max(abs(fd), 1e-3 * float(jnp.max(jnp.abs(grad))))
        assert abs(float(jnp.dot(grad, d)) - fd) < 1e-6 * scale, (d, float(jnp.dot(grad, d)), fd)
    assert float(jnp.min(jnp.abs(grad))) > 0


@pytest.mark.parametrize("kwargs, match", [
    ({"advection": "tensor"}, "dimension-split"),
    ({"reproject_every": 2}, "reprojects every step"),
    ({"stretching": "classical"}, "stretching='classical'"),
    ({"reprojection": "box"}, "reprojection='box'"),
    ({"conservative": 1}, "expected True or False"),
])
def test_conservative_configuration_errors(kwargs, match):
    g = jv.Grid((16, 16, 16), 0.0, 1.0, "unbounded")
    with pytest.raises(ValueError, match=match):
        jv.Config(g, **{"conservative": True, **kwargs})


def test_conservative_is_refused_off_unbounded_3d():
    for g in (jv.Grid((16, 16, 16), 0.0, 1.0, "periodic"), jv.Grid((16, 16), 0.0, 1.0, "unbounded"),
              jv.Grid((16, 16, 16), 0.0, 1.0, ("unbounded", "unbounded", "periodic"))):
        with pytest.raises(ValueError, match="unbounded 3-D"):
            jv.Config(g, conservative=True)
    with pytest.raises(ValueError, match="reprojection='compact'"):
        jv.Config(jv.Grid((16, 16, 16), 0.0, 1.0, ("unbounded", "unbounded", "periodic")), reprojection="compact")
