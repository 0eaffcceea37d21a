"""jvortex: a differentiable remeshed vortex particle method in JAX.

The public API is re-exported here explicitly; shapes live in
:mod:`jvortex.shapes`, level-set tools in :mod:`jvortex.levelset`, the
two-way coupling of free bodies in :mod:`jvortex.coupling` and the collision
model in :mod:`jvortex.collisions`, ensembles in :mod:`jvortex.ensemble`,
gradient checks in :mod:`jvortex.gradcheck`, shape optimisation in
:mod:`jvortex.optimize` and long-horizon gradients in :mod:`jvortex.rollout`.
"""

from . import collisions, coupling, ensemble, gradcheck, levelset, optimize, rollout, shapes
from .bodies import Body, ConstantVelocity, Fixed, Free, ImpulsiveStart, Kinematics, Oscillating, Rotating, Sliding
from .diagnostics import DIAGNOSTICS, force_coefficients, impulse_force, make_diagnostics, strouhal
from .grid import Grid
from .kernels import KERNELS, Kernel, get_kernel
from .operators import make_curl, make_diffusion, make_gradient
from .penalization import make_penalization
from .poisson import make_velocity_solver
from .remesh import Remesher, make_remesher
from .solver import (
    Checkpointing,
    Config,
    Params,
    State,
    Trajectory,
    check_bodies,
    checkpoint_plan,
    dt_limits,
    enforce_bodies,
    init_state,
    make_params,
    make_simulate,
    make_step,
    simulate,
    stable_dt,
)
from .transport import SCHEMES

__version__ = "0.2.0.dev0"

__all__ = [
    "Body",
    "Config",
    "ConstantVelocity",
    "DIAGNOSTICS",
    "Fixed",
    "Free",
    "Grid",
    "ImpulsiveStart",
    "Kinematics",
    "KERNELS",
    "Kernel",
    "Oscillating",
    "Params",
    "Remesher",
    "Rotating",
    "Sliding",
    "SCHEMES",
    "State",
    "Trajectory",
    "check_bodies",
    "collisions",
    "coupling",
    "ensemble",
    "gradcheck",
    "dt_limits",
    "enforce_bodies",
    "force_coefficients",
    "get_kernel",
    "impulse_force",
    "init_state",
    "levelset",
    "optimize",
    "rollout",
    "make_curl",
    "make_diagnostics",
    "make_diffusion",
    "make_gradient",
    "make_params",
    "make_penalization",
    "make_remesher",
    "make_simulate",
    "Checkpointing",
    "checkpoint_plan",
    "make_step",
    "make_velocity_solver",
    "shapes",
    "simulate",
    "stable_dt",
    "strouhal",
]
