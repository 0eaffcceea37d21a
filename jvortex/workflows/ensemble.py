r"""Ensembles: many simulations with different parameters as one ``vmap`` call.

An ensemble is B independent runs of the same :class:`~jvortex.solver.Config`
(same grid, kernel, scheme, number of bodies and shape classes) whose array
data differ: viscosity :math:`\nu` (the Reynolds number), free stream
:math:`U_\infty`, penalization :math:`\lambda`, body shapes (radii, Fourier
coefficients, polygon vertices), motions, densities, initial vorticity. Every
array leaf of the :class:`~jvortex.solver.Params` and
:class:`~jvortex.solver.State` pytrees gets a leading *member* axis of length
B; :func:`make_ensemble` maps :func:`jvortex.solver.make_simulate` over it
with ``jax.vmap`` and returns batched final states and
:class:`~jvortex.solver.Trajectory` objects (leading axis: member).

.. code-block:: python

    import jax.numpy as jnp, jvortex as jv
    from jvortex.workflows import ensemble as ens
    from jvortex.bodies.shapes import Circle

    grid = jv.Grid((64, 64), 0.0, 6.283185307179586, "periodic")
    config = jv.Config(grid)
    plist = [jv.make_params(nu, 0.05, (1.0, 0.0), lam=1e8,
                            bodies=(jv.Body(Circle(r), jv.Fixed(jnp.array([3.1, 3.1]))),))
             for nu, r in [(0.01, 0.6), (0.02, 0.7), (0.05, 0.8)]]
    params = ens.stack_params(plist)              # nu: (3,), radius: (3,), u_inf: (3, 2) ...
    state = jv.init_state(config, jnp.zeros(grid.shape), bodies=plist[0].bodies)   # shared
    run = ens.make_ensemble(config, n_steps=20, save_every=10)
    final, traj = run(state, params)              # final.omega: (3, 64, 64)
    traj.history["force"]                         # (3, 20, 1, 2)
    ens.unstack(final, 1)                         # member 1 as an ordinary State

**Batched or shared.** Either argument of ``run(states, params)`` may be
batched (every leaf carries the member axis: build it with :func:`stack`,
:func:`stack_states`, :func:`stack_params`) or shared by all members (an
ordinary single State or Params). By default this is detected from
``states.omega`` (one more axis than ``config.omega_shape``) and ``params.nu``
(one axis instead of a scalar). For partial batching (only some leaves vary)
pass ``in_axes=(state_axes, params_axes)`` as for ``jax.vmap``, e.g.
``in_axes=(None, jv.Params(0, None, None, None, None, None))`` batches only
the viscosity; the axes must be ``0`` or ``None``.

**Gradients.** Members are independent, so ``jax.grad`` of the sum of the
members' objectives with respect to batched parameters is the stack of each
member's own gradient: one reverse pass gives B gradients.

**vmap or shard_map.** ``jax.vmap`` turns B members into one program whose
array operations (FFTs, remeshing stencils, level sets) carry an extra batch
axis: one compilation, one dispatch per operation for all members. That pays
where one member leaves the device mostly idle (a GPU or TPU running a 128^2
grid); it needs B times one member's memory, and ``batch_size=k`` bounds that
to k members (a ``lax.map`` over chunks of k vmapped members). With ``mesh=``
(a :class:`jax.sharding.Mesh`), the member axis is also split over the mesh's
``axis_name`` axis with ``jax.shard_map``: each device runs the ``vmap`` of its
B / n_devices members, with no communication (the members never interact).
Use it with several accelerators (or hosts, after
``jax.distributed.initialize``), or when the ensemble does not fit one device.
B must be divisible by the number of devices along the axis. On a CPU, the
virtual devices of ``XLA_FLAGS=--xla_force_host_platform_device_count=N``
share the same cores: that is for testing the sharded code, not for speed.
Results agree with the single-device ``vmap`` run to round-off.

**On a CPU, vmap is not faster than a loop** (``jvortex bench ensemble``, this
project's shared 2-core machine, 16 members at 128^2 with a cylinder, 10 steps;
two runs under a load of 5-14, so the figures are noisy): one ``vmap`` of all 16
took 2.1-2.8x as long as a Python loop over the members' jitted runs
(speed-up 0.36 and 0.48; goal 1.5: missed); ``batch_size=2`` / ``4`` gave
0.58 / 0.51 in one run and 1.13 / 1.25 in the other. By component (16 batched
against 16 single calls): the FFTs gain nothing (0.9-1.1x), small elementwise
operations gain 1.3-2.4x, and the stencil remeshing and interpolation lose
(0.55-0.7x; ~1.0x with B = 1). The likely causes: XLA's temporary buffers grow
from 4.6 MB for one member to 72 MB for 16, against 2 MB of L2 cache per core,
and the stencils reread their 7 (n + 6)^2 weight arrays once per stencil row;
and each member's own common shift makes the stencil's ``jnp.roll`` by a traced
amount a gather under ``vmap``. On a CPU, loop over the members (or try a small
``batch_size``) and keep one ``vmap`` for accelerators and for the convenience
of one batched result.
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.solver import Config, Params, State, errors, make_simulate

__all__ = [
    "stack",
    "stack_params",
    "stack_states",
    "unstack",
    "n_members",
    "make_ensemble",
]


# ----------------------------------------------------------------------------- stacking


def _one_level(tree):
    """The immediate children of a pytree node (with their keys) and its one-level treedef."""
    return jax.tree_util.tree_flatten_with_path(tree, is_leaf=lambda n: n is not tree)


def _is_leaf_def(treedef) -> bool:
    return treedef.num_nodes == 1 and treedef.num_leaves == 1


def _describe(x) -> str:
    if x is None:
        return "None"
    if hasattr(x, "shape") or isinstance(x, (int, float, complex, bool, np.number)):
        return f"an array of shape {tuple(np.shape(x))}"
    return type(x).__name__


def _first_difference(a, b, path=()):
    """``(path, what)`` of the first place where ``b`` differs from ``a`` in structure or leaf shape; else None."""
    ka, ta = _one_level(a)
    kb, tb = _one_level(b)
    leaf_a, leaf_b = _is_leaf_def(ta), _is_leaf_def(tb)
    if leaf_a and leaf_b:
        if np.shape(a) != np.shape(b):
            return path, f"shape {tuple(np.shape(b))} instead of {tuple(np.shape(a))}"
        return None
    if leaf_a != leaf_b or type(a) is not type(b):
        return path, f"{_describe(b)} instead of {_describe(a)}"
    if ta != tb:
        if len(ka) != len(kb):
            return path, f"{len(kb)} entries instead of {len(ka)}"
        na, nb = ta.node_data(), tb.node_data()
        aux_a, aux_b = (na[1] if na else None), (nb[1] if nb else None)
        return path, (f"static (non-array) fields {aux_b!r} instead of {aux_a!r}: they fix shapes and code paths, "
                      "so they must agree across members")
    for (pa, ca), (_, cb) in zip(ka, kb):
        d = _first_difference(ca, cb, path + tuple(pa))
        if d is not None:
            return d
    return None


def stack(trees: Sequence[Any], name: str = "trees"):
    """Stack pytrees of the same structure along a new leading member axis.

    Every leaf of the result is ``jnp.stack([t_0.leaf, ..., t_{B-1}.leaf])``
    (dtypes are promoted as ``jnp.stack`` does). The structure must agree:
    the same node types (e.g. the same shape class for every body), the same
    number of entries (bodies), the same static fields (e.g.
    ``FourierStar.n_samples``) and the same leaf shapes (e.g. the number of
    Fourier modes or polygon vertices).

    Example::

        stack([jv.make_params(0.01, 0.1), jv.make_params(0.02, 0.1)]).nu   # Array([0.01, 0.02])

    Raises:
      ValueError: for an empty sequence, or naming the first member and field
        that differ from member 0 (``name`` prefixes the field path).
    """
    trees = list(trees)
    if not trees:
        raise ValueError(f"{name}: got an empty sequence; an ensemble needs at least one member")
    for i, t in enumerate(trees[1:], start=1):
        d = _first_difference(trees[0], t)
        if d is not None:
            path, what = d
            raise ValueError(f"{name}[{i}]{jax.tree_util.keystr(path)} has {what} (member 0); all members of "
                             "an ensemble must share the static structure and leaf shapes")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def stack_params(params_list: Sequence[Params]) -> Params:
    """:func:`stack` for a sequence of :class:`~jvortex.solver.Params` (checks the type).

    Example::

        stack_params([jv.make_params(nu, 0.1) for nu in (0.01, 0.02, 0.05)])
    """
    params_list = list(params_list)
    for i, p in enumerate(params_list):
        if not isinstance(p, Params):
            raise ValueError(f"params_list[{i}]={type(p).__name__}: expected jvortex.Params (jvortex.make_params)")
    return stack(params_list, "params_list")


def stack_states(states: Sequence[State]) -> State:
    """:func:`stack` for a sequence of :class:`~jvortex.solver.State` (checks the type).

    Build each member with :func:`jvortex.init_state` (with that member's
    bodies, which checks they fit the grid).

    Example::

        stack_states([jv.init_state(config, w) for w in (w0, 2 * w0)]).omega.shape   # (2, *grid.shape)
    """
    states = list(states)
    for i, s in enumerate(states):
        if not isinstance(s, State):
            raise ValueError(f"states[{i}]={type(s).__name__}: expected jvortex.State (jvortex.init_state)")
    return stack(states, "states")


def n_members(tree) -> int:
    """The length B of the leading member axis shared by every leaf of ``tree``.

    Raises:
      ValueError: if ``tree`` has no array leaves, a scalar leaf, or leaves
        with different leading lengths.
    """
    leaves = jax.tree_util.tree_leaves_with_path(tree)
    if not leaves:
        raise ValueError("tree: has no array leaves, so it has no member axis")
    first = None
    for path, x in leaves:
        shp = np.shape(x)
        if not shp:
            raise ValueError(f"tree{jax.tree_util.keystr(path)} is a scalar: it has no member axis (is the tree "
                             "batched? build it with jvortex.workflows.ensemble.stack)")
        if first is None:
            first = (path, shp[0])
        elif shp[0] != first[1]:
            raise ValueError(f"tree{jax.tree_util.keystr(path)} has {shp[0]} members but "
                             f"tree{jax.tree_util.keystr(first[0])} has {first[1]}")
    return int(first[1])


def unstack(tree, i: int | None = None):
    """Member ``i`` of a batched pytree (every leaf indexed ``[i]``), or the list of all members.

    Example::

        final, traj = run(states, params)
        unstack(final, 2).omega                   # member 2's vorticity
        [s.t for s in unstack(final)]             # every member

    Raises:
      ValueError: if ``i`` is not an integer in ``[-B, B)``.
    """
    b = n_members(tree)
    if i is None:
        return [jax.tree_util.tree_map(lambda x, k=k: x[k], tree) for k in range(b)]
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not -b <= i < b:
        raise ValueError(f"i={i!r}: expected an integer member index in [-{b}, {b}) (the ensemble has {b} members)")
    return jax.tree_util.tree_map(lambda x: x[i], tree)


# ----------------------------------------------------------------------------- running


def _mapper(single, axes, batch_size):
    """``single`` mapped over the members: one ``vmap``, or ``lax.map`` over chunks of ``batch_size`` members."""
    vmapped = jax.vmap(single, in_axes=axes, out_axes=0)
    if batch_size is None:
        return vmapped

    def chunked(*args):
        # per-leaf flags from the prefix tree ``axes`` (0: batched, -1: shared)
        flags = jax.tree_util.tree_map(lambda a, sub: jax.tree_util.tree_map(lambda _: -1 if a is None else 0, sub),
                                       axes, args, is_leaf=lambda a: a is None)
        leaves, treedef = jax.tree_util.tree_flatten(args)
        flags = jax.tree_util.tree_leaves(flags)
        batched = [x for x, f in zip(leaves, flags) if f == 0]
        if batched and batch_size >= np.shape(batched[0])[0]:
            return vmapped(*args)

        def one(xs):
            it = iter(xs)
            full = [next(it) if f == 0 else x for x, f in zip(leaves, flags)]
            return single(*jax.tree_util.tree_unflatten(treedef, full))

        # lax.map(..., batch_size=) would infer a -1 in reshapes, which fails on zero-size leaves (the forces of
        # a run without bodies): the same chunking with explicit shapes
        b, k = np.shape(batched[0])[0], int(batch_size)
        n_chunks, rem = divmod(b, k)
        main = [x[:n_chunks * k].reshape((n_chunks, k) + x.shape[1:]) for x in batched]
        ys = jax.lax.map(jax.vmap(one), main)
        ys = jax.tree_util.tree_map(lambda y: y.reshape((n_chunks * k,) + y.shape[2:]), ys)
        if rem:
            tail = jax.vmap(one)([x[n_chunks * k:] for x in batched])
            ys = jax.tree_util.tree_map(lambda y, z: jnp.concatenate([y, z]), ys, tail)
        return ys

    return chunked


def _auto_axes(config: Config, states, params):
    """Whole-tree batching detected from ``states.omega`` and ``params.nu``."""
    if not isinstance(states, State):
        raise ValueError(f"states={type(states).__name__}: expected a jvortex.State (single or stacked)")
    if not isinstance(params, Params):
        raise ValueError(f"params={type(params).__name__}: expected a jvortex.Params (single or stacked)")
    rank = len(config.omega_shape)
    w = np.ndim(states.omega)
    if w not in (rank, rank + 1):
        raise ValueError(f"states.omega.shape={tuple(np.shape(states.omega))}: expected {config.omega_shape} "
                         f"(shared by all members) or (B, *{config.omega_shape}) (one per member)")
    r = np.ndim(params.nu)
    if r not in (0, 1):
        raise ValueError(f"params.nu.shape={tuple(np.shape(params.nu))}: expected () (shared by all members) or "
                         "(B,) (one per member)")
    axes = (0 if w == rank + 1 else None, 0 if r == 1 else None)
    if axes == (None, None):
        raise ValueError("neither states nor params is batched (states.omega has the shape of one member and "
                         "params.nu is a scalar): stack the members with jvortex.workflows.ensemble.stack_states / "
                         "stack_params, or use jvortex.simulate for a single run")
    return axes


def _check_batch(tree, axes, name):
    """The member count of ``tree`` under the vmap prefix ``axes`` (``None``: shared), with clear errors."""
    counts = []

    def visit(ax, sub, path):
        if ax is None:
            return
        if ax != 0 or isinstance(ax, bool):
            raise ValueError(f"in_axes for {name}{jax.tree_util.keystr(path)}: {ax!r}; allowed are 0 (batched "
                             "along the leading member axis) and None (shared)")
        for p, x in jax.tree_util.tree_leaves_with_path(sub):
            shp = np.shape(x)
            full = path + tuple(p)
            if not shp:
                raise ValueError(f"{name}{jax.tree_util.keystr(full)} is a scalar but is batched: every leaf of a "
                                 "batched tree needs the leading member axis; build it with "
                                 "jvortex.workflows.ensemble.stack, or pass in_axes=(state_axes, params_axes) that batch "
                                 "only some leaves")
            counts.append((full, shp[0]))

    def walk(ax, sub, path):
        if ax is None or isinstance(ax, int):
            return visit(ax, sub, path)
        ka, ta = _one_level(ax)
        ks, ts = _one_level(sub)
        if ta != ts:
            raise ValueError(f"in_axes for {name}{jax.tree_util.keystr(path)} does not match the structure of "
                             f"{name}{jax.tree_util.keystr(path)}: use 0 or None there, or a tree of the same "
                             "structure")
        for (p, a), (_, s) in zip(ka, ks):
            walk(a, s, path + tuple(p))

    walk(axes, tree, ())
    for full, c in counts[1:]:
        if c != counts[0][1]:
            raise ValueError(f"{name}{jax.tree_util.keystr(full)} has {c} members but "
                             f"{name}{jax.tree_util.keystr(counts[0][0])} has {counts[0][1]}")
    return counts[0][1] if counts else None


def make_ensemble(config: Config, n_steps: int, save_every: int | None = None, *, in_axes: Any = "auto",
                  batch_size: int | None = None, mesh: jax.sharding.Mesh | None = None, axis_name: str = "members",
                  jit: bool = True, **simulate_options):
    """Return ``run(states, params) -> (final_states, trajectories)`` for an ensemble of runs.

    ``run`` maps :func:`jvortex.solver.make_simulate` over the members with
    ``jax.vmap`` (``n_steps``, ``save_every`` and the keyword
    ``simulate_options``, e.g. ``save_fields``, ``checkpoint``, are passed to
    it); every output leaf has a leading member axis
    (also where its input was shared). With ``jit=True`` (default) ``run`` is
    ``jax.jit``-compiled, once per input structure; ``jit=False`` returns the
    pure function (to compose into a larger jitted or differentiated one).

    Args:
      in_axes: ``"auto"`` (default): each of ``states``, ``params`` is
        batched (every leaf has the member axis) or shared, detected from
        ``states.omega`` and ``params.nu``. Otherwise a pair
        ``(state_axes, params_axes)`` of ``jax.vmap`` prefix trees with
        leaves ``0`` (batched) or ``None`` (shared).
      batch_size: ``None`` (default): all members (of each device) in one
        ``vmap``. An integer k: ``jax.lax.map(..., batch_size=k)``, a
        sequential loop over chunks of k members, each chunk one ``vmap``
        (the last one may be smaller). Same results; the working set is k
        members instead of B, which on a CPU keeps it in cache and on any
        device bounds the memory. On a CPU host the fastest form is
        ``mesh=`` over ``jax_num_cpu_devices`` devices with ``batch_size=1``
        (1.9x a loop over the members on 2 cores; a plain vmap is 0.7x:
        ``jvortex bench ensemble``).
      mesh: ``None`` for one device, or a :class:`jax.sharding.Mesh`: the
        member axis is then split over its ``axis_name`` axis with
        ``jax.shard_map`` (each device vmaps its share; shared inputs are
        replicated). Its axes are used as ``AxisType.Auto`` (also those of
        ``jax.make_mesh``'s default Explicit mesh), so the outputs are
        ordinary sharded arrays that later code (a ``jax.grad`` of their sum,
        numpy) uses without a ``jax.set_mesh`` context; do not call ``run``
        inside ``jax.set_mesh`` of an Explicit mesh.
      axis_name: the mesh axis that carries the members.

    Example::

        run = make_ensemble(config, 40, 10, save_fields=False)
        final, traj = run(state, stack_params(plist))       # state shared, params batched
        cd = traj.history["force"][:, :, 0, 0]              # (B, 40): each member's drag

        mesh = jax.make_mesh((len(jax.devices()),), ("members",))
        run_sharded = make_ensemble(config, 40, 10, save_fields=False, mesh=mesh)

    Raises:
      ValueError: (at the call) for inputs that are not a State / Params,
        batched leaves without the member axis or with different member
        counts, ``in_axes`` other than 0 / None, nothing batched, or (with a
        mesh) B not divisible by the number of devices on ``axis_name``;
        (here) for an ``axis_name`` the mesh does not have.
    """
    if not isinstance(config, Config):
        raise ValueError(f"config={config!r}: expected a jvortex.Config")
    single = make_simulate(config, n_steps, save_every, **simulate_options)
    if not (isinstance(in_axes, str) and in_axes == "auto"):
        if not (isinstance(in_axes, (tuple, list)) and len(in_axes) == 2):
            raise ValueError(f"in_axes={in_axes!r}: expected 'auto' or a pair (state_axes, params_axes)")
        in_axes = tuple(in_axes)
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer))
                                   or batch_size < 1):
        raise ValueError(f"batch_size={batch_size!r}: expected None (one vmap of all members) or an integer >= 1")
    if mesh is not None:
        if not isinstance(mesh, jax.sharding.Mesh):
            raise ValueError(f"mesh={mesh!r}: expected None or a jax.sharding.Mesh (e.g. jax.make_mesh((n,), "
                             f"({axis_name!r},)))")
        if axis_name not in mesh.axis_names:
            raise ValueError(f"axis_name={axis_name!r}: not an axis of the mesh, whose axes are {mesh.axis_names}")
        n_dev = int(mesh.shape[axis_name])
        # shard_map on Auto axes: XLA places the inputs and the outputs are ordinary sharded arrays (an Explicit
        # mesh, jax.make_mesh's default, would type every output with its sharding and then need jax.set_mesh
        # around any later use, e.g. a jax.grad of a sum over members)
        mesh = jax.sharding.Mesh(mesh.devices, mesh.axis_names,
                                 axis_types=(jax.sharding.AxisType.Auto,) * len(mesh.axis_names))

    def run(states, params):
        axes = _auto_axes(config, states, params) if isinstance(in_axes, str) else in_axes
        bs = _check_batch(states, axes[0], "states")
        bp = _check_batch(params, axes[1], "params")
        if bs is None and bp is None:
            raise ValueError(f"in_axes={axes!r}: nothing is batched")
        if bs is not None and bp is not None and bs != bp:
            raise ValueError(f"states have {bs} members but params have {bp}: they must agree")
        b = bs if bs is not None else bp
        mapped = _mapper(single, axes, batch_size)
        if mesh is None:
            return mapped(states, params)
        if b % n_dev:
            raise ValueError(f"the ensemble has B={b} members, which is not divisible by the {n_dev} devices of "
                             f"mesh axis {axis_name!r}; use a multiple of {n_dev} members (pad with copies) or a "
                             "smaller mesh")
        specs = jax.tree_util.tree_map(lambda a: jax.P() if a is None else jax.P(axis_name), axes,
                                       is_leaf=lambda a: a is None)
        # check_vma=False: lax.map (batch_size) carries a replicated zero accumulator into a scan whose
        # output varies over the members, which the vma type check refuses although every device owns its shard
        sharded = jax.shard_map(mapped, mesh=mesh, in_specs=specs, out_specs=jax.P(axis_name), check_vma=False)
        return sharded(states, params)

    if not jit:
        return run
    jitted = jax.jit(run)

    @functools.wraps(run)
    def call(states, params):
        with errors.reraise():  # a failing member raises SimulationError naming it (jvortex.solver.errors)
            return jax.block_until_ready(jitted(states, params))

    call.lower = jitted.lower
    return call
