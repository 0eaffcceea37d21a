r"""Vortex stretching: the three forms of the 3-D term.

A particle's vorticity obeys :math:`d\omega/dt = S` with, for a divergence-free :math:`\omega`, three
equal forms (Cottet & Koumoutsakos 2000, sec. 6.2; Winckelmans & Leonard 1993):

.. math::
   \text{classical:}\quad S_i = \omega_j\,\partial_j u_i, \qquad
   \text{transpose:}\quad S_i = \omega_j\,\partial_i u_j, \qquad
   \text{conservative:}\quad S_i = \partial_j(\omega_j u_i).

They differ once :math:`\nabla\cdot\omega \ne 0` (remeshing and the stretching itself let it drift):
the conservative form is :math:`S_\text{classical} + u\,(\nabla\cdot\omega)`, a divergence, so the
total vorticity :math:`\int\omega` changes only by what crosses the box's edge (to round-off on a
periodic grid, whose spectral divergence has no mean); the transpose form differs from the classical
one by :math:`\omega\times(\nabla\times u - \omega)`, which vanishes where the velocity's curl is the
vorticity. The velocity in the conservative form is the induced one (no free stream), as in the
others, which see only its gradient. :math:`\nabla u` and the divergence are spectral on periodic
grids and fourth-order differences otherwise.
The step's choice is ``Config.stretching``; its default and why are in its docstring.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jvortex.core.operators import central_difference_zero, fold_ends

HIGHEST = jax.lax.Precision.HIGHEST

FORMS = ("classical", "transpose", "conservative")

__all__ = ["FORMS", "from_gradient", "conservative_flux", "conservative_central", "check_form"]


def check_form(form: str) -> str:
    """``form`` if it names a stretching form (:data:`FORMS`), else a ``ValueError`` naming the choices."""
    if form not in FORMS:
        raise ValueError(f"stretching={form!r}: allowed values are {FORMS}")
    return form


def from_gradient(omega, grad_u, form: str):
    r"""The classical or transpose stretching from :math:`\nabla u` (``grad_u[i, j]`` =
    :math:`\partial_j u_i`, shape ``(3, 3, *shape)``): :math:`\omega_j\partial_j u_i` or
    :math:`\omega_j\partial_i u_j`. The contraction runs at ``precision=HIGHEST`` (never TF32)."""
    spec = {"classical": "j...,ij...->i...", "transpose": "j...,ji...->i..."}[form]
    return jnp.einsum(spec, omega, grad_u, precision=HIGHEST)


def conservative_flux(omega, u):
    r"""The flux :math:`F_{ij} = \omega_j u_i` whose divergence :math:`\partial_j F_{ij}` is the conservative
    stretching, shape ``(3, 3, *shape)``."""
    return jnp.einsum("j...,i...->ij...", omega, u, precision=HIGHEST)


def conservative_central(omega, u, spacing):
    r"""The conservative stretching :math:`S_i = \sum_j D_j(\omega_j u_i)` of a free-space field by second-order central
    differences with the flux zero beyond the box (as :math:`\omega` is), on the box and the node layer beyond it,
    that layer folded back onto the faces (:func:`~jvortex.core.operators.fold_ends`). Then, exactly (round-off),
    :math:`\sum S = 0` and :math:`\tfrac12\sum x\times S = \tfrac12\sum u\times\omega` (by parts:
    :math:`\sum x_k D_j F_{ij} = -\delta_{jk}\sum F_{ij}`), the budget the conservative free-space step
    (``Config(conservative=True)``) rests on. ``spacing``: the grid's three spacings."""
    flux = jnp.pad(conservative_flux(omega, u), ((0, 0), (0, 0)) + ((1, 1),) * 3)  # on the box + 1 layer
    out = jnp.stack([sum(central_difference_zero(flux[i, j], j, spacing[j]) for j in range(3)) for i in range(3)])
    for a in range(3):
        out = fold_ends(out, 1, axis=a + 1)
    return out
