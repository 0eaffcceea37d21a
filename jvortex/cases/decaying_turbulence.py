"""Decaying 2-D turbulence on the periodic box, against jax-cfd (draft)."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

import jvortex as jv
from jvortex.interop import filtered_vorticity, spectral_resample, to_jax_cfd_grid


def make_grid(n: int):
    return jv.Grid((n, n), 0.0, 2 * math.pi, "periodic")


def initial_vorticity(n, seed=0, max_velocity=7.0, peak_wavenumber=4.0):
    return np.asarray(filtered_vorticity(make_grid(n), seed, max_velocity, peak_wavenumber))


def jaxcfd_dt(n, nu, max_velocity=7.0, courant=0.5):
    import jax_cfd.base as cfd

    return float(cfd.equations.stable_time_step(max_velocity, courant, nu, to_jax_cfd_grid(make_grid(n))))


_CFD_CACHE = {}


def _cfd_runner(n, nu, dt, n_steps):
    key = (n, float(nu), float(dt), int(n_steps))
    if key not in _CFD_CACHE:
        from jax_cfd.base import funcutils
        from jax_cfd.spectral import equations, time_stepping

        eq = equations.NavierStokes2D(nu, to_jax_cfd_grid(make_grid(n)), smooth=True)
        step = time_stepping.crank_nicolson_rk4(eq, dt)
        run = funcutils.repeated(step, n_steps)
        _CFD_CACHE[key] = jax.jit(lambda w: jnp.fft.irfftn(run(jnp.fft.rfftn(w)), s=(n, n)))
    return _CFD_CACHE[key]


def run_jaxcfd(omega0, nu, t_end, dt=None, max_velocity=7.0, courant=0.5):
    n = omega0.shape[0]
    dt_max = jaxcfd_dt(n, nu, max_velocity, courant) if dt is None else float(dt)
    n_steps = max(1, math.ceil(t_end / dt_max - 1e-9))
    dt = t_end / n_steps
    f = _cfd_runner(n, nu, dt, n_steps)
    w = jnp.asarray(omega0, jnp.float32)
    jax.block_until_ready(f(w))
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(w))
    return np.asarray(out), {"dt": dt, "n_steps": n_steps, "wall_s": time.perf_counter() - t0}


def run_jvortex(omega0, nu, t_end, kernel="lambda42", cfl=0.5, remesh="stencil", max_shift=2, scheme="rk2",
                dt=None):
    n = omega0.shape[0]
    cfg = jv.Config(make_grid(n), kernel=kernel, scheme=scheme, remesh=remesh, max_shift=max_shift)
    w = jnp.asarray(omega0, jnp.float32)
    lim = jv.dt_limits(cfg, w, nu, cfl=cfl)
    dt_max = min(lim.values()) if dt is None else float(dt)
    n_steps = max(1, math.ceil(t_end / dt_max - 1e-9))
    dt = t_end / n_steps
    st = jv.init_state(cfg, w)
    p = jv.make_params(nu, dt)
    jax.block_until_ready(jv.simulate(cfg, st, p, n_steps, save_fields=False))
    t0 = time.perf_counter()
    out, _ = jax.block_until_ready(jv.simulate(cfg, st, p, n_steps, save_fields=False))
    wall = time.perf_counter() - t0
    return np.asarray(out.omega), {"dt": dt, "n_steps": n_steps, "wall_s": wall, "overflow": bool(out.overflow),
                                   "limits": lim}


def rel_l2(a, ref):
    return float(np.linalg.norm(a - ref) / np.linalg.norm(ref))
