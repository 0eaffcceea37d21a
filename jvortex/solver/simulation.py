r"""Rollouts: the step in nested ``lax.scan`` blocks, with saves, checkpointing and truncation.

:func:`make_simulate` returns the pure ``run(state, params) -> (state, Trajectory)`` over a fixed
number of steps; :func:`simulate` jits and caches it per configuration, with the configuration's
large constants passed as arguments of the compiled program (:func:`~jvortex.solver.config.constants`).
A failure recorded by a step (:mod:`jvortex.solver.errors`) raises :class:`~jvortex.solver.errors.SimulationError`
at the end of the rollout, with the step, time and Lagrangian CFL at which it happened.

On a periodic grid without bodies the rollout keeps the vorticity as its transform between steps
and makes the field only where it is saved: the closing half-diffusion of one step and the opening
one of the next share one transform, and a 2-D RK2 step costs 7 real FFTs.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp

from jvortex.core import spectral
from jvortex.core.diagnostics import impulse, make_diagnostics
from jvortex.core.pytrees import pytree_dataclass
from jvortex.solver import errors
from jvortex.solver.checkpointing import block_sizes, checkpoint_plan
from jvortex.solver.config import Config, Params, constants, make_operators
from jvortex.solver.state import EDGE_LAYERS, MIN_POINTS_ACROSS, State
from jvortex.solver.step import make_step_with_spectrum

__all__ = ["Trajectory", "make_simulate", "simulate", "check_run_start"]



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """What :func:`simulate` saves.

    ``t``, ``omega`` and ``diagnostics`` every ``save_every`` steps (leading
    axis: save index); ``history`` every step (leading axis: step): ``t``
    (after the step), ``force`` and ``torque`` per body (at ``t - dt``, see
    :class:`~jvortex.solver.state.State`), every body's ``position``, ``orientation``, ``velocity`` and
    ``angular_velocity``, and ``impulse``, the vortical impulse including what the
    outflow removed (:func:`jvortex.core.diagnostics.impulse_force`).
    """

    t: Any
    omega: Any
    diagnostics: Any
    history: Any = None


def check_run_start(config: Config, state: State, params: Params) -> State:
    """``state`` with a failure recorded if a body is unresolved or reaches the box edge at the run's start.

    The run-time twin of :func:`~jvortex.solver.state.check_bodies` for shapes that are traced (under
    ``grad`` of a shape parameter the concrete check cannot run): at least ``MIN_POINTS_ACROSS``
    points across (twice the largest level-set value over h) and no mask within ``EDGE_LAYERS`` nodes
    of an unbounded edge. Like that check it applies to the initial state (``state.step == 0``): a run
    that continues a state (the runner's later chunks) is not held to a grid-sampled size at poses
    where the node values happen to fall short of the inscribed radius.
    """
    bodies = tuple(params.bodies)
    if not bodies or state.omega is None:
        return state
    grid = config.grid
    ops = make_operators(config)
    f = ops.body_fields(bodies, state.poses, state.t, state.omega.dtype)
    failure = state.failure
    initial = state.step == 0
    support = (config.mask_shift - 1) * config.smoothing * grid.h
    k = EDGE_LAYERS
    for i in range(len(bodies)):
        phi = f.phi[i]
        across = 2 * jnp.max(phi) / grid.h
        code = jnp.where(initial & (across < MIN_POINTS_ACROSS * (1 - 1e-6)), errors.UNRESOLVED, errors.OK)
        code = code.astype(jnp.int32)
        failure = errors.record_body(failure, code, i, across, state.step, state.t)
        edges = [jnp.max(jnp.concatenate([jnp.moveaxis(phi, a, 0)[:k].ravel(), jnp.moveaxis(phi, a, 0)[-k:].ravel()]))
                 for a in range(grid.ndim) if not grid.periodic[a]]
        if edges:
            edge = jnp.max(jnp.stack(edges))
            code = jnp.where(initial & (edge > support), errors.AT_EDGE, errors.OK).astype(jnp.int32)
            failure = errors.record_body(failure, code, i, edge, state.step, state.t)
    return dataclasses.replace(state, failure=failure)


def make_simulate(config: Config, n_steps: int, save_every: int | None = None, *, save_fields: bool = True,
                  checkpoint=None, truncate: int | None = None, on_failure: str = "raise", consts=None):
    r"""Return the pure ``run(state, params) -> (state, Trajectory)`` over ``n_steps`` steps.

    The loop is a nest of ``lax.scan``s over blocks of steps: the block
    lengths are ``save_every`` (diagnostics, :mod:`jvortex.core.diagnostics`, and
    the saved fields at the end of each), the checkpoint segments and the
    truncation window, sorted; each block is a scan over blocks of the next
    smaller length, the innermost a scan over steps.

    Args:
      checkpoint: what reverse mode recomputes instead of storing
        (:class:`~jvortex.solver.checkpointing.Checkpointing`, which also gives the memory model):

        * ``None`` / ``False`` (default): nothing; reverse mode stores every
          step's residuals (memory :math:`\propto` ``n_steps``);
        * ``True``: each save segment of ``save_every`` steps (as in earlier
          versions);
        * an ``int`` :math:`s`: segments of :math:`s` steps (``1``: every step);
          stored: :math:`T/s` states plus one segment's residuals;
        * ``"nested"``: two checkpointed levels chosen by
          :meth:`~jvortex.solver.checkpointing.Checkpointing.nested` (:math:`O(\sqrt T)` states);
        * ``"binomial"``: every level of a recursive splitting of ``n_steps``
          by its prime factors (recursive bisection when ``n_steps`` is a power of two);
        * a tuple of ints or a ``Checkpointing``: explicit segment lengths, innermost first.

        Checkpointing changes only what is stored: values and gradients are
        those of the plain loop (to round-off, ``tests/solver/test_checkpoint.py``).
        Recommended for long rollouts: ``checkpoint=1``. On the 256^2
        cylinder wake (float32; ``jvortex bench grad-memory``, ``grad-cost``)
        the 2,000-step gradient then needs 557 MiB of temporaries (1.35 GiB
        peak RSS for the whole process) against 47 GiB without
        checkpointing, and ``value_and_grad`` costs 3.9 forward evaluations
        (T = 100; 3.8 without checkpointing); ``"nested"`` needs 80 MiB at
        4.7.
      truncate: ``K`` for truncated backpropagation through time: the
        gradient is cut (``stop_gradient`` on the whole state) at ``K``,
        ``2K``, ... steps after the start, so a derivative sees only the steps
        since the last cut (the parameters still act on every step). The
        values are unchanged; ``None`` (default) cuts nothing.
      on_failure: ``"raise"`` (default): a stencil overflow or non-finite values in any step, or a
        traced body that the grid does not resolve, raise :class:`~jvortex.solver.errors.SimulationError`
        at run time, inside ``jit``, ``vmap`` and ``grad`` too (:mod:`jvortex.solver.errors`);
        ``"flag"``: only record it in ``state.failure`` (``state.failed``).
      consts: the configuration's large constants as traced arguments
        (:func:`~jvortex.solver.config.constants`; :func:`simulate` passes them).

    Raises:
      ValueError: for ``n_steps < 1``, and for block lengths that do not nest:
        ``save_every``, every checkpoint segment and ``truncate`` must divide
        ``n_steps`` and, of any two of them, the smaller must divide the larger.
        There is no remainder segment: the error names the lengths and the
        nearest lengths that divide ``n_steps``.
    """
    plan = checkpoint_plan(n_steps, save_every, checkpoint, truncate)  # checks n_steps, save_every too
    if on_failure not in errors.ON_FAILURE:
        raise ValueError(f"on_failure={on_failure!r}: allowed values are {errors.ON_FAILURE}")
    n_steps = int(n_steps)
    save_every = n_steps if save_every is None else int(save_every)
    if truncate is not None:
        truncate = int(truncate)
    sizes = block_sizes(n_steps, save_every, plan.segments, truncate)
    ckpt = set(plan.segments)
    step = make_step_with_spectrum(config, consts)
    ops = make_operators(config, consts)
    diagnostics = make_diagnostics(config.grid, ops.velocity, green=ops.green)
    grid = config.grid
    periodic = grid.all_periodic

    def one_step(carry, params, fused):
        s, spec = step(carry[0], params, carry[1])
        imp = spectral.impulse(grid, spec) if fused and grid.ndim == 2 else impulse(grid, s.omega)
        record = {"t": s.t, "force": s.forces, "torque": s.torques, "impulse": imp + s.impulse_sink,
                  "position": s.poses.position, "orientation": s.poses.orientation,
                  "velocity": s.poses.velocity, "angular_velocity": s.poses.angular_velocity}
        if fused:  # keep the transform only: the field of this step is not needed
            s = dataclasses.replace(s, omega=None)
        return (s, spec if periodic else None), jax.tree_util.tree_map(lambda a: a[None], record)

    def flatten(tree):
        return jax.tree_util.tree_map(lambda a: a.reshape((a.shape[0] * a.shape[1],) + a.shape[2:]), tree)

    def cut(c, start):
        # stop the gradient at a window's start, except at the run's start (the initial state keeps its gradient)
        keep = c[0].step == start
        return jax.tree_util.tree_map(lambda x: jnp.where(keep, x, jax.lax.stop_gradient(x)), c)

    def field(c):
        s, spec = c
        return s.omega if s.omega is not None else spectral.irfft(grid, spec, spec.real.dtype)

    def make_block(i, fused):
        size = sizes[i]
        inner = make_block(i - 1, fused) if i else None
        reps = size // sizes[i - 1] if i else 1

        def block(c, params, start):
            if truncate is not None and size == truncate:
                c = cut(c, start)
            if inner is None:
                c, hist = one_step(c, params, fused)
                saves = None
            else:
                c, (hist, saves) = jax.lax.scan(lambda cc, _: inner(cc, params, start), c, None, length=reps)
                hist = flatten(hist)
                saves = None if saves is None else flatten(saves)
            if size == save_every:
                w = field(c)
                saves = {"t": c[0].t[None], "omega": w[None] if save_fields else None,
                         "diagnostics": jax.tree_util.tree_map(lambda a: a[None], diagnostics(w, params.dt))}
            return c, (hist, saves)

        if size in ckpt:
            # inside a scan, the recomputation cannot be merged with the forward pass: prevent_cse is not needed
            block = jax.checkpoint(block, prevent_cse=size == n_steps)
        return block

    def run(state: State, params: Params):
        fused = periodic and not params.bodies and config.stages.diffusion is None
        state = check_run_start(config, state, params)
        top = make_block(len(sizes) - 1, fused)
        # on periodic grids the carry holds the transform of the field (a step returns it for the next one)
        c = (dataclasses.replace(state, omega=None) if fused else state,
             spectral.rfft(grid, state.omega) if periodic else None)
        c, (hist, saves) = top(c, params, state.step)
        final = dataclasses.replace(c[0], omega=field(c))
        traj = Trajectory(saves["t"], saves["omega"], saves["diagnostics"], hist)
        if on_failure == "raise":
            final, traj = errors.raise_if_failed((final, traj), final.failure, **_failure_context(config, params))
        return final, traj

    return run


def _failure_context(config, params):
    """What a failure message needs besides the record: the static facts of the grid and the diffusion number
    (for :func:`errors.raise_if_failed` in the program and :func:`errors.describe` on the host)."""
    n_unb = sum(not p for p in config.grid.periodic)
    return {"max_shift": config.max_shift, "unbounded_axes": n_unb, "h": config.grid.h,
            "diffusion_number": params.nu * params.dt / config.grid.h**2 if n_unb else None,
            "min_across": MIN_POINTS_ACROSS, "edge_layers": EDGE_LAYERS}


@functools.lru_cache(maxsize=32)
def _jitted_simulate(config, n_steps, save_every, save_fields, checkpoint, truncate, on_failure):
    def run(state, params, consts):
        return make_simulate(config, n_steps, save_every, save_fields=save_fields, checkpoint=checkpoint,
                             truncate=truncate, on_failure=on_failure, consts=consts)(state, params)

    return jax.jit(run)


def simulate(config: Config, state: State, params: Params, n_steps: int, save_every: int | None = None, *,
             save_fields: bool = True, checkpoint=None, truncate: int | None = None, on_failure: str = "raise"):
    """Run ``n_steps`` steps (jitted, cached per configuration, the constants passed as arguments); see
    :func:`make_simulate`. Blocks until the result is computed.

    Raises:
      SimulationError: for a failure in the run (``on_failure="raise"``).
    """
    n_steps = int(n_steps)
    save_every = None if save_every is None else int(save_every)
    # resolved first: the cache key is the explicit (hashable) plan, and bad input gets make_simulate's errors
    plan = checkpoint_plan(n_steps, save_every, checkpoint, truncate)
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((state, params)))
    # concrete inputs: the run returns its failure record and the check runs here, on the host, so the compiled
    # program holds no host callback (and JAX's persistent compilation cache can keep it); under a trace the
    # check is compiled into the program (errors.raise_if_failed)
    host_check = on_failure == "raise" and not traced
    fn = _jitted_simulate(config, n_steps, save_every, bool(save_fields), plan,
                          None if truncate is None else int(truncate), "flag" if host_check else on_failure)
    with errors.reraise():
        final, traj = jax.block_until_ready(fn(state, params, constants(config, state.omega.dtype)))
    if host_check and bool(final.failed):
        raise errors.SimulationError(errors.describe(final.failure, **_failure_context(config, params)))
    return final, traj
