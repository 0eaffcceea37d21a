"""Quick start: a Taylor-Green vortex, then jit, vmap and grad through the solver.

    python examples/quickstart.py
"""

import math

import jax
import jax.numpy as jnp
import numpy as np

import jvortex as jv

# 1. a periodic grid and the exact Taylor-Green vorticity
grid = jv.Grid((32, 32), lower=0.0, upper=2 * math.pi, boundary="periodic")
X, Y = grid.mesh()
omega0 = jnp.asarray(2 * np.sin(X) * np.sin(Y), jnp.float32)

# 2. static config, differentiable params, initial state
config = jv.Config(grid, kernel="lambda42", scheme="rk2")
params = jv.make_params(nu=0.05, dt=0.1)
state = jv.init_state(config, omega0)

# 3. ten steps under lax.scan, diagnostics every 5 steps
final, traj = jv.simulate(config, state, params, n_steps=10, save_every=5)
exact = omega0 * jnp.exp(-2 * 0.05 * final.t)
err = float(jnp.linalg.norm(final.omega - exact) / jnp.linalg.norm(exact))
print(f"t = {float(final.t):.2f}, relative L2 error vs exact: {err:.2e}")
print("enstrophy at the saves:", np.asarray(traj.diagnostics["enstrophy"]))

# 4. vmap: an ensemble of viscosities in one call
step = jax.jit(jax.vmap(jv.make_step(config), in_axes=(None, jv.Params(0, None, None))))
batch = jv.Params(jnp.asarray([0.01, 0.05, 0.1], jnp.float32), params.dt, params.u_inf)
print("max |omega| per member after one step:", np.asarray(jnp.max(jnp.abs(step(state, batch).omega), axis=(1, 2))))


# 5. grad: d(enstrophy after 5 steps) / d(viscosity)
run5 = jv.make_simulate(config, n_steps=5, save_fields=False)


def enstrophy_after(nu):
    _, tr = run5(state, jv.Params(nu, params.dt, params.u_inf))
    return tr.diagnostics["enstrophy"][-1]


g = jax.jit(jax.grad(enstrophy_after))(jnp.float32(0.05))
print(f"d enstrophy / d nu = {float(g):.4f}")
