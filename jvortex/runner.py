"""Host-side driver: run a :class:`~jvortex.cases.base.Setup` in jitted chunks.

Between chunks (``save_every`` steps, one ``lax.scan``) the driver appends the
snapshot and diagnostics to the HDF5 file (flushed), updates the progress
bar, and checks the run: a non-finite field or a stencil overflow stops it
with a :class:`SimulationError` that names the step, the time and the
Lagrangian CFL number. What was written before stays in the file.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .diagnostics import make_diagnostics
from .solver import _operators, make_simulate, make_step

__all__ = ["SimulationError", "run_setup"]


class SimulationError(RuntimeError):
    """A run that cannot go on (non-finite values, stencil overflow)."""


def _first_bad_step(config, state, params, n, max_lcfl):
    """Replay up to ``n`` steps from ``state`` to find the first one that goes wrong.

    Returns ``(step, t, lagrangian_cfl_after, finite, overflow)`` or ``None``.
    """
    step = jax.jit(make_step(config))
    diag = jax.jit(make_diagnostics(config.grid, _operators(config)[0]))
    prev = state
    for _ in range(n):
        new = step(prev, params)
        finite = bool(jnp.all(jnp.isfinite(new.omega)))
        lcfl = float(diag(new.omega, params.dt)["lagrangian_cfl"]) if finite else float("nan")
        if not finite or bool(new.overflow) or lcfl > max_lcfl:
            return int(new.step), float(new.t), lcfl, finite, bool(new.overflow)
        prev = new
    return None


def _diffusion_number(config, params):
    """``nu dt / h^2`` when some axis uses explicit finite-difference diffusion, else ``None``."""
    if config.grid.all_periodic:
        return None
    return float(params.nu) * float(params.dt) / config.grid.h**2


def _raise(config, params, start, every, max_lcfl, end_state):
    bad = _first_bad_step(config, start, params, every, max_lcfl)
    if bad is None:  # the chunk's end state is bad but no single step was: report the chunk end
        bad = (int(end_state.step), float(end_state.t), float("nan"), bool(jnp.all(jnp.isfinite(end_state.omega))),
               bool(end_state.overflow))
    k, t, lcfl, finite, overflow = bad
    kept = "Snapshots up to the last completed chunk were kept."
    if overflow:
        raise SimulationError(
            f"particles moved further than max_shift={config.max_shift} cells at step {k} (t = {t:.6g}, "
            f"Lagrangian CFL {lcfl:.3g}); reduce dt (jvortex.dt_limits), raise max_shift, or use "
            f"remesh='scatter'. {kept}"
        )
    dn = _diffusion_number(config, params)
    n_unb = sum(not p for p in config.grid.periodic)
    diff = "" if dn is None else (f"; the diffusion number nu*dt/h^2 is {dn:.3g} (explicit diffusion on "
                                  f"{n_unb} unbounded axes is stable up to {1 / n_unb:.3g})")
    what = "the vorticity became non-finite" if not finite else "the run became unstable"
    raise SimulationError(
        f"{what} at step {k} (t = {t:.6g}): the Lagrangian CFL number dt*max|grad u| is {lcfl:.3g} "
        f"(limit {max_lcfl:g}){diff}. Reduce dt (see jvortex.stable_dt). {kept}"
    )


def run_setup(setup, writer=None, progress: bool = True, desc: str = "jvortex", max_steps: int | None = None,
              max_lcfl: float = 10.0):
    """Run ``setup`` to its end; return ``(final_state, history)``.

    ``history`` is a dict of numpy arrays (``t`` and each diagnostic) over
    the saves, plus ``series``: the per-step ``Trajectory.history`` (forces,
    torques, impulse) concatenated. ``writer`` (a :class:`~jvortex.io.RunWriter`) receives every
    chunk as soon as it is computed.

    Raises:
      SimulationError: when the vorticity becomes non-finite, the Lagrangian
        CFL number exceeds ``max_lcfl`` (a run that is blowing up; on
        unbounded grids the vorticity may otherwise be flung out of the box
        and vanish), or particles move beyond the stencil remesher's reach.
    """
    from tqdm.auto import tqdm

    config, state, params = setup.config, setup.state, setup.params
    n_steps = setup.n_steps if max_steps is None else min(setup.n_steps, max_steps)
    every = math.gcd(setup.save_every, n_steps)
    n_chunks = n_steps // every
    chunk = jax.jit(make_simulate(config, every, every, save_fields=True))
    history = {"t": []}
    series = []
    bar = tqdm(total=n_steps, desc=desc, unit="step", disable=not progress, dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        for _ in range(n_chunks):
            start = state
            state, traj = chunk(state, params)
            jax.block_until_ready(state.omega)
            finite = bool(jnp.all(jnp.isfinite(state.omega)))
            lcfl_end = float(traj.diagnostics["lagrangian_cfl"][-1])
            if not finite or bool(state.overflow) or not lcfl_end <= max_lcfl:
                _raise(config, params, start, every, max_lcfl, state)
            diags = {k: np.asarray(v) for k, v in traj.diagnostics.items()}
            history["t"].append(np.asarray(traj.t))
            for k, v in diags.items():
                history.setdefault(k, []).append(v)
            series.append({k: np.asarray(v) for k, v in traj.history.items()})
            if writer is not None:
                writer.append(traj.t, [int(state.step)], traj.omega, diags)
                writer.append_series(series[-1])
            bar.update(every)
            bar.set_postfix(t=f"{float(state.t):.3g}", lcfl=f"{float(diags['lagrangian_cfl'][-1]):.2f}")
    finally:
        bar.close()
    history = {k: np.concatenate(v) for k, v in history.items()}
    history["series"] = {k: np.concatenate([s[k] for s in series]) for k in series[0]} if series else {}
    history["wall_time"] = time.perf_counter() - t0
    return state, history
