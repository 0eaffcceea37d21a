"""Ensembles (jvortex.workflows.ensemble): stacking, one vmap call against a loop of single runs, gradients, sharding.

Every run uses the cheapest configuration to compile (linear kernel, Euler,
``max_shift=1``) on a 16^2 periodic grid: the tests check the batching, not
the flow. Compiled runs are cached per configuration and reused.
"""

import functools
import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    EPS32,  # noqa: E402
    ROOT,  # noqa: E402
)

import jvortex as jv
from jvortex.bodies.motions import Free
from jvortex.bodies.shapes import Circle, Ellipse, FourierStar
from jvortex.workflows import ensemble as ens

G16 = jv.Grid((16, 16), 0.0, 2 * math.pi)
CFG = jv.Config(G16, kernel="linear", scheme="euler", max_shift=1)
CENTRE = jnp.array([math.pi, math.pi])
N_STEPS, SAVE_EVERY = 2, 1


@functools.lru_cache(maxsize=None)
def single_run(n_steps=N_STEPS, save_fields=True):
    return jax.jit(jv.make_simulate(CFG, n_steps, SAVE_EVERY, save_fields=save_fields))


@functools.lru_cache(maxsize=None)
def ensemble_run(n_steps=N_STEPS, save_fields=True):
    return ens.make_ensemble(CFG, n_steps, SAVE_EVERY, save_fields=save_fields)


def field(seed, scale=1.0):
    x, y = G16.mesh()
    r = np.random.default_rng(seed).uniform(0.5, 1.5, 2)
    return jnp.asarray(scale * (np.sin(x + r[0]) * np.sin(y) + 0.3 * np.cos(2 * y + r[1])))


def circle_params(nu, radius, lam=1e8):
    body = jv.Body(Circle(jnp.asarray(radius)), jv.Fixed(CENTRE))
    return jv.make_params(nu, 0.1, (1.0, 0.0), lam=lam, bodies=(body,))


def assert_trees_close(a, b, rtol=1e-11):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape
        if x.dtype.kind in "biu":
            np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * max(1.0, float(np.max(np.abs(y), initial=0))))


# ----------------------------------------------------------------------------- stacking (no compilation)


def test_stack_and_unstack_roundtrip():
    plist = [circle_params(nu, r) for nu, r in [(0.01, 1.7), (0.02, 1.8), (0.05, 1.9)]]
    p = ens.stack_params(plist)
    assert p.nu.shape == (3,) and p.u_inf.shape == (3, 2) and p.bodies[0].shape.radius.shape == (3,)
    assert ens.n_members(p) == 3
    back = ens.unstack(p, 1)
    assert isinstance(back.bodies[0].shape, Circle)
    f = lambda v: float(jnp.asarray(v))  # noqa: E731  (v in the default precision: unstacking returns it exactly)
    assert float(back.bodies[0].shape.radius) == f(1.8) and float(back.nu) == f(0.02)
    assert [float(q.nu) for q in ens.unstack(p)] == [f(0.01), f(0.02), f(0.05)]
    assert float(ens.unstack(p, -1).nu) == f(0.05)
    # densities of free bodies stack like any other leaf
    free = [jv.make_params(0.01, 0.1, bodies=(jv.Body(Circle(jnp.asarray(0.5)), Free(jnp.zeros(2), density=rho)),))
            for rho in (1.2, 1.5)]
    np.testing.assert_allclose(ens.stack_params(free).bodies[0].motion.density, [1.2, 1.5])


