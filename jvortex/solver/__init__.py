"""The solver: configuration, state, the staged step, rollouts and time-step selection."""

from jvortex.solver.step import *  # noqa: F401,F403
from jvortex.solver.step import __all__  # noqa: F401
