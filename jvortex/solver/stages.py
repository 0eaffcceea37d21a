r"""The stages of one step, each built once from the static configuration.

A builder ``make_*_stage(config, ops)`` (``ops``: the configuration's
:class:`~jvortex.solver.config.Operators`) returns a pure function of explicit pytrees;
:func:`jvortex.solver.step.make_step` composes them in the order of the seed's algorithm
(Coquerelle & Cottet 2008; Cottet & Koumoutsakos 2000):

==============  =====================================================================================
stage           what it does
==============  =====================================================================================
body_fields     each body's level set, mask (its support moved out by the splitting slip), rigid velocity at
                the poses of :math:`t^n`, once
                (:mod:`jvortex.bodies.fields`)
collisions      the level-set collision accelerations of the free bodies (:mod:`jvortex.bodies.collisions`)
free_bodies     the free bodies' new velocities: rigid projection of the flow, gravity and buoyancy,
                collisions (:mod:`jvortex.bodies.coupling`)
penalization    :math:`\omega \leftarrow \omega + \nabla\times(u_\lambda - u)` and the forces
                (:mod:`jvortex.bodies.penalization`)
diffusion       half a step of :math:`\partial_t\omega = \nu\Delta\omega` (twice: Strang splitting)
transport       particles born on the nodes, carried by Runge-Kutta (every stage remeshes them and solves
                the velocity on the grid), stretched in 3-D, remeshed; records failures
forcing         an optional extra stage (none by default)
outflow         damping of the vorticity leaving an unbounded box (:mod:`jvortex.bodies.outflow`)
motion          free bodies move rigidly over the step; prescribed ones are read at :math:`t^{n+1}`;
                the exact clock advances
==============  =====================================================================================

Any of them is replaced through ``Config(stages=Stages(name=builder))``
(:class:`~jvortex.solver.config.Stages`) with a builder of the same signature.

**Spectra.** On periodic grids a stage that transforms :math:`\omega` hands the transform on
(``spectrum``: ``rfftn`` of ``state.omega``), so the next stage does not transform again: the
diffusion's :math:`\hat\omega` is the first velocity solve's input, and the closing half-diffusion's
is the next step's. With ``spectrum`` given a stage may receive ``state.omega = None`` (inside
:func:`~jvortex.solver.simulation.make_simulate`, which keeps the field only where it is saved).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp

from jvortex.bodies import collisions as col
from jvortex.bodies.coupling import mass_properties, project, update_velocity
from jvortex.bodies.fields import BodyFields, grid_period, splitting_slip
from jvortex.bodies.levelset import heaviside
from jvortex.bodies.motions import is_free
from jvortex.bodies.motions import poses as motion_poses
from jvortex.bodies.outflow import damping_factor
from jvortex.core import reprojection, spectral, split, stretching
from jvortex.core.diagnostics import impulse
from jvortex.core.grid import node_coordinates
from jvortex.core.pytrees import pytree_dataclass
from jvortex.core.transport import rk_transport
from jvortex.solver import errors
from jvortex.solver.config import Config, Operators, Params
from jvortex.solver.state import State, advance_clock

__all__ = [
    "Contacts",
    "make_body_fields_stage",
    "make_collision_stage",
    "make_free_body_stage",
    "make_penalization_stage",
    "make_diffusion_stage",
    "make_transport_stage",
    "make_outflow_stage",
    "make_motion_stage",
    "free_stream",
]



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Contacts:
    """What the collision stage gives the free-body update: accelerations ``acc`` ``(n, d)`` and
    ``ang_acc`` (2-D ``(n,)``), and the collision stiffness ``kappa`` ``(n, n)``."""

    acc: Any
    ang_acc: Any
    kappa: Any


def free_stream(state: State, params: Params):
    r"""The velocity at infinity seen by the step: :math:`U_\infty` plus the box-mean drift."""
    if params.u_inf is None:  # at rest (make_params(nu, dt))
        return state.drift
    return params.u_inf.astype(state.drift.dtype) + state.drift


def _grid_axes(config):
    return tuple(range(-config.ndim, 0))


# --------------------------------------------------------------------------- bodies
def mask_offset(config: Config, params: Params, dtype):
    r"""How far the masks' support is moved out: the splitting slip :math:`\beta\sqrt{\nu\Delta t}`
    (:func:`~jvortex.bodies.fields.splitting_slip`) with ``config.splitting_correction``, else zero."""
    if not config.splitting_correction:
        return jnp.zeros((), dtype)
    return splitting_slip(jnp.asarray(params.nu, dtype), jnp.asarray(params.dt, dtype)).astype(dtype)


def make_body_fields_stage(config: Config, ops: Operators):
    r"""``fields(state, params) -> BodyFields | None``: every body's :math:`\phi`, :math:`\chi`,
    :math:`\bar u` at the poses of :math:`t^n` (free bodies from ``state.poses``), computed once per step."""

    def fields(state: State, params: Params):
        if not params.bodies:
            return None
        dtype = state.omega.dtype
        return ops.body_fields(tuple(params.bodies), state.poses, state.t, dtype, mask_offset(config, params, dtype))

    return fields


def make_collision_stage(config: Config, ops: Operators):
    r"""``collide(state, params, fields) -> Contacts``: the collision accelerations of the free bodies
    from the level sets (seed eqs. 20-22, :func:`jvortex.bodies.collisions.level_set_collisions`)."""
    grid = config.grid
    period = grid_period(grid)

    def collide(state: State, params: Params, fields: BodyFields) -> Contacts:
        bodies = tuple(params.bodies)
        n, nd = len(bodies), grid.ndim
        dtype = state.omega.dtype
        if n < 2:
            return Contacts(jnp.zeros((n, nd), dtype), jnp.zeros(n, dtype), state.kappa)
        free = tuple(is_free(b) for b in bodies)
        rho = [b.motion.density if f else None for b, f in zip(bodies, free)]
        g = jnp.zeros(nd, dtype) if params.gravity is None else params.gravity.astype(dtype)
        acc, ang, kappa = col.level_set_collisions(
            list(fields.phi), free, state.poses, state.kappa, node_coordinates(grid, dtype), grid.cell_volume,
            grid.h, period, config.collision_range * grid.h, config.collision_stiffness,
            config.smoothing * grid.h, rho, g)
        return Contacts(acc.astype(dtype), ang.astype(dtype), kappa)

    return collide


def make_free_body_stage(config: Config, ops: Operators):
    r"""``update(state, params, fields, u, contacts) -> (state, fields)``: the free bodies' velocities for
    this step (:mod:`jvortex.bodies.coupling`).

    The projection weight is each body's share of the penalization,
    :math:`w_i = \lambda\Delta t\chi_i/(1 + \lambda\Delta t\sum\chi)`, so the fluid's force on the body is
    the penalization's momentum exchange; then gravity less buoyancy and the collision
    accelerations (``contacts``). Returns the state with the new velocities, the free bodies'
    forces and torques from their momentum balance, the drift (``mean_flow="momentum"``) and the
    collision stiffness, and ``fields`` with the free bodies' rigid velocities updated (the poses
    themselves do not move within the step's start).
    """
    grid = config.grid
    nd = grid.ndim
    eps = config.smoothing * grid.h
    vol = grid.cell_volume
    box_volume = float(math.prod(grid.length))

    def update(state: State, params: Params, fields: BodyFields, u, contacts: Contacts):
        dtype = u.dtype
        bodies = tuple(params.bodies)
        dt = params.dt.astype(dtype)
        g = jnp.zeros(nd, dtype) if params.gravity is None else params.gravity.astype(dtype)
        ldt = params.lam.astype(dtype) * dt
        den = 1 + ldt * jnp.sum(fields.chi, axis=0)
        P = state.poses
        V, W = P.velocity, P.angular_velocity
        Vn, Wn, F, T = [], [], [], []
        drift = state.drift
        for i, b in enumerate(bodies):
            if not is_free(b):
                Vn.append(V[i]), Wn.append(W[i]), F.append(state.forces[i]), T.append(state.torques[i])
                continue
            r = fields.r[i].astype(dtype)
            weight = ldt * fields.chi[i] / den
            Vp, Wp = project(u, weight, r, vol)
            rho = jnp.asarray(b.motion.density).astype(dtype)
            w_old = W[i]
            area, polar = mass_properties(heaviside(fields.phi[i], eps), r, vol)
            area_w, polar_w = mass_properties(weight, r, vol)  # the rigid region: body and any fluid layer it holds
            v, w = update_velocity(V[i], w_old, Vp, Wp if nd == 2 else 0.0 * w_old, rho, g, dt, contacts.acc[i],
                                   contacts.ang_acc[i] if nd == 2 else None, area_w / area, polar_w / polar)
            v, w = v.astype(dtype), jnp.asarray(w).astype(dtype)
            # the fluid's force on the body: its momentum balance less gravity, buoyancy and collisions (rho_f = 1)
            F.append(rho * area * ((v - V[i]) / dt - contacts.acc[i]) - (rho - 1) * area * g)
            T.append(rho * polar * ((w - w_old) / dt - contacts.ang_acc[i]) if nd == 2 else jnp.zeros(3, dtype))
            if config.mean_flow == "momentum":
                # the box takes -(rho - 1)|S| dV with the area |S| = int H of the body's mass, so that
                # int u + sum (rho_i - 1)|S_i| V_i is conserved. (The projection weight's area int w counts the
                # nodes inside the body and jumps by whole cells as the body crosses the grid.)
                drift = drift - (rho - 1) * area * (v - V[i]) / box_volume
            Vn.append(v), Wn.append(w)
        new = dataclasses.replace(P, velocity=jnp.stack(Vn).astype(dtype), angular_velocity=jnp.stack(Wn).astype(dtype))
        # the free bodies' rigid velocities at their new velocities (same poses)
        ubar = []
        for i, b in enumerate(bodies):
            ubar.append(new[i].rigid_velocity_at(fields.r[i].astype(dtype)) if is_free(b) else fields.ubar[i])
        fields = dataclasses.replace(fields, poses=dataclasses.replace(fields.poses, velocity=new.velocity,
                                                                       angular_velocity=new.angular_velocity),
                                     ubar=jnp.stack(ubar).astype(dtype))
        state = dataclasses.replace(state, poses=new, forces=jnp.stack(F).astype(dtype),
                                    torques=jnp.stack(T).astype(dtype), drift=drift.astype(dtype),
                                    kappa=contacts.kappa)
        return state, fields

    return update


def make_penalization_stage(config: Config, ops: Operators):
    r"""``penalize(state, params, fields, u) -> state``: ``config.penalization_iterations`` implicit
    Brinkman updates :math:`\omega \leftarrow \omega + \nabla\times(u_\lambda - u)` at the poses of
    :math:`t^n` (Coquerelle & Cottet 2008), the velocity solved again before every update but the first
    (``u``, with :math:`U_\infty`). Sets the forces and torques (summed over the updates, the inertia
    terms counted once); free bodies keep those of their momentum balance (the free-body stage)."""
    k_max = config.penalization_iterations

    def penalize(state: State, params: Params, fields: BodyFields, u):
        bodies = tuple(params.bodies)
        if params.lam is None:
            raise ValueError("params.lam is None but params.bodies is not empty: build Params with make_params(..., "
                             "bodies=..., lam=...)")
        free = jnp.asarray([is_free(b) for b in bodies])
        omega = state.omega
        dtype = omega.dtype
        dt = params.dt.astype(dtype)
        forces = torques = None
        for k in range(k_max):
            if k:
                u = ops.solve(omega, free_stream(state, params))
            d_omega, f, m = ops.penalize(u, fields, params.lam, dt, inertia=k == 0)
            forces, torques = (f, m) if k == 0 else (forces + f, torques + m)
            omega = omega + d_omega
        forces = jnp.where(free[:, None], state.forces, forces)
        torques = jnp.where(free.reshape((-1,) + (1,) * (torques.ndim - 1)), state.torques, torques)
        return dataclasses.replace(state, omega=omega, forces=forces, torques=torques)

    return penalize


# --------------------------------------------------------------------------- the flow
def make_diffusion_stage(config: Config, ops: Operators):
    r"""``diffuse(state, params, spectrum) -> (state, spectrum)``: half a step,
    :math:`\omega \leftarrow e^{\nu\Delta t\Delta/2}\omega` (:class:`~jvortex.core.operators.Diffusion`).

    On periodic grids the exact factor multiplies the transform (``spectrum``, or a new one when it
    is ``None``) and the diffused transform is returned with the field; on unbounded axes explicit
    finite differences (``spectrum`` is then ``None``). On 3-D periodic grids the same pass makes the
    vorticity solenoidal, :math:`\hat\omega \leftarrow \hat\omega - k(k\cdot\hat\omega)/|k|^2`
    (:func:`jvortex.core.spectral.solenoidal`), on the steps ``config.reproject_every`` divides: no
    transform of its own, and both halves apply it, so the particles are born from a solenoidal field and
    the step ends with one.
    """
    grid = config.grid
    periodic = grid.all_periodic
    reproject = grid.ndim == 3 and periodic and config.reproject_period > 0

    def diffuse(state: State, params: Params, spectrum):
        half = params.nu * params.dt / 2
        if periodic:
            wh = spectral.rfft(grid, state.omega) if spectrum is None else spectrum
            wh = ops.diffusion.spectral(wh, half)
            if reproject:
                wh = jnp.where(state.step % config.reproject_period == 0, spectral.solenoidal(grid, wh), wh)
            dtype = state.omega.dtype if state.omega is not None else wh.real.dtype
            return dataclasses.replace(state, omega=spectral.irfft(grid, wh, dtype)), wh
        return dataclasses.replace(state, omega=ops.diffusion(state.omega, half.astype(state.omega.dtype))), None

    return diffuse


def make_transport_stage(config: Config, ops: Operators):
    r"""``transport(state, params, spectrum) -> state``: the particles of one step.

    Tensor form (``config.split_transport`` false): particles are born on every node with the node's vorticity
    and moved by the Runge-Kutta scheme
    ``config.scheme`` (:func:`jvortex.core.transport.rk_transport`); every stage remeshes them,
    solves :math:`u = U_\infty + \nabla\times(-\Delta)^{-1}\omega` on the grid and interpolates it back
    (time-consistent stages, Cottet & Koumoutsakos 2000 ch. 7), in 3-D with the stretching
    ``config.stretching`` (:mod:`jvortex.core.stretching`; :math:`\nabla u` from :math:`\hat u` on periodic
    grids; the products run at ``precision=HIGHEST``, never TF32 on GPUs); on 3-D periodic grids the stretching
    is cut to the 2/3 rule's band (``config.dealias``); in free space the first stage makes the vorticity
    solenoidal (``config.reproject_every``, in the form ``config.reprojection``).

    Dimension-split form (:mod:`jvortex.core.split`): the velocity at :math:`t + \Delta t/2` from an Eulerian
    predictor :math:`\omega - \tfrac{\Delta t}{2}(u\cdot\nabla)\omega` (+ the stretching) on the nodes, then
    1-D sub-steps in that velocity, :math:`X_{1/2}Y X_{1/2}` in 2-D and
    :math:`X_{1/2}Y_{1/2}Z_{1/2}\,S\,Z_{1/2}Y_{1/2}X_{1/2}` in 3-D with the stretching :math:`S` of the
    midpoint applied on the nodes at the centre (Strang splitting: second order). The first
    stage's velocity comes from ``spectrum`` when given. A stage's remesh weights are computed once
    and shared by its remesh, interpolation and overflow check. Records the first failure in
    ``state.failure`` (:mod:`jvortex.solver.errors`): a stencil overflow, or non-finite positions or
    vorticity (then the vorticity is made NaN rather than dropped).
    """
    grid = config.grid
    nd = grid.ndim
    rm = ops.remesher
    periodic = grid.all_periodic
    expand = (nd,) + (1,) * nd

    reproject = nd == 3 and not periodic and config.reproject_period > 0
    form = config.stretching_form
    dealias = periodic and config.dealias
    conservative = config.conservative

    def _stretching(omega, u, uh, dtype):
        """The stretching ``config.stretching`` of the induced velocity ``u`` (``uh``: its transform, periodic
        grids), cut to the 2/3 rule's band with ``config.dealias`` (the product's band beyond it is aliased)."""
        if conservative:
            return stretching.conservative_central(omega, u, grid.spacing)
        if form == "conservative":
            flux = stretching.conservative_flux(omega, u)
            if periodic:  # one transform per flux component; the divergence and the cut on the transform
                fh = spectral.rfft(grid, flux)
                sh = sum(spectral.derivative(grid, fh[:, j], j) for j in range(nd))
                if dealias:
                    sh = sh * spectral.two_thirds_mask(grid, dtype)
                return spectral.irfft(grid, sh, dtype)
            return jnp.trace(ops.gradient(flux), axis1=1, axis2=2)  # d_j F_ij
        g = spectral.gradient(grid, uh, dtype) if periodic else ops.gradient(u)  # g[i, j] = d_j u_i
        out = stretching.from_gradient(omega, g, form)
        if dealias:
            out = spectral.irfft(grid, spectral.rfft(grid, out) * spectral.two_thirds_mask(grid, dtype), dtype)
        return out

    def velocity_and_stretch(omega, U, wh=None, step=None):
        """``(u, stretch)`` of ``omega``; with ``step`` (the first stage, unbounded 3-D), also ``omega`` made
        solenoidal on the steps ``config.reproject_every`` divides, ``(u, stretch, omega)``."""
        dtype = omega.dtype
        if periodic:
            wh = spectral.rfft(grid, omega) if wh is None else wh
            uh = ops.velocity.transform(wh)
            u = spectral.irfft(grid, uh, dtype)
        elif step is not None and reproject:
            due = step % config.reproject_period == 0
            kind = config.reprojection_form
            if kind == "spectral":  # the projection shares the velocity's zero-padded transform
                u, omega = jax.lax.cond(due, lambda w: ops.velocity.solenoidal_part(w, ops.green, ops.potential),
                                        lambda w: (ops.solve(w), w), omega)
            else:  # "box" or "compact": the projection alone is conditional, one velocity solve after it
                project = reprojection.compact_solenoidal if kind == "compact" else reprojection.box_solenoidal
                omega = jax.lax.cond(due, lambda w: project(grid, w), lambda w: w, omega)
                u = ops.solve(omega)
        else:
            u = ops.solve(omega)
        stretch = None
        if nd == 3:
            stretch = _stretching(omega, u, uh if periodic else None, dtype)
        u = u + U.astype(omega.dtype).reshape(expand)
        return (u, stretch) if step is None else (u, stretch, omega)

    def transport(state: State, params: Params, spectrum):
        omega = state.omega
        dtype = omega.dtype
        dt = params.dt.astype(dtype)
        U = free_stream(state, params)
        flags = []

        def rates(disp, q):
            w = rm.weights(disp, dtype)
            flags.append(rm.overflow(disp, w))
            u, s = velocity_and_stretch(rm.remesh(q, disp, w), U)
            return rm.interpolate(u, disp, w), (None if s is None else rm.interpolate(s, disp, w))

        u1, s1, omega = velocity_and_stretch(omega, U, spectrum, state.step)
        first = (u1, s1)
        disp, q = rk_transport(rates, omega, dt, config.scheme, first)
        w = rm.weights(disp, dtype)
        flags.append(rm.overflow(disp, w))
        new = rm.remesh(q, disp, w)
        finite = jnp.isfinite(jnp.sum(disp)) & jnp.isfinite(jnp.sum(new))
        # non-finite positions would be dropped silently by index-based remeshing: propagate them
        new = jnp.where(finite, new, jnp.nan)
        overflow = jnp.any(jnp.stack(flags))
        code = jnp.where(finite, jnp.where(overflow, errors.OVERFLOW, errors.OK), errors.NONFINITE).astype(jnp.int32)
        failure = errors.record(state.failure, code, state.step + 1, state.t,
                                lambda: dt * jnp.max(jnp.abs(ops.gradient_fd(u1))))
        return dataclasses.replace(state, omega=new, failure=failure)

    def split_transport(state: State, params: Params, spectrum):
        omega = state.omega
        dtype = omega.dtype
        dt = params.dt.astype(dtype)
        U = free_stream(state, params)
        arm = ops.axis_remesher
        u0, s0, omega = velocity_and_stretch(omega, U, spectrum, state.step)
        if conservative:
            # predictor: the scheme's own half sub-steps in u(t) and half the stretching, made solenoidal on the
            # lattice, so that sum(u x omega) of the midpoint is zero (jvortex.core.reprojection.compact_solenoidal)
            w_half, _ = split.advect(arm, grid, omega, u0, [(a, 0.5 * dt) for a in range(nd)])
            w_half = reprojection.compact_solenoidal(grid, w_half + 0.5 * dt * s0)
        else:
            # predictor: omega at t + dt/2 to first order, an Eulerian step on the nodes (fourth-order differences),
            # only for the midpoint velocity: omega - dt/2 (u . grad) omega (+ dt/2 stretching in 3-D)
            g = ops.gradient_fd(omega)  # (..., ndim, *shape)
            rate = -sum(u0[a] * g[..., a, :, :] if nd == 2 else u0[a] * g[:, a] for a in range(nd))
            w_half = omega + 0.5 * dt * (rate if nd == 2 else rate + s0)
        u_half, s_half = velocity_and_stretch(w_half, U)
        # corrector: the symmetric sequence in the midpoint velocity (Strang), the stretching at its centre
        # X/2 Y X/2 (2-D): measured more accurate than Y/2 X Y/2 (test_split), though its outer passes are
        # along the slow axis
        if nd == 2:
            new, overflow = split.advect(arm, grid, omega, u_half, [(0, 0.5 * dt), (1, dt), (0, 0.5 * dt)])
        else:
            first = [(a, 0.5 * dt) for a in range(nd)]
            mid, f1 = split.advect(arm, grid, omega, u_half, first)
            new, f2 = split.advect(arm, grid, mid + dt * s_half, u_half, first[::-1])
            overflow = f1 | f2
        finite = jnp.isfinite(jnp.sum(u0)) & jnp.isfinite(jnp.sum(u_half)) & jnp.isfinite(jnp.sum(new))
        new = jnp.where(finite, new, jnp.nan)
        code = jnp.where(finite, jnp.where(overflow, errors.OVERFLOW, errors.OK), errors.NONFINITE).astype(jnp.int32)
        failure = errors.record(state.failure, code, state.step + 1, state.t,
                                lambda: dt * jnp.max(jnp.abs(ops.gradient_fd(u0))))
        return dataclasses.replace(state, omega=new, failure=failure)

    return split_transport if config.split_transport else transport


def make_outflow_stage(config: Config, ops: Operators):
    r"""``damp(state, params) -> state``: :math:`\omega \leftarrow (1 - s^2)\omega` in the outflow band
    (:mod:`jvortex.bodies.outflow`; identity without one); the impulse removed goes to
    ``state.impulse_sink``."""
    grid = config.grid
    width = config.damping_width

    def damp(state: State, params: Params):
        if not width:
            return state
        omega = state.omega
        factor = damping_factor(grid, width, omega.dtype)
        damped = omega * factor
        sink = state.impulse_sink + impulse(grid, omega - damped)
        return dataclasses.replace(state, omega=damped, impulse_sink=sink)

    return damp


def make_motion_stage(config: Config, ops: Operators):
    r"""``advance(state, params) -> state``: free bodies move rigidly over the step
    (:math:`X \mathrel{+}= \Delta t V`, the orientation by :meth:`~jvortex.bodies.pose.Pose.advance`),
    prescribed ones are read at :math:`t^{n+1}`; the exact clock advances
    (:func:`~jvortex.solver.state.advance_clock`) and the step count."""
    nd = config.ndim

    def advance(state: State, params: Params):
        dtype = state.clock.t0.dtype
        dt = params.dt.astype(dtype)
        clock, t_new = advance_clock(state.clock, state.t, dt)
        bodies = tuple(params.bodies)
        p = state.poses
        if bodies:
            moved = p.advance(dt)
            now = motion_poses(bodies, t_new, dtype, ndim=nd)
            pick = jnp.asarray([is_free(b) for b in bodies])
            p = jax.tree_util.tree_map(lambda a, b: jnp.where(pick.reshape((-1,) + (1,) * (a.ndim - 1)), a, b),
                                       moved, now)
        return dataclasses.replace(state, t=t_new, step=state.step + 1, poses=p, clock=clock)

    return advance


DEFAULTS = {
    "body_fields": make_body_fields_stage,
    "collisions": make_collision_stage,
    "free_bodies": make_free_body_stage,
    "penalization": make_penalization_stage,
    "diffusion": make_diffusion_stage,
    "transport": make_transport_stage,
    "forcing": None,
    "outflow": make_outflow_stage,
    "motion": make_motion_stage,
}


def build(config: Config, ops: Operators) -> dict:
    """Every stage of ``config`` built: the default's or the one its :class:`~jvortex.solver.config.Stages` names."""
    out = {}
    for name, default in DEFAULTS.items():
        builder = getattr(config.stages, name) or default
        out[name] = None if builder is None else builder(config, ops)
    return out

