"""Frozen dataclasses as JAX pytrees: every field a data leaf (differentiable, traced, batched)."""

from __future__ import annotations

import dataclasses

import jax

__all__ = ["pytree_dataclass"]


def pytree_dataclass(cls):
    """Register a frozen dataclass as a pytree whose fields are all data (no static metadata).

    ``jax.tree_util.register_dataclass`` with ``data_fields`` = every field; used for the pytrees of
    the package (``Params``, ``State``, ``Pose``, ``BodyFields``, ``Failure``, ...), which are
    ``@pytree_dataclass @dataclasses.dataclass(frozen=True)``.
    """
    fields = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=fields, meta_fields=[])
