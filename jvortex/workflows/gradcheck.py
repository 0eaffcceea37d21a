r"""Directional gradient check: reverse-mode derivatives against central differences.

For a scalar :math:`J(x)` of a pytree :math:`x` and unit directions
:math:`d_k`, :math:`k = 1..K` (:math:`\|d_k\| = 1` over all the floating
leaves together), :func:`directional_check` compares

.. math::

   a_k = \langle \nabla J(x), d_k\rangle \quad\text{(reverse mode, ``jax.grad``)},\qquad
   f_k(\varepsilon) = \frac{J(x + h d_k) - J(x - h d_k)}{2h},\quad h = \varepsilon s,

where :math:`s` is the RMS of :math:`x` over its floating elements (or a
given scale), through

.. math::

   r_k(\varepsilon) = \frac{|f_k - a_k|}{\max(|f_k|, |a_k|)},\qquad
   \cos(\varepsilon) = \frac{\sum_k f_k a_k}{\|f\|\,\|a\|}.

:math:`\cos` is the cosine between the finite-difference gradient and the
reverse-mode gradient projected onto the span of the directions (Mosaic's
"subspace cosine"); it is blind to a gradient that is off by a constant
factor, which :math:`r_k` sees. The summary follows Mosaic: the **best-ε
median relative error** :math:`\min_\varepsilon \operatorname{median}_k r_k(\varepsilon)`,
the ε that attains it, and the best cosine :math:`\max_\varepsilon \cos(\varepsilon)`.
Central differences err by :math:`O(h^2)` (truncation) and by
:math:`O(\epsilon_{\rm mach}|J|/h)` (round-off), so the relative error
against ε is a U-curve and the sweep finds its bottom.

Reference: the Mosaic benchmark of differentiable physics solvers (Rehmann,
Häfner & Zimmermann, "Mosaic: A Benchmark Suite for Differentiable Physics
Solvers", arXiv:2606.27895; https://github.com/pasteurlabs/mosaic). What its
``gradient/fd_check`` experiment of the ``ns-grid`` problem does, as read
from its sources in the stored copy of the repository:

* ``mosaic/benchmarks/problems/shared/gradient.py`` (``_vjp_grad``,
  ``_fd_vjp_arrays``, ``fd_check``, ``_fd_cosine``): the objective is
  ``sum(output**2)`` of the solver's output, the final velocity field
  ("a kinetic-energy-like loss ... so that the gradient is non-trivial for
  divergence-free / momentum-conserving solvers"), differentiated with
  respect to the initial velocity ``v0``; ``ic_scale`` is the RMS of the
  initial field and the step is ``abs_eps = eps * ic_scale``; the
  directions are ``jax.random.split(PRNGKey(seed), n_dirs)``, one standard
  normal float32 array per key normalised to unit L2 norm
  (``random_direction`` in ``mosaic/benchmarks/core/experiment.py``), with
  ``seed`` the initial condition's seed (42); plain central differences
  ``sum(out(x+h d)**2 - out(x-h d)**2) / (2h)`` in the solver's precision
  (float32) — no Richardson extrapolation, complex step or float64
  reference; relative error ``|fd - vjp| / max(|fd|, |vjp|, 1e-30)`` per
  direction; cosine across the directions, per ε.
* ``mosaic/benchmarks/core/status_checks.py`` (``FdCheckSummary``,
  ``min_cosine``, ``max_rel_err``): ``best_cosine`` is the maximum over ε,
  ``best_rel_err`` the minimum over ε of the median over directions; the
  pass marks of ``ns-grid`` are ``min_cosine(0.99)``, ``max_rel_err(1e-3)``
  and ``rel_err_peer_outlier(50)`` (``problems/navier_stokes_grid/config.py``).
* ``problems/navier_stokes_grid/config.py`` / ``experiments.py``: the
  check runs the ``multimode`` initial condition, seed 42, with N = 16,
  ν = 0.001, Δt = 0.05, 20 steps, ``eps_values = [5, 1, 0.1, 0.01, 1e-3,
  1e-4]`` (:data:`MOSAIC_EPSILONS`) and 20 directions.
* ``problems/navier_stokes_grid/ics.py`` (``_multimode``): a stream function
  with a Gaussian ring spectrum :math:`\exp(-\tfrac12((|k| - 2)/0.5)^2)`,
  uniform random phases (seed 42), made Hermitian and mean-free, velocity
  :math:`(\partial_y\psi, -\partial_x\psi)` on :math:`[0, 2\pi)^2`, scaled to
  a maximum speed of 0.3, float32, shape ``(N, N, 1, 2)``
  (:func:`mosaic_multimode`). Its RMS is 0.0713, so ε = 5 is a step of 0.36,
  as Mosaic's own note on the lattice-Boltzmann solvers says ("ε ≥ 5
  (abs_eps ≥ 0.36)").
* The jax-cfd tesseract (``mosaic/tesseracts/navier-stokes-grid/jax-cfd``):
  the output ``result`` is the final collocated velocity, the shape of ``v0``.

:func:`mosaic_problem` poses the same objective for jvortex: the velocity
``v0`` becomes the vorticity :math:`\omega_0 = \partial_x v_y - \partial_y v_x`
(spectral) and a free stream equal to its box mean; 20 steps of
:func:`jvortex.make_simulate` with the default :class:`jvortex.Config`
(M4′, RK2, stencil remeshing); the final velocity is
:math:`u = U + \nabla\times(-\Delta)^{-1}\omega`, and :math:`J = \sum u^2`.
The curl discards the divergent part of a direction just as the other
solvers' pressure projection does. :func:`mosaic_check` runs the check.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "MOSAIC_EPSILONS",
    "MOSAIC_PASS",
    "DirectionalCheck",
    "directional_check",
    "random_directions",
    "mosaic_multimode",
    "mosaic_problem",
    "mosaic_check",
]

#: Mosaic's ε sweep for ``ns-grid`` ``gradient/fd_check`` (relative to the RMS of the initial field).
MOSAIC_EPSILONS = (5.0, 1.0, 1e-1, 1e-2, 1e-3, 1e-4)
#: Mosaic's pass marks: best cosine >= 0.99, best-ε median relative error <= 1e-3.
MOSAIC_PASS = {"min_cosine": 0.99, "max_rel_error": 1e-3}


@dataclasses.dataclass(frozen=True, eq=False)
class DirectionalCheck:
    """The outcome of :func:`directional_check` (numpy arrays, host side).

    Attributes:
      value: :math:`J(x)`.
      dtype: the floating dtype(s) of ``x``.
      epsilons: the relative steps ε, shape ``(E,)``.
      steps: the steps :math:`h = \\varepsilon s` applied, ``(E,)``.
      ad: reverse-mode directional derivatives :math:`a_k`, ``(K,)``.
      fd: central differences :math:`f_k(\\varepsilon)`, ``(E, K)``.
      rel_error: :math:`r_k(\\varepsilon)`, ``(E, K)``.
      median_rel_error: the median over directions, ``(E,)``.
      cosine: the cosine of ``fd[e]`` and ``ad`` across directions, ``(E,)``
        (NaN where either vector is zero).
      best_index, best_epsilon, best_median_rel_error: the ε with the least
        median relative error, and that error.
      best_cosine: the largest cosine over ε (Mosaic's ``best_cosine``).
    """

    value: float
    dtype: str
    epsilons: np.ndarray
    steps: np.ndarray
    ad: np.ndarray
    fd: np.ndarray
    rel_error: np.ndarray
    median_rel_error: np.ndarray
    cosine: np.ndarray
    best_index: int
    best_epsilon: float
    best_median_rel_error: float
    best_cosine: float

    def passed(self, min_cosine: float = MOSAIC_PASS["min_cosine"],
               max_rel_error: float = MOSAIC_PASS["max_rel_error"]) -> bool:
        """Whether ``best_cosine >= min_cosine`` and ``best_median_rel_error <= max_rel_error`` (Mosaic's marks)."""
        return bool(self.best_cosine >= min_cosine and self.best_median_rel_error <= max_rel_error)

    def table(self) -> str:
        """A plain-text table: one row per ε (median and max relative error, 1 - cosine)."""
        rows = [f"J(x) = {self.value:.10g} ({self.dtype}), {self.ad.size} directions",
                f"{'eps':>8} {'step':>10} {'median rel':>11} {'max rel':>10} {'1 - cos':>10}"]
        for e in range(self.epsilons.size):
            mark = "  <- best" if e == self.best_index else ""
            rows.append(f"{self.epsilons[e]:8.0e} {self.steps[e]:10.3e} {self.median_rel_error[e]:11.3e} "
                        f"{self.rel_error[e].max():10.3e} {1 - self.cosine[e]:10.3e}{mark}")
        rows.append(f"best-eps median rel error {self.best_median_rel_error:.3e} at eps = {self.best_epsilon:g}; "
                    f"best cosine {self.best_cosine:.12f}")
        return "\n".join(rows)


def _split(x):
    """Leaves of ``x``, its treedef and the indices of the real floating leaves."""
    leaves, treedef = jax.tree_util.tree_flatten(x)
    leaves = [leaf if hasattr(leaf, "dtype") else np.asarray(leaf) for leaf in leaves]
    floating = []
    for i, leaf in enumerate(leaves):
        if jnp.issubdtype(leaf.dtype, jnp.complexfloating):
            raise ValueError(f"x: leaf {i} has the complex dtype {leaf.dtype}; directional_check needs real "
                             "floating leaves (split complex parameters into real and imaginary parts)")
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            floating.append(i)
    if not floating:
        raise ValueError(f"x: has no floating leaves (dtypes {[str(leaf.dtype) for leaf in leaves]}); there is "
                         "nothing to differentiate")
    return leaves, treedef, floating


def random_directions(x, key, n_directions: int = 20) -> list:
    """``n_directions`` random unit directions in the floating leaves of ``x`` (Mosaic's sampling).

    ``keys = jax.random.split(key, n_directions)``; direction ``k`` is a
    standard normal float32 draw from ``keys[k]`` (split again over the
    leaves when ``x`` has several floating leaves), normalised to unit L2
    norm over all of them and cast to each leaf's dtype; non-floating leaves
    get zeros. A single array ``x`` gets exactly Mosaic's directions, and a
    float32 and a float64 ``x`` get the same ones.
    """
    if isinstance(n_directions, bool) or int(n_directions) != n_directions or n_directions < 1:
        raise ValueError(f"n_directions={n_directions!r}: must be an integer >= 1")
    leaves, treedef, floating = _split(x)
    keys = jax.random.split(key, int(n_directions))
    out = []
    for k in keys:
        sub = [k] if len(floating) == 1 else list(jax.random.split(k, len(floating)))
        draws = [np.asarray(jax.random.normal(s, np.shape(leaves[i]), jnp.float32), np.float64)
                 for s, i in zip(sub, floating)]
        norm = math.sqrt(sum(float(np.sum(a * a)) for a in draws))
        d = [np.zeros(np.shape(leaf), leaf.dtype) for leaf in leaves]
        for a, i in zip(draws, floating):
            d[i] = jnp.asarray(a / norm, leaves[i].dtype)
        out.append(jax.tree_util.tree_unflatten(treedef, d))
    return out


def _is_key(obj) -> bool:
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
        return True
    if hasattr(obj, "dtype"):
        if jax.dtypes.issubdtype(obj.dtype, jax.dtypes.prng_key):
            return True
        return tuple(np.shape(obj)) == (2,) and np.dtype(obj.dtype) == np.uint32
    return False


def _given_directions(directions, leaves, treedef, floating):
    if not isinstance(directions, (list, tuple)) or not directions:
        raise ValueError(f"key_or_directions={directions!r}: expected a PRNG key, an integer seed, or a non-empty "
                         "list of directions shaped like x")
    out = []
    for n, d in enumerate(directions):
        dl, dt = jax.tree_util.tree_flatten(d)
        if dt != treedef:
            raise ValueError(f"directions[{n}]: its tree structure {dt} differs from x's {treedef}")
        parts = []
        for i in floating:
            a = np.asarray(dl[i], np.float64)
            if a.shape != tuple(np.shape(leaves[i])):
                raise ValueError(f"directions[{n}]: leaf {i} has shape {a.shape}, x's has {tuple(np.shape(leaves[i]))}")
            parts.append(a)
        norm = math.sqrt(sum(float(np.sum(a * a)) for a in parts))
        if not (norm > 0 and math.isfinite(norm)):
            raise ValueError(f"directions[{n}]: its norm over the floating leaves is {norm!r}; a direction must be "
                             "finite and nonzero")
        full = [np.zeros(np.shape(leaf), leaf.dtype) for leaf in leaves]
        for a, i in zip(parts, floating):
            full[i] = jnp.asarray(a / norm, leaves[i].dtype)
        out.append(jax.tree_util.tree_unflatten(treedef, full))
    return out


def _epsilons(epsilons) -> np.ndarray:
    try:
        eps = np.asarray(epsilons, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"epsilons={epsilons!r}: expected a sequence of positive numbers") from None
    if eps.ndim != 1 or eps.size == 0 or not np.all(np.isfinite(eps)) or np.any(eps <= 0):
        raise ValueError(f"epsilons={epsilons!r}: expected a non-empty 1-D sequence of finite numbers > 0")
    return eps


def directional_check(f: Callable, x: Any, key_or_directions, n_directions: int = 20,
                      epsilons=MOSAIC_EPSILONS, *, scale="rms", jit: bool = True) -> DirectionalCheck:
    r"""Compare :math:`\langle\nabla f(x), d\rangle` with central differences along random unit directions.

    Args:
      f: a function of the pytree ``x`` returning a real scalar (shape ``()``).
      x: a pytree; its real floating leaves are differentiated and perturbed,
        the other leaves (integers, booleans) are held fixed.
      key_or_directions: a ``jax.random`` key or an integer seed (then
        ``n_directions`` directions from :func:`random_directions`), or a
        list of directions shaped like ``x`` (each is normalised to unit norm).
      n_directions: the number of random directions (ignored with a list).
      epsilons: the relative steps ε; the step is :math:`h = \varepsilon s`.
      scale: :math:`s`: ``"rms"`` (default, Mosaic's convention) for the RMS
        of ``x`` over its floating elements, or a positive number (then ε is
        an absolute step for ``scale=1``).
      jit: jit ``f`` and its gradient (two compilations).

    The perturbed points :math:`x \pm h d_k` are formed in ``x``'s dtype, so
    the check sees the round-off of ``f`` in that precision; the difference
    quotient and everything after are float64 on the host. See the module
    docstring for the formulas and for Mosaic's definition.

    Returns:
      a :class:`DirectionalCheck`.

    Raises:
      ValueError: if ``f`` does not return a real scalar (the shape is
        named) or returns a non-finite value, ``x`` has no floating leaves
        or has complex ones, ``epsilons``, ``n_directions``, ``scale`` or the
        given directions are invalid.
    """
    if not callable(f):
        raise ValueError(f"f={f!r}: expected a callable returning a scalar")
    eps = _epsilons(epsilons)
    leaves, treedef, floating = _split(x)
    x = jax.tree_util.tree_unflatten(treedef, leaves)
    out = jax.eval_shape(f, x)
    if not (hasattr(out, "shape") and hasattr(out, "dtype")):
        raise ValueError(f"f(x) returned {type(out).__name__}: expected a real scalar array of shape ()")
    if tuple(out.shape) != ():
        raise ValueError(f"f(x) has shape {tuple(out.shape)}: expected a scalar (shape ()); reduce the output "
                         "to the objective you want to check, e.g. jnp.sum(out ** 2)")
    if not jnp.issubdtype(out.dtype, jnp.floating):
        raise ValueError(f"f(x) has dtype {out.dtype}: expected a real floating scalar")
    if isinstance(scale, str):
        if scale != "rms":
            raise ValueError(f"scale={scale!r}: expected 'rms' or a positive number")
        n = sum(int(np.size(leaves[i])) for i in floating)
        s = math.sqrt(sum(float(np.sum(np.asarray(leaves[i], np.float64) ** 2)) for i in floating) / n)
        if not (s > 0 and math.isfinite(s)):
            raise ValueError(f"scale='rms': the RMS of x is {s!r}, so the relative steps are undefined; pass "
                             "scale=1.0 (absolute steps) or another positive number")
    else:
        s = float(scale)
        if not (s > 0 and math.isfinite(s)):
            raise ValueError(f"scale={scale!r}: must be 'rms' or a finite number > 0")
    if _is_key(key_or_directions):
        key = key_or_directions
        if isinstance(key, (int, np.integer)):
            key = jax.random.PRNGKey(int(key))
        directions = random_directions(x, key, n_directions)
    else:
        directions = _given_directions(key_or_directions, leaves, treedef, floating)

    def on_floats(fl):
        full = list(leaves)
        for a, i in zip(fl, floating):
            full[i] = a
        return f(jax.tree_util.tree_unflatten(treedef, full))

    value_and_grad = jax.value_and_grad(on_floats)
    fx = f
    if jit:
        value_and_grad, fx = jax.jit(value_and_grad), jax.jit(f)
    value, g = value_and_grad([leaves[i] for i in floating])
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"f(x) = {value!r}: the objective must be finite at x")
    g = [np.asarray(a, np.float64) for a in g]
    dfl = [[np.asarray(jax.tree_util.tree_leaves(d)[i], np.float64) for i in floating] for d in directions]
    ad = np.array([sum(float(np.vdot(a, b)) for a, b in zip(g, dk)) for dk in dfl])

    def shifted(d, h):
        dl = jax.tree_util.tree_leaves(d)
        full = list(leaves)
        for i in floating:
            full[i] = leaves[i] + jnp.asarray(h, leaves[i].dtype) * dl[i]
        return jax.tree_util.tree_unflatten(treedef, full)

    steps = eps * s
    fd = np.empty((eps.size, len(directions)))
    for e, h in enumerate(steps):
        for k, d in enumerate(directions):
            fd[e, k] = (float(fx(shifted(d, h))) - float(fx(shifted(d, -h)))) / (2 * h)
    tiny = np.finfo(np.float64).tiny
    rel = np.abs(fd - ad) / np.maximum(np.maximum(np.abs(fd), np.abs(ad)), tiny)
    med = np.median(rel, axis=1)
    norms = np.linalg.norm(fd, axis=1) * np.linalg.norm(ad)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.where(norms > 0, fd @ ad / np.where(norms > 0, norms, 1.0), np.nan)
    best = int(np.argmin(med))
    dtypes = sorted({str(leaves[i].dtype) for i in floating})
    return DirectionalCheck(value, "/".join(dtypes), eps, steps, ad, fd, rel, med, cos, best, float(eps[best]),
                            float(med[best]), float(np.nanmax(cos)) if np.any(np.isfinite(cos)) else float("nan"))


# ---------------------------------------------------------------------------------------------------------------
# Mosaic's ns-grid problem posed for jvortex
# ---------------------------------------------------------------------------------------------------------------


def mosaic_multimode(n: int = 16, seed: int = 42, k0: float = 2.0, sigma_k: float = 0.5, amplitude: float = 0.3,
                     dtype=jnp.float32):
    r"""Mosaic's ``multimode`` initial velocity on the periodic :math:`[0, 2\pi)^2`, shape ``(n, n, 1, 2)``.

    A stream function with spectrum :math:`\exp(-\tfrac12((|k| - k_0)/\sigma_k)^2)`
    and phases uniform in :math:`[0, 2\pi)` (float32 draws from
    ``PRNGKey(seed)``), symmetrised to be real and mean-free; velocity
    :math:`(\partial_y\psi, -\partial_x\psi)` scaled to the maximum speed
    ``amplitude``; axis 0 is x (``indexing="ij"``), the node ``i`` at
    :math:`2\pi i/n`. Computed in float64 and rounded to float32 (Mosaic's
    field is float32), then cast to ``dtype``.
    """
    if isinstance(n, bool) or int(n) != n or n < 4:
        raise ValueError(f"n={n!r}: must be an integer >= 4")
    n = int(n)
    k = np.fft.fftfreq(n, 1.0 / n)
    kx, ky = np.meshgrid(k, k, indexing="ij")
    envelope = np.exp(-0.5 * ((np.hypot(kx, ky) - k0) / sigma_k) ** 2)
    phases = np.asarray(jax.random.uniform(jax.random.PRNGKey(seed), (n, n), jnp.float32, 0.0, 2 * np.pi), np.float64)
    psi = envelope * np.exp(1j * phases)
    psi = 0.5 * (psi + np.conj(psi[::-1, ::-1]))
    psi[0, 0] = 0.0
    vx = np.real(np.fft.ifft2(1j * ky * psi))  # the box is 2 pi long: the wavenumber factor is 1
    vy = np.real(np.fft.ifft2(-1j * kx * psi))
    v = np.stack([vx, vy], axis=-1) * (amplitude / np.sqrt(vx**2 + vy**2).max())
    return jnp.asarray(v[:, :, None, :].astype(np.float32), dtype)


def mosaic_problem(dtype=jnp.float32, n: int = 16, nu: float = 0.001, dt: float = 0.05, n_steps: int = 20,
                   config=None, seed: int = 42):
    r"""Mosaic's ``ns-grid`` gradient-check objective for jvortex: ``(J, v0)``.

    ``J(v0) = sum(u_final ** 2)`` where ``v0`` (shape ``(n, n, 1, 2)``) is the
    initial velocity, mapped to :math:`\omega_0 = \partial_x v_y - \partial_y v_x`
    (spectral) and the free stream :math:`U = \langle v_0\rangle`;
    ``n_steps`` steps of :func:`jvortex.make_simulate` with ``config`` (default
    ``Config(Grid((n, n), 0, 2 pi, "periodic"))``: M4′, RK2, stencil) and
    ``make_params(nu, dt, dtype=dtype)``; :math:`u_{\rm final} = U + \nabla\times(-\Delta)^{-1}\omega`.
    ``v0`` is :func:`mosaic_multimode` in ``dtype``; every array of the
    computation is ``dtype``.
    """
    from jvortex.core.grid import Grid
    from jvortex.core.operators import make_gradient
    from jvortex.core.poisson import make_velocity_solver
    from jvortex.solver import Config, init_state, make_params, make_simulate

    if config is None:
        config = Config(Grid((n, n), 0.0, 2 * math.pi, "periodic"))
    grid = config.grid
    if not (grid.ndim == 2 and grid.all_periodic and grid.shape == (n, n)):
        raise ValueError(f"config.grid={grid!r}: Mosaic's problem needs a periodic {n} x {n} grid")
    if not np.allclose(grid.length, 2 * math.pi):
        raise ValueError(f"config.grid.length={grid.length!r}: Mosaic's box is [0, 2 pi)^2")
    grad = make_gradient(grid)
    velocity = make_velocity_solver(grid)
    run = make_simulate(config, n_steps, save_fields=False)
    params = make_params(nu, dt, dtype=dtype)

    def J(v0):
        u0 = jnp.moveaxis(v0[:, :, 0, :], -1, 0)
        g = grad(u0)  # g[i, j] = d_j u_i
        omega = g[1, 0] - g[0, 1]
        mean = jnp.mean(u0, axis=(1, 2))
        final, _ = run(init_state(config, omega), dataclasses.replace(params, u_inf=mean))
        u = velocity(final.omega) + mean[:, None, None]
        return jnp.sum(u**2)

    return J, mosaic_multimode(n, seed, dtype=dtype)


def mosaic_check(dtype=jnp.float32, n_directions: int = 20, epsilons=MOSAIC_EPSILONS, seed: int = 42,
                 **problem) -> DirectionalCheck:
    """Mosaic's ``ns-grid`` ``gradient/fd_check`` on jvortex: :func:`directional_check` of :func:`mosaic_problem`.

    Directions from ``PRNGKey(seed)`` as Mosaic draws them, steps relative to
    the RMS of ``v0``. ``problem`` goes to :func:`mosaic_problem`.
    """
    J, v0 = mosaic_problem(dtype, seed=seed, **problem)
    return directional_check(J, v0, jax.random.PRNGKey(seed), n_directions, epsilons)


def main(argv=None) -> int:
    """``python -m jvortex.workflows.gradcheck [--dtype float32|float64]``: print Mosaic's check on jvortex."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m jvortex.workflows.gradcheck", description=main.__doc__)
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                    help="float32 runs with x64 off, as Mosaic ran it; float64 turns x64 on")
    ap.add_argument("--directions", type=int, default=20)
    args = ap.parse_args(argv)
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    res = mosaic_check(jnp.dtype(args.dtype), n_directions=args.directions)
    print(res.table())
    print(f"Mosaic pass (cosine >= 0.99, rel error <= 1e-3): {res.passed()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
