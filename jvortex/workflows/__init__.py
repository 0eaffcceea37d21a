"""Differentiable workflows built on the solver.

* :mod:`~jvortex.workflows.ensemble` — ``vmap`` and ``shard_map`` ensembles of runs;
* :mod:`~jvortex.workflows.optimize` — shape optimisation with optax;
* :mod:`~jvortex.workflows.gradcheck` — gradients against finite differences (Mosaic's check);
* :mod:`~jvortex.workflows.rollout` — how derivatives behave over long horizons.

Imports :mod:`jvortex.solver` and below.
"""
