r"""Inverse problem: recover an oscillating cylinder's frequency and amplitude from its force history.

    python examples/inverse_oscillation.py                 # fit, misfit landscape, pictures in runs/
    python examples/inverse_oscillation.py --quick         # the fit only (what the test runs)
    python examples/inverse_oscillation.py --noise 0.02 --method adam --out /tmp/inverse_out

**Forward model.** A circular cylinder of radius ``radius`` oscillates across a
periodic box of still fluid (:class:`jvortex.bodies.motions.Oscillating`, amplitude
vector :math:`(0, A)`, phase :math:`\pi/2`):

.. math::  X(t) = X_0 + A\cos(2\pi f t)\,\hat y,

so that it starts at rest and the run has no impulsive start. The
observation is the force the fluid exerts on it at every step,
:math:`F_n(f, A)` (the penalization's momentum exchange,
:mod:`jvortex.bodies.penalization`; both components, the in-line one is zero by
symmetry), over ``n_steps`` steps.

**Inverse problem.** Observations :math:`F^\mathrm{obs}_n = F_n(f^*, A^*)`
(optionally with Gaussian noise of ``noise`` times their RMS) are fitted by
minimising

.. math::  J(f, A) = \sum_n |F_n(f, A) - F^\mathrm{obs}_n|^2 \Big/ \sum_n |F^\mathrm{obs}_n|^2

over :math:`z = (\log f, \log A)` (relative steps in both), through the whole
simulation. With two parameters the gradient is cheapest in **forward mode**:
one batched ``jax.jvp`` with the two unit tangents gives
:math:`F_n` and :math:`\partial F_n/\partial z` together. Measured side by
side (float64, 48 x 48, 40 steps, ``max_shift=1``, 2 shared cores): the
forward-mode value and gradient compile in 7.2 s of CPU time and cost 0.13 s
per evaluation, reverse mode (``jax.value_and_grad``) 11.4 s and 0.16 s; the
two gradients agree to round-off. Optimisers (optax): **L-BFGS**
(``optax.lbfgs`` without its zoom line search, which would trace the
simulation again, in reverse mode, inside its ``while_loop``, with an Armijo
backtracking line search on the host that reuses the one compiled function)
or **Adam**.

**Basin of attraction (what the fit relies on).** Frequency fits are
non-convex: once the window holds several periods, a wrong frequency can match
the observed phase of a later period and the misfit has secondary minima. We
rely on a **short window**: ``n_steps * dt`` = 2 time units, one period at the
true :math:`f^* = 0.5`, with the guess started within the basin. The force is
dominated by the inertia of the displaced and the added mass,
:math:`F_y \approx C A (2\pi f)^2\cos(2\pi f t)` (:math:`C \approx 2\pi R^2`),
plus viscous terms, so over one period the misfit in :math:`f` at fixed
:math:`A` falls monotonically towards :math:`f^*` from below (the phase error
:math:`2\pi(f^* - f)T` stays under :math:`\pi` for :math:`f > f^* - 1/(2T)
= 0.25`) and grows monotonically above it (the :math:`f^2` growth of the
amplitude dominates). The full run (without ``--quick``) measures it on the
default problem: :math:`J(f, A^*)` decreases monotonically on
:math:`0.2 \le f \le 0.5` (from 1.07) and increases monotonically on
:math:`0.5 \le f \le 1.2` (to 25), in steps of 0.05, and :math:`J(f^*, A)`
is a single valley on :math:`0.05 \le A \le 0.4` (0.58 at 0.05, 1.42 at
0.4; the force is nearly linear in :math:`A`). The default guess,
:math:`f = 0.65` (+30 %), :math:`A = 0.15` (−25 %), lies well inside. A
window of several periods, or a frequency guess below :math:`f^* - 1/(2T)`,
is outside what this example claims; nor is the joint basin in
:math:`(f, A)` mapped beyond these two lines and the fits reported below.

**Measured** (float64, 2 shared cores): from the default guess L-BFGS
recovers f and A to 3e-9 and 7e-10 (relative) in 17 iterations and 26
evaluations (misfit 1.29 to 6e-16); Adam (lr 0.05, 150 iterations) to 2e-5
and 4e-5; with 2 % noise on the observations L-BFGS stops at 8e-4 and 6e-4,
the misfit at the noise floor (3.5e-4).

Outputs in ``--out`` (default ``runs/inverse_oscillation``, which git ignores): ``inverse_oscillation.json``
(the summary) and ``inverse_oscillation.png`` (misfit and relative errors per
iteration, observed/initial/fitted forces and, with ``--landscape``, the misfit
along f and A).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jvortex as jv
from jvortex.bodies.shapes import Circle

TRUTH = (0.5, 0.2)  # (frequency, amplitude)
GUESS = (0.65, 0.15)  # +30 %, -25 %
DEFAULTS = {"n": 48, "box": 3.0, "radius": 0.3, "nu": 0.01, "dt": 0.05, "n_steps": 40, "kernel": "m4p",
            "scheme": "rk2", "max_shift": 2}


@dataclasses.dataclass(frozen=True)
class Problem:
    """The forward model's fixed parts: the solver's config and initial state, and the flow constants."""

    config: jv.Config
    state: jv.State
    nu: float
    dt: float
    n_steps: int
    radius: float
    centre: tuple

    def body(self, frequency, amplitude) -> jv.Body:
        """The cylinder oscillating across the box at ``frequency`` with ``amplitude`` (starting at rest)."""
        a = jnp.asarray(amplitude)
        motion = jv.Oscillating(jnp.asarray(self.centre), jnp.stack([0.0 * a, a]), jnp.asarray(frequency),
                               jnp.pi / 2)
        return jv.Body(Circle(jnp.asarray(self.radius)), motion)


def _check(name, value, ok, allowed):
    if not ok:
        raise ValueError(f"{name}={value!r}: {allowed}")


def make_problem(n: int = 48, box: float = 3.0, radius: float = 0.3, nu: float = 0.01, dt: float = 0.05,
                 n_steps: int = 40, kernel: str = "m4p", scheme: str = "rk2", max_shift: int = 2,
                 amplitude_max: float = 0.5) -> Problem:
    r"""A periodic ``n`` x ``n`` box of side ``box`` with the cylinder at its centre.

    ``amplitude_max`` is the largest amplitude the fit may try: the cylinder
    must stay inside the box at it (checked here). ``max_shift``: the
    stencil remeshing's reach (:class:`jvortex.Config`). The body moves
    :math:`2\pi f A\,\Delta t/h` cells per step at most, 0.5 at the truth and
    1.2 at f = 1.2 (the landscape's end), so the default is 2; the fit from
    the default guess never needs more than 1 (the runs report the solver's
    overflow flag; the test uses 1, which gives the same forces to round-off
    at 20 % less CPU time).

    Raises:
      ValueError: for a non-integer or too small ``n`` or ``n_steps``,
        non-positive sizes, viscosity or time step, or a cylinder that leaves
        the box or has fewer than 8 grid points across (jvortex's limit).
    """
    _check("n", n, isinstance(n, int) and n >= 16, "must be an integer >= 16")
    _check("n_steps", n_steps, isinstance(n_steps, int) and n_steps >= 2, "must be an integer >= 2")
    for name, v in (("box", box), ("radius", radius), ("nu", nu), ("dt", dt), ("amplitude_max", amplitude_max)):
        _check(name, v, math.isfinite(v) and v > 0, "must be finite and > 0")
    _check("amplitude_max", amplitude_max, radius + amplitude_max < box / 2,
           f"the cylinder (radius {radius}) must stay inside the box of side {box}: radius + amplitude_max < box/2")
    grid = jv.Grid((n, n), (0.0, 0.0), (box, box), "periodic")
    config = jv.Config(grid, kernel=kernel, scheme=scheme, max_shift=max_shift)
    dtype = jnp.result_type(float)
    centre = (box / 2, box / 2)
    prob = Problem(config, None, float(nu), float(dt), int(n_steps), float(radius), centre)
    body = prob.body(TRUTH[0], TRUTH[1])
    params = jv.make_params(nu, dt, bodies=(body,), dtype=dtype)
    state = jv.init_state(config, jnp.zeros(grid.shape, dtype), bodies=params.bodies)  # checks the body fits
    return dataclasses.replace(prob, state=state)


def make_forces(problem: Problem):
    """Return the pure ``forces(z) -> (F, overflow)``: the force history ``(n_steps, 2)`` at ``z = (log f, log A)``."""
    run = jv.make_simulate(problem.config, problem.n_steps, save_fields=False)

    def forces(z):
        f, a = jnp.exp(z[0]), jnp.exp(z[1])
        params = jv.make_params(problem.nu, problem.dt, bodies=(problem.body(f, a),), dtype=z.dtype)
        final, traj = run(problem.state, params)
        return traj.history["force"][:, 0, :], final.overflow

    return forces


def make_forces_and_jacobian(problem: Problem):
    """Return the jitted ``(z) -> (F, dF/dz, overflow)`` by forward mode (one batched ``jax.jvp``).

    ``dF/dz`` has shape ``(2, n_steps, 2)``: the derivative of the force
    history along :math:`\\log f` and :math:`\\log A`.
    """
    forces = make_forces(problem)

    @jax.jit
    def forces_and_jacobian(z):
        def along(v):
            return jax.jvp(forces, (z,), (v,), has_aux=True)

        F, dF, overflow = jax.vmap(along)(jnp.eye(2, dtype=z.dtype))
        return F[0], dF, overflow[0]

    return forces_and_jacobian


def misfit_and_gradient(F, dF, F_obs):
    """:math:`J` and :math:`\\partial J/\\partial z` from the forces and their forward-mode Jacobian."""
    scale = jnp.sum(F_obs**2)
    r = F - F_obs
    return jnp.sum(r**2) / scale, 2 * jnp.einsum("ntc,tc->n", dF, r) / scale


def fit(evaluate, z0, method: str = "lbfgs", max_iter: int = 30, lr: float = 0.05, gtol: float = 1e-7,
        max_step: float = 0.2, max_backtracks: int = 30) -> dict:
    """Minimise ``J`` from ``z0``; ``evaluate(z) -> (J, grad)``.

    ``lbfgs``: the L-BFGS direction of ``optax.lbfgs(linesearch=None)`` with
    an Armijo backtracking line search (sufficient decrease ``1e-4``, halving,
    the first trial step no longer than ``max_step`` in any component of z:
    0.2 is a 22 % change of f or A);
    stops when the gradient has fallen by ``gtol`` relative to the first, when
    no step lowers ``J`` (converged to round-off), or after ``max_iter``
    iterations. ``adam``: ``optax.adam(lr)`` for ``max_iter`` iterations.
    Returns the history of ``z`` and ``J`` (one entry per iteration, the first
    at ``z0``), the number of objective evaluations and the reason it stopped.
    """
    _check("method", method, method in ("lbfgs", "adam"), "allowed values are ('lbfgs', 'adam')")
    _check("max_iter", max_iter, isinstance(max_iter, int) and max_iter >= 1, "must be an integer >= 1")
    z = jnp.asarray(z0)
    value, grad = evaluate(z)
    hist_z, hist_j, n_eval = [np.asarray(z)], [float(value)], 1
    g0 = float(jnp.linalg.norm(grad))
    reason = "max_iter"
    if method == "adam":
        opt = optax.adam(lr)
        state = opt.init(z)
        for _ in range(max_iter):
            updates, state = opt.update(grad, state, z)
            z = optax.apply_updates(z, updates)
            value, grad = evaluate(z)
            n_eval += 1
            hist_z.append(np.asarray(z)), hist_j.append(float(value))
        return {"z": hist_z, "misfit": hist_j, "evaluations": n_eval, "stopped": reason}
    opt = optax.lbfgs(linesearch=None)  # the direction -H g only; the step length is ours
    state = opt.init(z)
    for _ in range(max_iter):
        if float(jnp.linalg.norm(grad)) <= gtol * g0:
            reason = "gradient"
            break
        direction, state = opt.update(grad, state, z)
        slope = float(jnp.vdot(grad, direction))
        if not slope < 0:  # not a descent direction (round-off at the minimum): fall back to steepest descent
            direction, slope = -grad, -float(jnp.vdot(grad, grad))
        s, accepted = min(1.0, max_step / float(jnp.max(jnp.abs(direction)))), False
        for _ in range(max_backtracks):
            z_new = z + s * direction
            v_new, g_new = evaluate(z_new)
            n_eval += 1
            if math.isfinite(float(v_new)) and float(v_new) <= float(value) + 1e-4 * s * slope:
                accepted = True
                break
            s /= 2
        if not accepted:
            reason = "line search (no decrease: converged to round-off)"
            break
        z, value, grad = z_new, v_new, g_new
        hist_z.append(np.asarray(z)), hist_j.append(float(value))
    return {"z": hist_z, "misfit": hist_j, "evaluations": n_eval, "stopped": reason}


def recover(problem: Problem, truth=TRUTH, guess=GUESS, method: str = "lbfgs", max_iter: int = 30,
            noise: float = 0.0, seed: int = 0, lr: float = 0.05, fj=None) -> dict:
    """Make the observations at ``truth``, fit from ``guess``, and report.

    Returns ``truth``, ``guess``, ``recovered`` (frequency, amplitude), their
    relative errors, the initial and final misfit, iterations, evaluations,
    the fit's wall time (``compile_s``: the first, compiling call, made for the
    observations), the forces (observed, initial, fitted), the history and
    whether any stencil remesh overflowed.
    """
    for name, v in (("truth", truth), ("guess", guess)):
        _check(name, v, len(v) == 2 and all(math.isfinite(x) and x > 0 for x in v),
               "must be (frequency, amplitude), both finite and > 0")
    _check("noise", noise, math.isfinite(noise) and noise >= 0, "must be finite and >= 0 (relative to the RMS force)")
    fj = fj or make_forces_and_jacobian(problem)
    dtype = problem.state.omega.dtype
    t0 = time.perf_counter()
    F_obs, _, overflow = fj(jnp.log(jnp.asarray(truth, dtype)))
    F_obs = jax.block_until_ready(F_obs)
    compile_s = time.perf_counter() - t0
    if noise:
        rms = float(jnp.sqrt(jnp.mean(F_obs**2)))
        F_obs = F_obs + noise * rms * jnp.asarray(np.random.default_rng(seed).standard_normal(F_obs.shape), dtype)
    flags = [bool(overflow)]

    def evaluate(z):
        F, dF, ov = fj(z)
        flags.append(bool(ov))
        return misfit_and_gradient(F, dF, F_obs)

    t0 = time.perf_counter()
    res = fit(evaluate, jnp.log(jnp.asarray(guess, dtype)), method, max_iter, lr)
    wall = time.perf_counter() - t0
    theta = np.exp(res["z"][-1])
    rel = np.abs(theta - np.asarray(truth)) / np.asarray(truth)
    return {
        "truth": list(map(float, truth)), "guess": list(map(float, guess)), "recovered": theta.tolist(),
        "relative_error": {"frequency": float(rel[0]), "amplitude": float(rel[1])},
        "initial_misfit": res["misfit"][0], "final_misfit": res["misfit"][-1],
        "iterations": len(res["misfit"]) - 1, "evaluations": res["evaluations"], "stopped": res["stopped"],
        "method": method, "noise": noise, "wall_s": wall, "compile_s": compile_s, "stencil_overflow": any(flags),
        "history": {"frequency": [float(np.exp(z[0])) for z in res["z"]],
                    "amplitude": [float(np.exp(z[1])) for z in res["z"]], "misfit": res["misfit"]},
        "forces": {"observed": np.asarray(F_obs), "initial": np.asarray(fj(jnp.log(jnp.asarray(guess, dtype)))[0]),
                   "fitted": np.asarray(fj(jnp.asarray(res["z"][-1]))[0])},
    }


def landscape(problem: Problem, fj, F_obs, truth=TRUTH, freqs=None, amps=None) -> dict:
    """The misfit along f at the true amplitude and along A at the true frequency, and any stencil overflow."""
    dtype = problem.state.omega.dtype
    freqs = np.linspace(0.2, 1.2, 21) if freqs is None else np.asarray(freqs)
    amps = np.linspace(0.05, 0.4, 15) if amps is None else np.asarray(amps)
    scale = float(jnp.sum(F_obs**2))

    overflow = []

    def J(f, a):
        F, _, ov = fj(jnp.log(jnp.asarray([f, a], dtype)))
        overflow.append(bool(ov))
        return float(jnp.sum((F - F_obs) ** 2)) / scale

    return {"frequency": freqs.tolist(), "misfit_f": [J(f, truth[1]) for f in freqs],
            "amplitude": amps.tolist(), "misfit_A": [J(truth[0], a) for a in amps],
            "stencil_overflow": any(overflow)}


def plot(problem: Problem, res: dict, land: dict | None, path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 4 if land else 3
    fig, ax = plt.subplots(1, n, figsize=(4.2 * n, 3.8))
    h = res["history"]
    it = np.arange(len(h["misfit"]))
    ax[0].semilogy(it, np.maximum(h["misfit"], 1e-300), "o-", ms=3)
    ax[0].set(xlabel="iteration", ylabel="misfit J", title=f"{res['method']}: misfit")
    for key, sym in (("frequency", "f"), ("amplitude", "A")):
        true = res["truth"][0 if key == "frequency" else 1]
        ax[1].semilogy(it, np.maximum(np.abs(np.asarray(h[key]) - true) / true, 1e-16), "o-", ms=3, label=sym)
    ax[1].set(xlabel="iteration", ylabel="relative error", title="recovered parameters")
    ax[1].legend()
    t = problem.dt * np.arange(problem.n_steps)
    for key, style in (("observed", "k-"), ("initial", "--"), ("fitted", ":")):
        ax[2].plot(t, res["forces"][key][:, 1], style, label=key)
    ax[2].set(xlabel="t", ylabel="F_y on the cylinder", title="force history")
    ax[2].legend(fontsize=8)
    if land:
        ax[3].semilogy(np.asarray(land["frequency"]) / res["truth"][0], np.maximum(land["misfit_f"], 1e-4), "o-", ms=3,
                       label="J(f, A*) vs f/f*")
        ax[3].semilogy(np.asarray(land["amplitude"]) / res["truth"][1], np.maximum(land["misfit_A"], 1e-4), "s-", ms=3,
                       label="J(f*, A) vs A/A*")
        ax[3].axvline(1, color="0.7", lw=0.8)
        ax[3].set(xlabel="parameter / truth", ylabel="misfit (floored at 1e-4)", title="misfit along each parameter")
        ax[3].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="the fit only, no landscape")
    ap.add_argument("--out", default="runs/inverse_oscillation",
                    help="output folder (default: runs/inverse_oscillation)")
    ap.add_argument("--method", default="lbfgs", choices=("lbfgs", "adam"))
    ap.add_argument("--max-iter", type=int, help="iterations at most (default: 30 L-BFGS, 150 Adam)")
    ap.add_argument("--lr", type=float, default=0.05, help="Adam learning rate on (log f, log A)")
    ap.add_argument("--noise", type=float, default=0.0, help="Gaussian noise on the observations, times their RMS")
    ap.add_argument("--guess", type=float, nargs=2, default=GUESS, metavar=("F", "A"))
    ap.add_argument("--truth", type=float, nargs=2, default=TRUTH, metavar=("F", "A"))
    ap.add_argument("--n", type=int, default=DEFAULTS["n"], help="grid points per side")
    ap.add_argument("--steps", type=int, default=DEFAULTS["n_steps"], help="time steps in the window")
    ap.add_argument("--float64", action="store_true", help="run in float64")
    args = ap.parse_args(argv)
    if args.float64:
        jax.config.update("jax_enable_x64", True)
    os.makedirs(args.out, exist_ok=True)
    kw = dict(DEFAULTS, n=args.n, n_steps=args.steps)
    problem = make_problem(**kw)
    fj = make_forces_and_jacobian(problem)
    max_iter = args.max_iter or (30 if args.method == "lbfgs" else 150)
    res = recover(problem, tuple(args.truth), tuple(args.guess), args.method, max_iter, args.noise, lr=args.lr, fj=fj)
    land = None
    if not args.quick:
        t0 = time.perf_counter()
        land = landscape(problem, fj, jnp.asarray(res["forces"]["observed"]), tuple(args.truth))
        land["wall_s"] = time.perf_counter() - t0
    fig = plot(problem, res, land, os.path.join(args.out, "inverse_oscillation.png"))
    summary = {k: v for k, v in res.items() if k != "forces"}
    summary.update({"settings": kw, "figure": fig, "landscape": land, "backend": jax.default_backend(),
                    "dtype": str(problem.state.omega.dtype)})
    path = os.path.join(args.out, "inverse_oscillation.json")
    with open(path, "w") as f:
        json.dump(summary, f, indent=1)
    e = res["relative_error"]
    print(f"truth f = {res['truth'][0]:.4g}, A = {res['truth'][1]:.4g}; guess {res['guess']}; recovered "
          f"f = {res['recovered'][0]:.6g} (rel. error {e['frequency']:.2e}), A = {res['recovered'][1]:.6g} "
          f"(rel. error {e['amplitude']:.2e}); misfit {res['initial_misfit']:.3g} -> {res['final_misfit']:.3g} in "
          f"{res['iterations']} {res['method']} iterations ({res['evaluations']} evaluations, "
          f"stopped: {res['stopped']}), "
          f"{res['wall_s']:.1f} s (+ {res['compile_s']:.1f} s compiling)")
    print(f"summary: {path}")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
