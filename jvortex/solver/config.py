r"""What fixes a simulation: the static :class:`Config`, the differentiable :class:`Params`, and the
grid operators a configuration builds (:func:`make_operators`).

The :class:`Config` is frozen and hashable: grid, kernel, scheme, remesher and every option that
changes array shapes or code paths, plus :class:`Stages`, the builders of the step's stages (a user
replaces one there without editing the step). The :class:`Params` pytree holds everything one may
differentiate: viscosity, time step, free stream, penalization parameter, the bodies (their shapes
and motions are pytrees) and gravity.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.bodies import collisions
from jvortex.bodies.fields import make_body_fields
from jvortex.bodies.motions import Body, is_free
from jvortex.bodies.outflow import check_width
from jvortex.bodies.penalization import make_penalization
from jvortex.core.grid import Grid
from jvortex.core.kernels import get_kernel
from jvortex.core.operators import Diffusion, make_curl, make_diffusion, make_gradient
from jvortex.core.poisson import UNBOUNDED_ORDERS, VelocitySolver, make_velocity_solver
from jvortex.core.pytrees import pytree_dataclass
from jvortex.core.remesh import METHODS, Remesher, make_remesher
from jvortex.core.split import AxisRemesher, make_axis_remesher
from jvortex.core.stretching import check_form
from jvortex.core.transport import get_scheme

__all__ = ["Config", "Stages", "Params", "make_params", "with_dimension", "Operators", "make_operators", "operators", "constants",
           "DEFAULT_LAMBDA", "MEAN_FLOWS", "STAGE_NAMES"]

MEAN_FLOWS = ("fixed", "momentum")
ADVECTIONS = ("auto", "tensor", "split")
#: the free-space 3-D reprojections (:attr:`Config.reprojection`)
REPROJECTIONS = ("box", "spectral", "compact")

#: the stages of a step, in the order :func:`jvortex.solver.step.make_step` runs them
STAGE_NAMES = ("body_fields", "collisions", "free_bodies", "penalization", "diffusion", "transport", "forcing",
               "outflow", "motion")


@dataclasses.dataclass(frozen=True)
class Stages:
    r"""Builders of the step's stages; ``None`` takes the default of :mod:`jvortex.solver.stages`.

    Each builder is called once as ``builder(config, ops)`` (``ops`` the :class:`Operators`) and returns
    the stage, a pure function of explicit pytrees with the signature of its default:

    * ``body_fields(state, params) -> BodyFields | None`` (:func:`~jvortex.solver.stages.make_body_fields_stage`);
    * ``collisions(state, params, fields) -> Contacts``;
    * ``free_bodies(state, params, fields, u, contacts) -> (state, fields)``;
    * ``penalization(state, params, fields, u) -> state``;
    * ``diffusion(state, params, spectrum) -> (state, spectrum)`` (half a step);
    * ``transport(state, params, spectrum) -> state``;
    * ``forcing(state, params) -> state`` (no default: none);
    * ``outflow(state, params) -> state``;
    * ``motion(state, params) -> state`` (poses and clock).

    ``spectrum`` is ``rfftn`` of ``state.omega`` over the grid axes when a stage has it (periodic grids),
    else ``None``. Builders must be hashable (plain functions are).
    """

    body_fields: Callable | None = None
    collisions: Callable | None = None
    free_bodies: Callable | None = None
    penalization: Callable | None = None
    diffusion: Callable | None = None
    transport: Callable | None = None
    forcing: Callable | None = None
    outflow: Callable | None = None
    motion: Callable | None = None

    def __post_init__(self):
        for name in STAGE_NAMES:
            b = getattr(self, name)
            if b is not None and not callable(b):
                raise ValueError(f"Stages.{name}={b!r}: expected a builder, builder(config, ops) -> stage")


@dataclasses.dataclass(frozen=True)
class Config:
    r"""Static configuration: everything that fixes shapes and code paths.

    Attributes:
      grid: the :class:`~jvortex.core.grid.Grid`.
      kernel: remeshing/interpolation kernel (``"m4p"``, ``"lambda42"``, ``"lambda64"``, ``"linear"``).
      scheme: time integrator (``"rk2"`` Heun, ``"rk4"``, ``"euler"``).
      advection: ``"tensor"``: Runge-Kutta transport (``scheme``) remeshed with the tensor-product kernel
        (:mod:`jvortex.core.remesh`); ``"split"``: dimension-split transport, one 1-D remesh per axis and
        sub-step in the midpoint velocity, Strang-ordered (:mod:`jvortex.core.split`; ``scheme`` and ``remesh``
        do not apply); ``"auto"`` (default): split in 3-D, tensor in 2-D (:attr:`split_transport`). The split
        step is second order in time (Lambda4,2 at 64^2: errors 2.9e-4 / 8.4e-5 / 2.2e-5 at dt 0.04 / 0.02 / 0.01,
        against the tensor RK2 step's 4.7e-4 / 1.6e-4 / 5.0e-5) and at the kernel's order in space; a 2-D step
        costs 1.25-1.65x less than the tensor form's at 256^2-512^2, a 3-D step 2.3-3.8x less at 64^3 and about the
        same at 48^3 (``jvortex bench split``). In 3-D it matches the tensor RK2 step on every 3-D case (the
        Taylor-Green vortex at 48^3 and 64^3, the ABC flow, the vortex ring; README "3-D") at a quarter of the
        time at 64^3, so it is the 3-D default; the 2-D validations were measured with the tensor step and are
        not rerun with the split one yet, so 2-D keeps the tensor step. Use ``"tensor"`` with ``scheme="rk4"``
        where a time error below second order matters (the ``abc-flow`` convergence slopes).
      remesh: ``"stencil"`` (scatter-free, default) or ``"scatter"``.
      max_shift: stencil form: the largest particle excursion in cells beyond
        the common shift; :func:`~jvortex.solver.timestep.stable_dt` respects it and a step that
        exceeds it fails (:mod:`jvortex.solver.errors`).
      poisson_order, poisson_sigma: regularisation of the unbounded (and mixed periodic/unbounded) Green's
        function: order (2-D: 2, 4, 6; 3-D: 2, 4; ``None``: the highest) and
        smoothing radius in grid spacings.
      smoothing: half-width :math:`\varepsilon/h` of the bodies' smoothed
        Heaviside :math:`\chi = H_\varepsilon(\phi)`, in grid spacings (>= 1).
      mask_shift: the mask is :math:`\chi = H_\varepsilon(\phi - s\varepsilon)`; the
        default ``s = 1`` puts its support inside the body (:math:`\phi > 0`),
        so that with :math:`\lambda\Delta t \gg 1` no-slip holds at the true
        surface and not :math:`\varepsilon` outside it (``s = 0``: the centred
        mask, whose body is effectively :math:`\approx\varepsilon` thicker; see
        the README's cylinder study).
      splitting_correction: move the masks' support out by the slip length of the penalization-diffusion
        splitting, :math:`\beta\sqrt{\nu\Delta t}` with :math:`\beta = -\zeta(1/2)/\sqrt\pi \approx 0.824`
        (:func:`jvortex.bodies.fields.splitting_slip`): the vorticity diffuses into a body for a whole step
        before the penalization removes it, which leaves the no-slip surface that far inside the body
        Default ``False``: the cylinder validations were measured without it (see the README: on a cylinder
        centred on a node with a whole number of cells in its radius, any outward move of the support adds the
        lattice points on the circle to the rigid region, which raises the high-Re drag by 3-10 %, while
        off-lattice placements barely change); the free-body and low-Re cases turn it on.
      penalization_iterations: penalization updates per step (each one solves
        the velocity again); one is the standard scheme, more drive the slip
        inside the bodies geometrically to zero within the step.
      damping_width: outflow band in cells along every unbounded edge where
        vorticity is damped (:mod:`jvortex.bodies.outflow`); 0 for none.
      mean_flow: periodic boxes: ``"fixed"`` keeps the box-mean velocity at
        :math:`U_\infty` (zero net volume flux relative to it, like a closed
        vessel); ``"momentum"`` lets it absorb the free bodies' excess momentum
        so that :math:`\rho_f|\Omega|\bar u + \sum_i(\rho_i - \rho_f)|S_i|V_i`
        is conserved (a periodic suspension whose net weight is carried by the
        mean pressure gradient).
      collision_range: the range :math:`\varepsilon_c` of the collision force
        (:mod:`jvortex.bodies.collisions`) in grid spacings (>= 1).
      collision_stiffness: the coefficient :math:`c` of
        :math:`\kappa_{ij} = c\,v_{ij}^2` (:func:`jvortex.bodies.collisions.level_set_collisions`).
      stretching: 3-D: the form of the stretching term (:mod:`jvortex.core.stretching`): ``"classical"``
        :math:`(\omega\cdot\nabla)u`, ``"transpose"`` :math:`(\nabla u)^T\omega` or ``"conservative"``
        :math:`\nabla\cdot(\omega\otimes u)`. With the reprojection every step (the default; measured with
        ``reprojection="spectral"``) the three conserve alike on the cases measured (a free-space Gaussian ring,
        a/R 0.2, Re_Gamma 1000, 40 x 40 x 48, 200 steps:
        impulse within 5.6e-5 / 1.5e-4 / 5.5e-5 (classical / transpose / conservative) and total vorticity within
        9e-9 / 8e-9 / 5e-8 of max|omega| x volume; the Taylor-Green vortex at 32^3: nu
        int|omega|^2 within 4.43 % of the DNS to t = 3 for all three). Without it only the conservative and
        transpose forms keep the total vorticity of a non-solenoidal field (``tests/core/test_stretching.py``).
        ``None`` (default): the classical form, in which every 3-D figure was measured, or the conservative one with
        ``conservative=True``.
      dealias: 3-D periodic grids: the stretching term :math:`(\omega\cdot\nabla)u`, a product formed on the
        nodes, is cut to the 2/3 rule's band (:func:`jvortex.core.spectral.two_thirds_mask`) before the
        particles take it. Without it the grid-scale modes of an unresolved flow grow without bound (the
        Taylor-Green vortex at Re 1600 blows up at t = 4-5 at 16^3-64^3, with its energy above the initial
        value; README "3-D"). No effect in 2-D or on unbounded grids.
      reproject_every: 3-D: every this many steps the vorticity is made solenoidal,
        :math:`\omega \leftarrow \omega - \nabla\Delta^{-1}(\nabla\cdot\omega)`: the remeshing and the stretching
        let :math:`\nabla\cdot\omega` drift, and the velocity solve ignores that part. Periodic grids: in the
        diffusion's spectral passes (:func:`jvortex.core.spectral.solenoidal`, no transform of its own); free
        space: with the first velocity solve of the step, through the same zero-padded transform and a
        band-limited Green's function (:meth:`jvortex.core.poisson.VelocitySolver.solenoidal_part`) or in the box
        (``reprojection``); mixed periodic/unbounded grids: in the box, spectral along the periodic axes
        (:func:`jvortex.core.reprojection.box_solenoidal`). ``0``: never; ``None`` (default): ``1``. No effect in 2-D.
      reprojection: unbounded and mixed 3-D grids, the reprojection's form. ``"box"`` (default, the only one on
        mixed grids,
        :func:`jvortex.core.reprojection.box_solenoidal`): the potential zero on the box's outer node layer,
        central differences in conservation form, so the node sum of the vorticity and the linear impulse are kept
        to round-off and the faces do not feed the correction back; second order. ``"spectral"``: the whole-space
        projection with a band-limited Green's function (:meth:`jvortex.core.poisson.VelocitySolver.solenoidal_part`),
        which removes a resolved gradient field to round-off but spreads its correction to the faces, where
        cropping feeds it back: on a Gaussian ring (a/R 0.2, a/h 2, float64, inviscid, 500 steps of 0.01, a box
        4 cores + 0.2 wide) the vorticity on the faces grew to 38 % of the peak, the total vorticity drifted
        5.3e-6 of max|omega| x volume and the impulse 4.7e-3; with ``"box"``: 0.6 %, 7.5e-8 and 1.9e-4 (README "3-D").
        ``"compact"`` (unbounded 3-D grids): :func:`jvortex.core.reprojection.compact_solenoidal`, the central
        divergence zero on every lattice node, the faces and the layer beyond them included, the impulse kept, by
        conjugate gradients (about 10x the box form's cost). ``None`` (default): ``"box"``, or ``"compact"`` with
        ``conservative=True``.
      conservative: unbounded 3-D grids: the step that conserves the node sum of the vorticity and the linear impulse
        to round-off and to the time step's error (README "3-D", "Conservation"): the stretching in conservative
        form and the velocity's curl by second-order central differences (``make_velocity_solver(curl="central")``,
        :func:`jvortex.core.stretching.conservative_central`), the compact reprojection every step and on the
        predictor, the predictor by the split sub-steps themselves, the sub-steps' midpoint rule by central
        differences and what they remesh beyond a face folded back onto it (``make_axis_remesher(conservative=True)``).
        The velocity is second order in h (the default kernel's curl: order ``poisson_order``) and a step costs
        about 2x the default's. Needs the dimension-split transport and ``reproject_every`` 1 (or None).
      stages: :class:`Stages`, builders that replace stages of the step (default: none replaced).
    """

    grid: Grid
    kernel: str = "m4p"
    scheme: str = "rk2"
    advection: str = "auto"
    remesh: str = "stencil"
    max_shift: int = 2
    poisson_order: int | None = None
    poisson_sigma: float = 2.0
    smoothing: float = 1.5
    mask_shift: float = 1.0
    splitting_correction: bool = False
    penalization_iterations: int = 1
    damping_width: int = 0
    mean_flow: str = "fixed"
    collision_range: float = 2.0
    collision_stiffness: float = collisions.LEVEL_SET_STIFFNESS
    stretching: str | None = None
    dealias: bool = True
    reproject_every: int | None = None
    reprojection: str | None = None
    conservative: bool = False
    stages: Stages = Stages()

    def __post_init__(self):
        if not isinstance(self.grid, Grid):
            raise ValueError(f"grid={self.grid!r}: expected a jvortex.Grid")
        get_kernel(self.kernel)
        get_scheme(self.scheme)
        if self.advection not in ADVECTIONS:
            raise ValueError(f"advection={self.advection!r}: allowed values are {ADVECTIONS}")
        if self.remesh not in METHODS:
            raise ValueError(f"remesh={self.remesh!r}: allowed values are {METHODS}")
        if isinstance(self.max_shift, bool) or int(self.max_shift) != self.max_shift or self.max_shift < 1:
            raise ValueError(f"max_shift={self.max_shift!r}: must be an integer >= 1")
        # builds (and so checks) the remesher for grid size vs kernel support
        make_remesher(self.grid, self.kernel, self.remesh, self.max_shift)
        if not self.grid.all_periodic:
            allowed = UNBOUNDED_ORDERS[self.grid.ndim]
            if self.poisson_order is not None and self.poisson_order not in allowed:
                raise ValueError(f"poisson_order={self.poisson_order!r}: allowed values in {self.grid.ndim}-D are "
                                 f"{allowed} (or None for the highest)")
            if not (self.poisson_sigma > 0 and math.isfinite(self.poisson_sigma)):
                raise ValueError(f"poisson_sigma={self.poisson_sigma!r}: must be a positive number of grid spacings")
        if not (math.isfinite(self.smoothing) and self.smoothing >= 1.0):
            raise ValueError(f"smoothing={self.smoothing!r}: the smoothing half-width is in grid spacings and must be "
                             ">= 1 (a width below the grid spacing does not resolve the body's edge)")
        if not (math.isfinite(self.mask_shift) and 0.0 <= self.mask_shift <= 1.0):
            raise ValueError(f"mask_shift={self.mask_shift!r}: must be in [0, 1] (in units of the smoothing width)")
        if not isinstance(self.splitting_correction, bool):
            raise ValueError(f"splitting_correction={self.splitting_correction!r}: expected True or False")
        if int(self.penalization_iterations) != self.penalization_iterations or self.penalization_iterations < 1:
            raise ValueError(f"penalization_iterations={self.penalization_iterations!r}: must be an integer >= 1")
        if int(self.damping_width) != self.damping_width:
            raise ValueError(f"damping_width={self.damping_width!r}: must be an integer number of cells")
        check_width(self.grid, self.damping_width)
        if self.mean_flow not in MEAN_FLOWS:
            raise ValueError(f"mean_flow={self.mean_flow!r}: allowed values are {MEAN_FLOWS}")
        if self.mean_flow == "momentum" and not self.grid.all_periodic:
            raise ValueError("mean_flow='momentum' needs a periodic grid (in an unbounded box the fluid at infinity "
                             "takes the momentum)")
        if not (math.isfinite(self.collision_range) and self.collision_range >= 1.0):
            raise ValueError(f"collision_range={self.collision_range!r}: the collision range is in grid spacings and "
                             "must be >= 1 (a range below the grid spacing is not resolved)")
        if not (math.isfinite(self.collision_stiffness) and self.collision_stiffness > 0):
            raise ValueError(f"collision_stiffness={self.collision_stiffness!r}: must be finite and > 0")
        if self.stretching is not None:
            check_form(self.stretching)
        if not isinstance(self.conservative, bool):
            raise ValueError(f"conservative={self.conservative!r}: expected True or False")
        if self.conservative:
            if self.grid.ndim != 3 or not self.grid.all_unbounded:
                raise ValueError(f"conservative=True: the conservative step is for unbounded 3-D grids "
                                 f"(grid.boundary={self.grid.boundary!r}, ndim={self.grid.ndim})")
            if not self.split_transport:
                raise ValueError(f"conservative=True needs the dimension-split transport (advection={self.advection!r}: "
                                 "use 'auto' or 'split')")
            if self.reproject_period != 1:
                raise ValueError(f"conservative=True reprojects every step (reproject_every={self.reproject_every!r}: "
                                 "leave it None or set 1)")
            for name, value, own in (("stretching", self.stretching, "conservative"),
                                     ("reprojection", self.reprojection, "compact")):
                if value not in (None, own):
                    raise ValueError(f"{name}={value!r}: conservative=True takes {name}={own!r} (leave it None)")
        if not isinstance(self.dealias, bool):
            raise ValueError(f"dealias={self.dealias!r}: expected True or False")
        mixed = not (self.grid.all_periodic or self.grid.all_unbounded)
        if self.reproject_every is not None and (
                isinstance(self.reproject_every, bool) or int(self.reproject_every) != self.reproject_every
                or self.reproject_every < 0):
            raise ValueError(f"reproject_every={self.reproject_every!r}: must be an integer >= 0 (0: never) or None")
        if self.reprojection is not None and self.reprojection not in REPROJECTIONS:
            raise ValueError(f"reprojection={self.reprojection!r}: allowed values are {REPROJECTIONS} (or None)")
        if self.grid.ndim == 3 and mixed and self.reprojection == "compact" and self.reproject_period > 0:
            raise ValueError(f"reprojection='compact': unbounded 3-D grids only (grid.boundary={self.grid.boundary!r}); "
                             "use reprojection='box' (the default) on mixed grids")
        if self.grid.ndim == 3 and mixed and self.reprojection == "spectral" and self.reproject_period > 0:
            raise ValueError(f"reprojection={self.reprojection!r}: the whole-space spectral reprojection is not "
                             f"implemented on mixed periodic/unbounded grids (grid.boundary={self.grid.boundary!r}); "
                             "use reprojection='box' (the default) or reproject_every=0")
        if not isinstance(self.stages, Stages):
            raise ValueError(f"stages={self.stages!r}: expected a jvortex.Stages")

    @property
    def ndim(self) -> int:
        """The space dimension of the grid."""
        return self.grid.ndim

    @property
    def reproject_period(self) -> int:
        """The steps between two reprojections (0: never): ``reproject_every``, or 1 for ``None``."""
        return 1 if self.reproject_every is None else int(self.reproject_every)

    @property
    def stretching_form(self) -> str:
        """The stretching form the step uses: ``stretching``, or ``"conservative"`` with ``conservative=True`` and
        ``"classical"`` otherwise when it is ``None``."""
        if self.stretching is not None:
            return self.stretching
        return "conservative" if self.conservative else "classical"

    @property
    def reprojection_form(self) -> str:
        """The free-space reprojection the step uses: ``reprojection``, or ``"compact"`` with ``conservative=True``
        and ``"box"`` otherwise when it is ``None``."""
        if self.reprojection is not None:
            return self.reprojection
        return "compact" if self.conservative else "box"

    @property
    def split_transport(self) -> bool:
        """Whether the step transports by dimension splitting: ``advection="split"``, or ``"auto"`` in 3-D."""
        return self.advection == "split" or (self.advection == "auto" and self.grid.ndim == 3)

    @property
    def omega_shape(self) -> tuple[int, ...]:
        """The shape of the vorticity: ``grid.shape`` in 2-D, ``(3, *grid.shape)`` in 3-D."""
        return self.grid.shape if self.grid.ndim == 2 else (3,) + self.grid.shape



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    r"""Differentiable parameters (a pytree of arrays).

    Attributes:
      nu: kinematic viscosity (> 0).
      dt: time step (> 0).
      u_inf: free-stream velocity, shape ``(ndim,)``; ``None``: at rest, in the dimension of the grid
        the step runs on (:func:`make_params` without a free stream, a gravity or ``ndim``).
      lam: penalization parameter :math:`\lambda` (> 0; ``None`` without bodies).
      bodies: a tuple of :class:`~jvortex.bodies.motions.Body` (shapes and motions
        are pytrees: their parameters are differentiable leaves; a
        :class:`~jvortex.bodies.motions.Free` motion gives a free body's initial
        conditions and density).
      gravity: the acceleration of gravity ``(ndim,)`` acting on free bodies
        (less buoyancy: :mod:`jvortex.bodies.coupling`); ``None``: zero.
    """

    nu: Any
    dt: Any
    u_inf: Any
    lam: Any = None
    bodies: tuple = ()
    gravity: Any = None


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


#: the default penalization parameter with bodies: with the implicit update any :math:`\lambda\Delta t \gg 1`
#: makes the velocity rigid inside the body
DEFAULT_LAMBDA = 1e8


def make_params(nu, dt, u_inf=None, *, ndim: int | None = None, dtype=None, bodies=(), lam=None,
                gravity=None) -> Params:
    r"""Build :class:`Params`, checking concrete values (traced ones are checked by the run:
    :mod:`jvortex.solver.errors`).

    The dimension is ``ndim`` when given, else the length of ``u_inf`` or of ``gravity``, else the bodies' shapes'
    dimension: ``make_params(nu, dt, (0, 0, 0))`` is a 3-D free stream, ``make_params(nu, dt, ndim=3)`` a 3-D flow
    at rest. With none of them,
    ``make_params(nu, dt)`` is a flow at rest in the dimension of the grid it runs on: ``u_inf`` and ``gravity``
    are ``None`` and the step reads them as zeros of its grid's dimension (:func:`with_dimension`), so the
    same call serves a 2-D and a 3-D step.

    ``lam`` defaults to :data:`DEFAULT_LAMBDA` (``1e8``) when there are
    bodies: with the implicit update any :math:`\lambda\Delta t \gg 1` makes
    the velocity rigid inside the body.

    ``gravity`` (default zero) is the acceleration of gravity on free bodies.

    Raises:
      ValueError: for non-positive or non-finite ``nu``, ``dt`` or ``lam``, a
        ``u_inf`` or ``gravity`` of the wrong length, ``bodies`` that are not
        bodies or not of the flow's dimension, or a free body whose density is not finite and > 0.
    """
    dtype = dtype or jnp.result_type(float)
    bodies = tuple(bodies)
    # with nothing that has a dimension, it is the grid's, at the step
    at_rest = ndim is None and u_inf is None and gravity is None and not bodies
    if ndim is None:
        given = [np.shape(v)[-1] for v in (u_inf, gravity) if v is not None and np.ndim(v) >= 1]
        given += [b.shape.ndim for b in bodies if isinstance(b, Body)]
        ndim = given[0] if given else 2
        if ndim not in (2, 3):
            raise ValueError(f"u_inf={u_inf!r}, gravity={gravity!r}: a free stream or gravity has 2 or 3 components")
    elif ndim not in (2, 3):
        raise ValueError(f"ndim={ndim!r}: allowed values are 2 and 3")
    for name, v in (("nu", nu), ("dt", dt)):
        if _is_concrete(v):
            arr = np.asarray(v)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"{name}={v!r}: must be finite and > 0")
    if u_inf is None:
        u_inf = jnp.zeros(ndim, dtype)
    u_inf = jnp.asarray(u_inf, dtype)
    if u_inf.shape[-1:] != (ndim,):
        raise ValueError(f"u_inf={u_inf!r}: expected shape ({ndim},)")
    if _is_concrete(u_inf) and not np.all(np.isfinite(np.asarray(u_inf))):
        raise ValueError(f"u_inf={u_inf!r}: must be finite")
    bodies = tuple(bodies)
    for i, b in enumerate(bodies):
        if not isinstance(b, Body):
            raise ValueError(f"bodies[{i}]={b!r}: expected a jvortex.Body")
        if b.shape.ndim != ndim:
            raise ValueError(f"bodies[{i}].shape={b.shape!r} is {b.shape.ndim}-D but the flow is {ndim}-D (from "
                             f"ndim={ndim!r}, u_inf, gravity or the first body): every body has the flow's dimension")
        if is_free(b) and _is_concrete(b.motion.density):
            rho = np.asarray(b.motion.density, dtype=float)
            if not (np.all(np.isfinite(rho)) and np.all(rho > 0)):
                raise ValueError(f"bodies[{i}].motion.density={b.motion.density!r}: the density ratio rho_s/rho_f "
                                 "must be finite and > 0 (it fixes the mass, which must be positive)")
    gravity = jnp.zeros(ndim, dtype) if gravity is None else jnp.asarray(gravity, dtype)
    if gravity.shape != (ndim,):
        raise ValueError(f"gravity={gravity!r}: expected shape ({ndim},)")
    if _is_concrete(gravity) and not np.all(np.isfinite(np.asarray(gravity))):
        raise ValueError(f"gravity={gravity!r}: must be finite")
    if bodies and lam is None:
        lam = DEFAULT_LAMBDA
    if lam is not None:
        if _is_concrete(lam):
            arr = np.asarray(lam)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"lam={lam!r}: the penalization parameter must be finite and > 0")
        lam = jnp.asarray(lam, dtype)
    if at_rest:
        u_inf = gravity = None
    return Params(jnp.asarray(nu, dtype), jnp.asarray(dt, dtype), u_inf, lam, bodies, gravity)


def with_dimension(params: Params, ndim: int) -> Params:
    r"""``params`` with a ``None`` free stream or gravity (a flow at rest, from ``make_params(nu, dt)``) made
    zeros of shape ``(ndim,)`` in the dtype of ``params.nu`` (shared by the members of an ensemble: unmapped);
    the other parameters as they are."""
    if params.u_inf is not None and params.gravity is not None:
        return params
    zeros = jnp.zeros((ndim,), jnp.result_type(params.nu))
    return dataclasses.replace(params, u_inf=zeros if params.u_inf is None else params.u_inf,
                               gravity=zeros if params.gravity is None else params.gravity)


@dataclasses.dataclass(frozen=True)
class Operators:
    r"""The grid operators of a configuration, built once by :func:`make_operators` (no arrays inside,
    except an optional explicit ``green``: a traced argument of the compiled program).

    Attributes:
      config: the :class:`Config`.
      velocity: the :class:`~jvortex.core.poisson.VelocitySolver` (:math:`u = \nabla\times(-\Delta)^{-1}\omega`).
      remesher: the :class:`~jvortex.core.remesh.Remesher`.
      axis_remesher: the 1-D :class:`~jvortex.core.split.AxisRemesher` of the dimension-split transport.
      diffusion: the :class:`~jvortex.core.operators.Diffusion` (``diffusion(omega, nu_dt)``).
      gradient: ``gradient(f)`` (spectral on periodic grids, 4th-order differences otherwise).
      gradient_fd: ``gradient(f)`` by 4th-order differences on any grid (cheap; error messages).
      curl: the 4th-order finite-difference curl (penalization corrections).
      body_fields: ``fields(bodies, state_poses, t, dtype)`` (:func:`~jvortex.bodies.fields.make_body_fields`).
      penalize: the penalization update (:func:`~jvortex.bodies.penalization.make_penalization`).
      green: the unbounded kernel's transform to use (``None``: the cached constant of the velocity solver).
      potential: the unbounded 3-D reprojection's Green's function transform
        (:meth:`~jvortex.core.poisson.VelocitySolver.solenoidal_part`; ``None``: the cached constant).
    """

    config: Any
    velocity: VelocitySolver
    remesher: Remesher
    axis_remesher: AxisRemesher
    diffusion: Diffusion
    gradient: Callable
    gradient_fd: Callable
    curl: Callable
    body_fields: Callable
    penalize: Callable
    green: Any = None
    potential: Any = None

    def solve(self, omega, u_inf=None):
        r"""The velocity :math:`u = U_\infty + \nabla\times(-\Delta)^{-1}\omega` on the grid (``u_inf=None``: without :math:`U_\infty`)."""
        u = self.velocity(omega, self.green)
        if u_inf is None:
            return u
        nd = self.config.ndim
        return u + jnp.asarray(u_inf).astype(u.dtype).reshape((nd,) + (1,) * nd)

    def with_constants(self, consts) -> "Operators":
        """These operators with the constants ``consts`` (:func:`constants`) as traced arguments."""
        if consts is None:
            return self
        return dataclasses.replace(self, green=consts.get("green"), potential=consts.get("potential"))


def make_operators(config: Config, consts=None) -> Operators:
    """The :class:`Operators` of ``config``; ``consts`` (from :func:`constants`, e.g. traced arguments of a
    compiled step) replace the cached constants. Safe inside ``jit``/``grad``/``vmap``."""
    return operators(config).with_constants(consts)


@functools.lru_cache(maxsize=64)
def operators(config: Config) -> Operators:
    """The :class:`Operators` of ``config``, cached per configuration. They hold no arrays (constants are
    generated in the program or handed over per dtype by :func:`constants`), so one cache serves float32
    and float64 runs alike."""
    grid = config.grid
    return Operators(
        config=config,
        velocity=make_velocity_solver(grid, config.poisson_order, config.poisson_sigma,
                                      "central" if config.conservative else "kernel"),
        remesher=make_remesher(grid, config.kernel, config.remesh, config.max_shift),
        axis_remesher=make_axis_remesher(grid, config.kernel, config.max_shift, config.conservative),
        diffusion=make_diffusion(grid),
        gradient=make_gradient(grid),
        gradient_fd=make_gradient(grid, method="fd"),
        curl=make_curl(grid),
        body_fields=make_body_fields(grid, config.smoothing, config.mask_shift),
        penalize=make_penalization(grid),
    )


def constants(config: Config, dtype) -> dict:
    """The large constants of ``config``'s step in ``dtype`` (cached per dtype): ``{"green": ...}``, the
    free-space kernel transform, on unbounded grids, and ``"potential"``, the reprojection's Green's function
    transform, on unbounded 3-D grids that reproject with ``reprojection="spectral"``; ``{}`` on periodic grids, whose wavenumbers are
    generated in the program. Pass them into a compiled step (:func:`make_operators`) instead of
    letting the trace bake them in."""
    velocity = operators(config).velocity
    out = {}
    green = velocity.constants(dtype)
    if green is not None:
        out["green"] = green
    if config.ndim == 3 and config.grid.all_unbounded and config.reproject_period > 0 and config.reprojection_form == "spectral":
        out["potential"] = velocity.potential_constants(dtype)
    return out
