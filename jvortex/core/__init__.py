"""The numerical method, without bodies: one concept a module.

* :mod:`~jvortex.core.grid` — the frozen, hashable :class:`~jvortex.core.grid.Grid`;
* :mod:`~jvortex.core.kernels` — the 1-D remeshing kernels (M4', Λ4,2, Λ6,4, linear);
* :mod:`~jvortex.core.remesh` — particles ↔ grid: interpolation and remeshing;
* :mod:`~jvortex.core.spectral` — wavenumbers and the transforms a step shares;
* :mod:`~jvortex.core.poisson` — velocity from vorticity (periodic and free-space Biot–Savart);
* :mod:`~jvortex.core.operators` — gradient, curl and diffusion on the grid;
* :mod:`~jvortex.core.transport` — Runge–Kutta transport of the particles;
* :mod:`~jvortex.core.diagnostics` — invariants, the Lagrangian CFL number, force post-processing.

Nothing here imports :mod:`jvortex.bodies`, :mod:`jvortex.solver` or above.
"""
