"""Host-side driver: run a :class:`~jvortex.app.cases.base.Setup` in jitted chunks.

Between chunks (``save_every`` steps, one ``lax.scan``) the driver appends the
snapshot, the per-step series and the state to the HDF5 run file
(:class:`~jvortex.app.io.RunWriter`, crash-safe), updates the progress bar (time,
steps per second, ETA, the drag coefficient and the Lagrangian CFL number),
and checks the run: a non-finite field or a stencil overflow stops it with a
:class:`SimulationError` that names the step, the time and the Lagrangian CFL
number. What was written before stays in the file, and a run resumed from
its last complete chunk (``start=``) reproduces the uninterrupted run bit for
bit, because it makes the same jitted calls on the same state.
"""

from __future__ import annotations

import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.core.diagnostics import make_diagnostics
from jvortex.app.io import BODY_SERIES, state_leaf_name
from jvortex.solver import make_simulate, make_step, operators

__all__ = ["SimulationError", "run_setup", "output_spec", "chunk_rows", "chunking"]


class SimulationError(RuntimeError):
    """A run that cannot go on (non-finite values, stencil overflow)."""


def _first_bad_step(config, state, params, n, max_lcfl):
    """Replay up to ``n`` steps from ``state`` to find the first one that goes wrong.

    Returns ``(step, t, lagrangian_cfl_after, finite, overflow)`` or ``None``.
    """
    step = jax.jit(make_step(config))
    diag = jax.jit(make_diagnostics(config.grid, operators(config).velocity))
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


def chunking(setup, max_steps: int | None = None) -> tuple[int, int]:
    """``(steps per chunk, number of chunks)``: a chunk ends at every snapshot."""
    n_steps = setup.n_steps if max_steps is None else min(setup.n_steps, max_steps)
    every = math.gcd(setup.save_every, n_steps)
    return every, n_steps // every


def _chunk_fn(config, every):
    """One chunk: ``every`` steps and one snapshot, jitted (cached per configuration and precision)."""
    return _chunk_fn_cached(config, every, bool(jax.config.jax_enable_x64))


@functools.lru_cache(maxsize=16)
def _chunk_fn_cached(config, every, x64):
    """One chunk: ``every`` steps and one snapshot, jitted; cached per (Config, every), so runs of one
    configuration in a process (a resume, a notebook, the tests) compile it once."""
    return jax.jit(make_simulate(config, every, every, save_fields=True))


def chunk_rows(config, state, traj, velocity_fn=None, u_inf=None) -> dict:
    """The run-file rows of one chunk (``Trajectory`` of ``every`` steps, one snapshot, the end state)."""
    rows = {"t": np.asarray(traj.t, "f8"), "step": np.asarray([int(state.step)], "i8"), "omega": np.asarray(traj.omega)}
    if velocity_fn is not None:
        rows["velocity"] = np.asarray(velocity_fn(traj.omega, u_inf))
    for k, v in traj.diagnostics.items():
        rows[f"diagnostics/{k}"] = np.asarray(v)
    hist = traj.history
    for k, v in hist.items():
        if k in BODY_SERIES:
            v = np.asarray(v)
            for i in range(v.shape[1]):
                rows[f"bodies/{i}/{k}"] = v[:, i]
        else:
            rows[f"series/{k}"] = np.asarray(v)
    for key, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
        name = state_leaf_name(key)
        if name != "omega":
            rows[f"state/{name}"] = np.asarray(leaf)[None]
    return rows


def _velocity_fn(config):
    return _velocity_fn_cached(config, bool(jax.config.jax_enable_x64))


@functools.lru_cache(maxsize=16)
def _velocity_fn_cached(config, x64):
    velocity = operators(config).velocity

    def f(omega, u_inf):  # omega: (k, ...) snapshots
        u = jax.vmap(velocity)(omega)
        return u + jnp.reshape(u_inf, (1, -1) + (1,) * config.grid.ndim)

    return jax.jit(f)