def test_stack_names_first_member_and_field_that_differ():
    a = circle_params(0.01, 1.7)
    with pytest.raises(ValueError, match=r"params_list\[2\]\.bodies\[0\]\.shape has Ellipse instead of Circle"):
        ens.stack_params([a, a, jv.make_params(0.01, 0.1, (1.0, 0.0), bodies=(
            jv.Body(Ellipse(jnp.asarray(1.8), jnp.asarray(1.6)), jv.Fixed(CENTRE)),))])
    two = jv.make_params(0.01, 0.1, (1.0, 0.0), bodies=a.bodies * 2)
    with pytest.raises(ValueError, match=r"params_list\[1\]\.bodies has 2 entries instead of 1"):
        ens.stack_params([a, two])
    star = lambda k, n=64: jv.make_params(0.01, 0.1, (1.0, 0.0), bodies=(  # noqa: E731
        jv.Body(FourierStar(1.8, [0.02] * k, [0.0] * k, n_samples=n), jv.Fixed(CENTRE)),))
    with pytest.raises(ValueError, match=r"params_list\[1\]\.bodies\[0\]\.shape\.a has shape \(3,\) instead of \(2,\)"):
        ens.stack_params([star(2), star(3)])
    with pytest.raises(ValueError, match=r"params_list\[1\]\.bodies\[0\]\.shape has static .*128.* instead of .*64"):
        ens.stack_params([star(2), star(2, 128)])
    s16 = jv.init_state(CFG, field(0))
    s8 = jv.init_state(jv.Config(jv.Grid((8, 8), 0.0, 1.0), kernel="linear"), jnp.zeros((8, 8)))
    with pytest.raises(ValueError, match=r"states\[1\]\.omega has shape \(8, 8\) instead of \(16, 16\)"):
        ens.stack_states([s16, s8])
    with pytest.raises(ValueError, match=r"states\[1\]=Params"):
        ens.stack_states([s16, a])
    with pytest.raises(ValueError, match="empty"):
        ens.stack([])


def test_unstack_and_run_reject_bad_input():
    p = ens.stack_params([circle_params(0.01, 1.7), circle_params(0.02, 1.8)])
    with pytest.raises(ValueError, match=r"i=2: .*\[-2, 2\)"):
        ens.unstack(p, 2)
    with pytest.raises(ValueError, match="is a scalar"):
        ens.n_members(circle_params(0.01, 1.7))
    s = jv.init_state(CFG, field(0), bodies=circle_params(0.01, 1.7).bodies)
    run = ens.make_ensemble(CFG, 1, jit=False)
    with pytest.raises(ValueError, match="neither states nor params is batched"):
        run(s, circle_params(0.01, 1.7))
    three = ens.stack_states([s, s, s])
    with pytest.raises(ValueError, match="states have 3 members but params have 2"):
        run(three, p)
    # partial batching by hand without in_axes: the unbatched leaf is named
    partial = jv.Params(jnp.array([0.01, 0.02]), jnp.asarray(0.1), jnp.zeros(2))
    with pytest.raises(ValueError, match=r"params\.dt is a scalar but is batched"):
        run(jv.init_state(CFG, field(0)), partial)
    with pytest.raises(ValueError, match="in_axes="):
        ens.make_ensemble(CFG, 1, in_axes=0)
    with pytest.raises(ValueError, match=r"in_axes for states: 1"):
        ens.make_ensemble(CFG, 1, in_axes=(1, None), jit=False)(three, p)
    mesh = jax.make_mesh((1,), ("members",))
    with pytest.raises(ValueError, match="axis_name='batch'"):
        ens.make_ensemble(CFG, 1, mesh=mesh, axis_name="batch")


# ----------------------------------------------------------------------------- runs


def test_shape_ensemble_equals_loop_of_single_runs():
    """FourierStar bodies of different radii and coefficients, different nu, lambda, U_inf and initial fields."""
    members = [(0.02, 1e8, (1.0, 0.0), 1.80, [0.03, 0.0], [0.0, 0.01], 1.0),
               (0.05, 1e7, (0.8, 0.2), 1.85, [0.0, 0.02], [0.02, 0.0], 0.5),
               (0.10, 1e6, (0.5, -0.3), 1.90, [-0.02, 0.01], [0.01, 0.01], 2.0)]
    plist, slist = [], []
    for i, (nu, lam, u, r0, a, b, scale) in enumerate(members):
        body = jv.Body(FourierStar(r0, a, b, n_samples=64), jv.Fixed(CENTRE))
        plist.append(jv.make_params(nu, 0.1, u, lam=lam, bodies=(body,)))
        slist.append(jv.init_state(CFG, field(i, scale), bodies=(body,)))
    final, traj = ensemble_run()(ens.stack_states(slist), ens.stack_params(plist))
    assert final.omega.shape == (3, 16, 16) and traj.omega.shape == (3, N_STEPS, 16, 16)
    assert traj.history["force"].shape == (3, N_STEPS, 1, 2)
    singles = [single_run()(s, p) for s, p in zip(slist, plist)]
    for i, out in enumerate(singles):
        assert_trees_close(ens.unstack((final, traj), i), out)
    # the members really differ, so the comparison can tell them apart
    f = np.asarray(traj.history["force"][:, -1, 0])
    assert np.min([np.linalg.norm(f[i] - f[j]) for i in range(3) for j in range(i)]) > 1e-3 * np.abs(f).max()


