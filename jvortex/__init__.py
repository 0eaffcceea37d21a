"""jvortex: a differentiable remeshed vortex particle method in JAX.

The public API is re-exported here explicitly.
"""

from .diagnostics import DIAGNOSTICS, make_diagnostics
from .grid import Grid
from .kernels import KERNELS, Kernel, get_kernel
from .operators import make_diffusion, make_gradient
from .poisson import make_velocity_solver
from .remesh import Remesher, make_remesher
from .solver import (
    Config,
    Params,
    State,
    Trajectory,
    dt_limits,
    init_state,
    make_params,
    make_simulate,
    make_step,
    simulate,
    stable_dt,
)
from .transport import SCHEMES

__version__ = "0.1.0"

__all__ = [
    "Config",
    "DIAGNOSTICS",
    "Grid",
    "KERNELS",
    "Kernel",
    "Params",
    "Remesher",
    "SCHEMES",
    "State",
    "Trajectory",
    "dt_limits",
    "get_kernel",
    "init_state",
    "make_diagnostics",
    "make_diffusion",
    "make_gradient",
    "make_params",
    "make_remesher",
    "make_simulate",
    "make_step",
    "make_velocity_solver",
    "simulate",
    "stable_dt",
]