def output_spec(setup, velocity: bool = False, max_steps: int | None = None) -> dict:
    """``{dataset: (row shape, dtype)}`` of the run file of ``setup`` (no computation: ``jax.eval_shape``)."""
    every, _ = chunking(setup, max_steps)
    state, traj = jax.eval_shape(make_simulate(setup.config, every, every, save_fields=True), setup.state,
                                 setup.params)
    vel = _velocity_fn(setup.config) if velocity else None
    zeros = jax.tree_util.tree_map(lambda a: np.zeros(a.shape, a.dtype), (state, traj))
    if vel is not None:
        vshape = jax.eval_shape(vel, traj.omega, setup.params.u_inf)
        vel_rows = lambda o, u: np.zeros(vshape.shape, vshape.dtype)  # noqa: E731
    else:
        vel_rows = None
    rows = chunk_rows(setup.config, zeros[0], zeros[1], vel_rows, None)
    return {k: (v.shape[1:], v.dtype) for k, v in rows.items()}


def _live(setup, traj, diags):
    """The progress bar's postfix: time, C_D of body 0 (when the case knows its scales), Lagrangian CFL."""
    post = {"t": f"{float(np.asarray(traj.t)[-1]):.4g}"}
    u_ref, length = setup.extras.get("u_ref"), setup.extras.get("length")
    force = np.asarray(traj.history["force"]) if "force" in traj.history else np.zeros((0,))
    if force.ndim == 3 and force.shape[1] and u_ref and length:
        post["C_D"] = f"{float(force[-1, 0, 0]) / (0.5 * u_ref**2 * length):.4f}"
    post["lcfl"] = f"{float(diags['lagrangian_cfl'][-1]):.3f}"
    return post


def run_setup(setup, writer=None, progress: bool = True, desc: str = "jvortex", max_steps: int | None = None,
              max_lcfl: float = 10.0, start=None, velocity: bool = False):
    """Run ``setup`` to its end; return ``(final_state, history)``.

    ``history`` is a dict of numpy arrays (``t`` and each diagnostic) over
    the saves of this call, plus ``series``: the per-step ``Trajectory.history``
    (forces, torques, poses, impulse) concatenated. ``writer`` (a
    :class:`~jvortex.app.io.RunWriter` made with :func:`output_spec`) receives
    every chunk as soon as it is computed. ``start`` is the state to go on
    from (a resumed run: the state after the writer's last complete chunk);
    the run still ends at ``setup.n_steps``.

    Raises:
      SimulationError: when the vorticity becomes non-finite, the Lagrangian
        CFL number exceeds ``max_lcfl`` (a run that is blowing up; on
        unbounded grids the vorticity may otherwise be flung out of the box
        and vanish), or particles move beyond the stencil remesher's reach.
    """
    from tqdm.auto import tqdm

    config, params = setup.config, setup.params
    state = setup.state if start is None else start
    every, n_chunks = chunking(setup, max_steps)
    done = int(state.step) - int(setup.state.step)
    if done % every or done < 0 or done > every * n_chunks:
        raise ValueError(f"start: its step {int(state.step)} is not a chunk boundary of this run "
                         f"(chunks of {every} steps from step {int(setup.state.step)})")
    chunk = _chunk_fn(config, every)
    vel = _velocity_fn(config) if velocity else None
    history = {"t": []}
    series = []
    bar = tqdm(total=every * n_chunks, initial=done, desc=desc, unit="step", disable=not progress,
               dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        for _ in range(done // every, n_chunks):
            prev = state
            state, traj = chunk(state, params)
            jax.block_until_ready(state.omega)
            finite = bool(jnp.all(jnp.isfinite(state.omega)))
            lcfl_end = float(traj.diagnostics["lagrangian_cfl"][-1])
            if not finite or bool(state.overflow) or not lcfl_end <= max_lcfl:
                _raise(config, params, prev, every, max_lcfl, state)
            diags = {k: np.asarray(v) for k, v in traj.diagnostics.items()}
            history["t"].append(np.asarray(traj.t))
            for k, v in diags.items():
                history.setdefault(k, []).append(v)
            series.append({k: np.asarray(v) for k, v in traj.history.items()})
            if writer is not None:
                writer.append(chunk_rows(config, state, traj, vel, params.u_inf))
            bar.set_postfix(_live(setup, traj, diags), refresh=False)
            bar.update(every)
    finally:
        bar.close()
    history = {k: np.concatenate(v) if v else np.zeros((0,)) for k, v in history.items()}
    history["series"] = {k: np.concatenate([s[k] for s in series]) for k in series[0]} if series else {}
    history["wall_time"] = time.perf_counter() - t0
    return state, history