@pytest.mark.slow  # 19 s; the ensemble's forward equalities run by default
def test_gradient_of_ensemble_is_stack_of_member_gradients():
    """d(sum_i J_i)/d(params) over one ensemble run = each member's own gradient (shared initial state).

    One step (a scan of length 1 compiles in about half the time of two): the gradient still passes through
    the penalization, the body's level set, diffusion, transport and remeshing.
    """
    plist = [circle_params(nu, r, lam) for nu, r, lam in [(0.02, 1.7, 1e8), (0.05, 1.85, 1e3)]]
    state = jv.init_state(CFG, field(3), bodies=plist[0].bodies)

    def objective(final):  # drag on the body and enstrophy: (B,) or scalar
        return final.forces[..., 0, 0] + 0.1 * jnp.sum(final.omega**2, axis=(-2, -1))

    run, run1 = ensemble_run(1, False), single_run(1, False)
    g = jax.jit(jax.grad(lambda P: jnp.sum(objective(run(state, P)[0]))))(ens.stack_params(plist))
    g1 = jax.jit(jax.grad(lambda p: objective(run1(state, p)[0])))
    expected = ens.stack_params([g1(p) for p in plist])
    # float32: the batched reverse pass sums in another order than the single one (measured: 1 ulp)
    assert_trees_close(g, expected, rtol=16 * EPS32)
    gr = np.asarray(g.bodies[0].shape.radius)
    assert np.all(np.isfinite(gr)) and np.all(gr != 0) and abs(gr[0] - gr[1]) > 1e-6 * np.abs(gr).max()


SHARDED = r"""
import json, math, jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import jvortex as jv
from jvortex.workflows import ensemble as ens
assert jax.device_count() == 4, jax.devices()
cfg = jv.Config(jv.Grid((16, 16), 0.0, 2 * math.pi), kernel="linear", scheme="euler", max_shift=1)
x, y = cfg.grid.mesh()
states = ens.stack_states([jv.init_state(cfg, jnp.asarray(np.sin(x + 0.3 * i) * np.sin(y) * (1 + 0.2 * i)))
                           for i in range(8)])
params = jv.Params(jnp.linspace(0.01, 0.08, 8), jnp.asarray(0.1), jnp.asarray([1.0, 0.5]))
axes = (0, jv.Params(0, None, None, None, None, None))      # nu per member, the rest shared
mesh = jax.make_mesh((4,), ("members",))
ref = ens.make_ensemble(cfg, 2, 1, in_axes=axes)(states, params)
out = ens.make_ensemble(cfg, 2, 1, in_axes=axes, mesh=mesh)(states, params)
diff = max(float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float)), initial=0.0))
           for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(out)))
chunked = ens.make_ensemble(cfg, 2, 1, in_axes=axes, batch_size=3)(states, params)   # lax.map: chunks 3, 3, 2
diff_chunked = max(float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float)), initial=0.0))
                   for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(chunked)))
both = ens.make_ensemble(cfg, 2, 1, in_axes=axes, mesh=mesh, batch_size=1)(states, params)  # shard_map of lax.map
diff_both = max(float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float)), initial=0.0))
                for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(both)))
scale = float(jnp.max(jnp.abs(ref[0].omega)))
spread = float(jnp.max(jnp.abs(ref[0].omega[0] - ref[0].omega[7])))
try:
    six = jax.tree.map(lambda a: a[:6], states)
    ens.make_ensemble(cfg, 2, 1, in_axes=axes, mesh=mesh)(six, jv.Params(params.nu[:6], params.dt, params.u_inf))
    error = None
except ValueError as e:
    error = str(e)
print(json.dumps({"diff": diff, "diff_chunked": diff_chunked, "diff_both": diff_both, "scale": scale, "spread": spread,
                  "devices": len(out[0].omega.sharding.device_set), "error": error}))
"""


def test_sharded_run_on_4_cpu_devices_equals_vmap_run():
    """shard_map over 4 virtual CPU devices (a fresh process: the flag must precede jax's start), batch_size, both."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu",
               PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["devices"] == 4
    assert res["spread"] > 1e-2 * res["scale"]  # the members differ
    assert res["diff"] <= 1e-12 * res["scale"], res
    assert res["diff_chunked"] <= 1e-12 * res["scale"], res  # make_ensemble(batch_size=3): the same members
    assert res["diff_both"] <= 1e-12 * res["scale"], res  # mesh= and batch_size= together
    assert res["error"] is not None and "B=6" in res["error"] and "4 devices" in res["error"], res
