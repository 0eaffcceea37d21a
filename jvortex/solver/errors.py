r"""Failures are errors, not flags.

A step records the first thing that goes wrong in ``State.failure`` (:class:`Failure`): a stencil
remesh that cannot represent the particles' excursion (``OVERFLOW``), or a vorticity or particle
position that is no longer finite (``NONFINITE``), with the step, the time and the Lagrangian CFL
number :math:`\Delta t\|\nabla u\|_\infty` of that step. Recording is cheap (a few scalars); the
CFL is only computed on the step that fails.

Every loop of the package then raises it: :func:`raise_if_failed` is called at the end of
:func:`~jvortex.solver.simulation.make_simulate`'s rollout (and so by ``simulate``, the runner,
ensembles, rollouts and every gradient through them). It works inside ``jit``, ``vmap``, ``grad``,
``scan`` and ``shard_map``, the way equinox's ``error_if`` does: a ``lax.cond`` on the failure code
whose failing branch runs a host callback (``jax.pure_callback``) that raises
:class:`SimulationError`, and whose outputs the rest of the program depends on, so the check
cannot be dead-code eliminated and nothing downstream sees the bad values first. Under ``vmap``
the callback sees the whole batch and names the first failing member. Why not ``checkify``: it
needs every caller to functionalise the function (``checkify.checkify`` and ``err.throw()``) and
does not compose with a user's own ``jit``/``grad`` of ``make_simulate``'s closure, whereas this check
does. Inside a user's own ``jit`` the error surfaces as a ``jax.errors.JaxRuntimeError`` whose
message contains the :class:`SimulationError` text; the package's own entry points
(``simulate``, ensembles, the runner) re-raise it as :class:`SimulationError`
(:func:`reraise`). ``simulate`` called with concrete inputs, and the runner, check the returned
record on the host instead (:func:`describe` gives the same message): their compiled programs then
hold no host callback, which JAX's persistent compilation cache requires.

Users who want the raw record ask for it: ``make_simulate(..., on_failure="flag")`` leaves
``State.failure`` for them to inspect (``State.failed``, ``State.overflow``).
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.core.pytrees import pytree_dataclass

__all__ = ["SimulationError", "Failure", "OK", "OVERFLOW", "NONFINITE", "UNRESOLVED", "AT_EDGE", "record",
           "record_body", "raise_if_failed", "reraise", "describe", "ON_FAILURE"]

OK, OVERFLOW, NONFINITE, UNRESOLVED, AT_EDGE = 0, 1, 2, 3, 4
ON_FAILURE = ("raise", "flag")


class SimulationError(RuntimeError):
    """A simulation that cannot go on: non-finite values or a stencil overflow, with the step,
    the time and the Lagrangian CFL number at which it happened."""



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Failure:
    """The first failure of a run (all zeros while there is none).

    Attributes:
      code: :data:`OK`, :data:`OVERFLOW` (a stencil remesh could not represent the excursion),
        :data:`NONFINITE` (non-finite vorticity or particle positions), :data:`UNRESOLVED` (a body
        with fewer than ``MIN_POINTS_ACROSS`` grid points across, found at run time because its shape
        was traced) or :data:`AT_EDGE` (a body whose mask reaches the edge of an unbounded box); int32.
      step: the step (the state's ``step`` after it) at which it happened; int32.
      t: the time at the start of that step.
      cfl: the Lagrangian CFL number :math:`\\Delta t\\|\\nabla u\\|_\\infty` of the step's first
        velocity (NaN if it was not finite).
      body: the body concerned (``UNRESOLVED``, ``AT_EDGE``), else -1; int32.
      value: ``UNRESOLVED``: the body's grid points across; ``AT_EDGE``: its level set at the edge.
    """

    code: Any
    step: Any
    t: Any
    cfl: Any
    body: Any
    value: Any

    @classmethod
    def none(cls, dtype) -> "Failure":
        """No failure."""
        i, f = jnp.zeros((), jnp.int32), jnp.zeros((), dtype)
        return cls(i, i, f, f, i - 1, f)


def record(failure: Failure, code, step, t, cfl_fn) -> Failure:
    """``failure`` with this step's failure ``code`` recorded if it is the first.

    ``code`` is a traced int32 (:data:`OK` when the step went well); ``cfl_fn()`` computes the step's
    Lagrangian CFL number and runs only on the failing step (a ``lax.cond``).
    """
    first = (failure.code == OK) & (code != OK)
    cfl = jax.lax.cond(first, lambda: jnp.asarray(cfl_fn(), failure.cfl.dtype),
                       lambda: jnp.zeros((), failure.cfl.dtype))
    pick = lambda new, old: jnp.where(first, jnp.asarray(new, old.dtype), old)  # noqa: E731
    return Failure(pick(code, failure.code), pick(step, failure.step), pick(t, failure.t), pick(cfl, failure.cfl),
                   failure.body, failure.value)


def record_body(failure: Failure, code, body, value, step, t) -> Failure:
    """``failure`` with a body check's failure (``UNRESOLVED``/``AT_EDGE`` of body ``body``, ``value``) if first."""
    first = (failure.code == OK) & (code != OK)
    pick = lambda new, old: jnp.where(first, jnp.asarray(new, old.dtype), old)  # noqa: E731
    return Failure(pick(code, failure.code), pick(step, failure.step), pick(t, failure.t), failure.cfl,
                   pick(body, failure.body), pick(value, failure.value))


def _message(code, step, t, cfl, body, value, info) -> str:
    if code == UNRESOLVED:
        return (f"bodies[{int(body)}]: only {float(value):.3g} grid points across the body at t = {float(t):.6g} "
                f"(twice its inscribed radius over h = {info['h']:.3g}); at least {info['min_across']} are needed to "
                "resolve it (this shape was traced, so the check ran with the simulation)")
    if code == AT_EDGE:
        return (f"bodies[{int(body)}]: the body reaches the edge of the box at t = {float(t):.6g} (its level set is "
                f"{float(value):.3g} within {info['edge_layers']} nodes of the boundary, where its mask must vanish); "
                "move it inside or enlarge the grid")
    where = f"at step {int(step)} (t = {float(t):.6g}, Lagrangian CFL {float(cfl):.3g})"
    if code == OVERFLOW:
        return (f"particles moved further than max_shift={info['max_shift']} cells {where}; reduce dt "
                "(jvortex.dt_limits), raise Config.max_shift, or use remesh='scatter'")
    extra = ""
    if info.get("diffusion_number") is not None:
        n_unb, dn = info["unbounded_axes"], float(info["diffusion_number"])
        extra = (f"; the diffusion number nu*dt/h^2 is {dn:.3g} (explicit diffusion on {n_unb} unbounded axes is "
                 f"stable up to {1 / n_unb:.3g})")
    return (f"the vorticity became non-finite {where}{extra}. Reduce dt (see jvortex.stable_dt), or check the "
            "initial state and parameters")


def describe(failure: Failure, *, max_shift: int, unbounded_axes: int = 0, diffusion_number=None,
             h: float = float("nan"), min_across: int = 8, edge_layers: int = 4) -> str:
    """The message of a (concrete) failure record, as :func:`raise_if_failed` raises it."""
    info = {"max_shift": int(max_shift), "unbounded_axes": int(unbounded_axes), "h": float(h),
            "min_across": int(min_across), "edge_layers": int(edge_layers), "diffusion_number": diffusion_number}
    f = jax.tree_util.tree_map(np.asarray, failure)
    return _message(int(f.code), f.step, f.t, f.cfl, f.body, f.value, info)


class _Raiser:
    """The host side of :func:`raise_if_failed` (static information for the message)."""

    def __init__(self, info):
        self.info = info

    def __call__(self, code, step, t, cfl, body, value, dn):
        code, step, t, cfl, body, value, dn = (np.asarray(a) for a in (code, step, t, cfl, body, value, dn))
        bad = np.flatnonzero(code.ravel() != OK)
        if bad.size:
            i = int(bad[0])
            info = dict(self.info)
            if info.get("unbounded_axes"):
                info["diffusion_number"] = dn.ravel()[i] if dn.size > 1 else dn
            msg = _message(int(code.ravel()[i]), step.ravel()[i], t.ravel()[i], cfl.ravel()[i], body.ravel()[i],
                           value.ravel()[i], info)
            if code.size > 1:
                msg += f" [ensemble member {i} of {code.size}]"
            raise SimulationError(msg)
        return np.zeros(code.shape, np.int32)  # batched under vmap (vmap_method="broadcast_all")


def _tie(tree, token):
    """Every leaf of ``tree`` made to depend on ``token`` (an int32 zero) without changing its value."""
    def one(a):
        a = jnp.asarray(a)
        if a.dtype == jnp.bool_:
            return a | (token != 0)
        return a + token.astype(a.dtype)
    return jax.tree_util.tree_map(one, tree)


def raise_if_failed(tree, failure: Failure, *, max_shift: int, unbounded_axes: int = 0, diffusion_number=None,
                    h: float = float("nan"), min_across: int = 8, edge_layers: int = 4):
    """Return ``tree`` unchanged, raising :class:`SimulationError` (at run time) if ``failure`` records one.

    ``tree`` (e.g. the final state and trajectory) depends on the check, so the error comes before any
    of it is used. ``max_shift``, ``unbounded_axes`` and the (traced) ``diffusion_number``
    :math:`\\nu\\Delta t/h^2` go into the message. Identity for derivatives (the tangent passes through).
    """
    raiser = _Raiser({"max_shift": int(max_shift), "unbounded_axes": int(unbounded_axes), "h": float(h),
                      "min_across": int(min_across), "edge_layers": int(edge_layers)})
    dn = jnp.zeros((), failure.cfl.dtype) if diffusion_number is None else jnp.asarray(diffusion_number,
                                                                                         failure.cfl.dtype)

    def checked(tree, code, step, t, cfl, body, value, dn):
        """``(tree, one)``: both outputs of the ``lax.cond``, so that whatever uses either keeps the check."""
        def fail(tr):
            token = jax.pure_callback(raiser, jax.ShapeDtypeStruct((), jnp.int32), code, step, t, cfl, body, value,
                                      dn, vmap_method="broadcast_all")
            return _tie(tr, token), 1 + token

        return jax.lax.cond(code != OK, fail, lambda tr: (tr, jnp.ones((), jnp.int32)), tree)

    @jax.custom_jvp
    def check(tree, code, step, t, cfl, body, value, dn):
        return checked(tree, code, step, t, cfl, body, value, dn)[0]

    @check.defjvp
    def check_jvp(primals, tangents):
        # the tangent is scaled by the cond's second output (one), so the derivative program keeps the check
        out, one = checked(*primals)
        tan = jax.tree_util.tree_map(
            lambda t_: t_ * one.astype(t_.dtype) if jnp.issubdtype(jnp.result_type(t_), jnp.inexact) else t_,
            tangents[0])
        return out, tan

    f = failure
    return check(tree, f.code, f.step, f.t, f.cfl, f.body, f.value, dn)


_MARK = "SimulationError: "


@contextlib.contextmanager
def reraise():
    """Turn a :class:`SimulationError` raised inside compiled code (wrapped by JAX in a runtime error)
    back into a :class:`SimulationError` with its own message."""
    try:
        yield
    except SimulationError:
        raise
    except Exception as e:  # noqa: BLE001 - only errors carrying our message are converted; others re-raised
        text = str(e)
        k = text.rfind(_MARK)
        if k < 0:
            raise
        msg = text[k + len(_MARK):].splitlines()[0].strip()
        raise SimulationError(msg) from None
