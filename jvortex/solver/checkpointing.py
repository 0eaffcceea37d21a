r"""Checkpointing plans for reverse mode through a rollout (:func:`jvortex.solver.simulation.make_simulate`).

A plan (:class:`Checkpointing`) is the nest of block lengths wrapped in ``jax.checkpoint``; its memory
model says how many state-sized arrays reverse mode holds at once (Griewank & Walther 2000).
:func:`checkpoint_plan` resolves ``make_simulate``'s ``checkpoint`` argument and checks that every
length nests with ``save_every`` and ``truncate``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["Checkpointing", "checkpoint_plan", "block_sizes", "STEP_RESIDUALS"]

#: Residuals of one step's reverse mode, in state-sized arrays, that the memory model of
#: :class:`Checkpointing` assumes when choosing the ``"nested"`` levels. Measured with
#: ``memory_analysis()`` (``jvortex bench grad-memory``) on the unbounded cylinder wake step (float32,
#: RK2, M4', stencil remeshing, 2 penalization updates), as the temporaries of a gradient with
#: ``checkpoint=1`` less one state per step: ~240 at 128^2 and ~230 at 256^2 (before the stencil
#: remesh had its own derivative rules: ~1,000 and ~290).
STEP_RESIDUALS = 250


def _divisors(n: int) -> list[int]:
    small = [d for d in range(1, int(math.isqrt(n)) + 1) if n % d == 0]
    return sorted(set(small + [n // d for d in small]))


def _prime_factors(n: int) -> list[int]:
    out, p = [], 2
    while p * p <= n:
        while n % p == 0:
            out.append(p)
            n //= p
        p += 1
    return out + ([n] if n > 1 else [])


def _nearest_divisors(k: int, n: int) -> str:
    d = _divisors(n)
    below = max((x for x in d if x <= k), default=None)
    above = min((x for x in d if x >= k), default=None)
    return " or ".join(str(x) for x in sorted({below, above} - {None}))


@dataclasses.dataclass(frozen=True)
class Checkpointing:
    r"""A checkpointing plan for reverse mode through a rollout (:func:`make_simulate`).

    ``segments`` are the lengths, in steps and innermost first, of the blocks
    wrapped in ``jax.checkpoint``: each divides the next and ``n_steps``; a
    segment of length 1 checkpoints every step. Reverse mode then stores the
    state at the start of every block of the outermost level, recomputes one
    block at a time to get the states of the next level, and so on down to the
    innermost segment, whose steps' residuals are stored while it is
    differentiated. With segments :math:`c_1 < \dots < c_K` and
    :math:`c_{K+1} = T` (``n_steps``) the peak is

    .. math::  M \approx \sum_{k=1}^{K} \frac{c_{k+1}}{c_k} + R\,c_1

    state-sized arrays, :math:`R` the residuals of one step
    (:data:`STEP_RESIDUALS`), against :math:`R\,T` without checkpointing; each
    level costs one more forward evaluation of the rollout (the recomputation).
    One level of :math:`s \approx \sqrt{T/R}` gives :math:`M \approx 2\sqrt{RT}`
    at one recomputation; two levels (:meth:`nested`) about
    :math:`3(RT)^{1/3}`, or :math:`2\sqrt T + R` with :math:`c_1 = 1`; the
    recursive splitting of :meth:`binomial` :math:`O(\log T)` states at
    :math:`O(\log T)` recomputations (Griewank & Walther 2000, "Algorithm 799:
    revolve", ACM TOMS 26, whose optimal binomial schedule this simple nested
    form approaches but does not reach).

    There is no remainder segment: a length that does not divide ``n_steps``
    (or does not nest with ``save_every`` and ``truncate``) is refused with the
    nearest lengths that do.
    """

    segments: tuple = ()

    def __post_init__(self):
        segs = tuple(self.segments)
        for s in segs:
            if isinstance(s, bool) or int(s) != s or s < 1:
                raise ValueError(f"Checkpointing.segments={self.segments!r}: every segment length must be an "
                                 "integer >= 1 (steps)")
        segs = tuple(int(s) for s in segs)
        for a, b in zip(segs, segs[1:]):
            if not (a < b and b % a == 0):
                raise ValueError(f"Checkpointing.segments={self.segments!r}: segment lengths must increase, each "
                                 f"dividing the next ({a} and {b} do not)")
        object.__setattr__(self, "segments", segs)

    def peak_states(self, n_steps: int, step_residuals: float = STEP_RESIDUALS) -> float:
        """The memory model above: state-sized arrays held at once by reverse mode over ``n_steps``."""
        segs = [s for s in self.segments if s < n_steps] + [int(n_steps)]
        if len(segs) == 1:
            return step_residuals * n_steps
        return sum(b / a for a, b in zip(segs, segs[1:])) + step_residuals * segs[0]

    @property
    def recomputations(self) -> int:
        """Extra forward evaluations of the rollout in reverse mode (one per level)."""
        return len(self.segments)

    @classmethod
    def nested(cls, n_steps: int, save_every: int | None = None, truncate: int | None = None,
               step_residuals: float = STEP_RESIDUALS) -> "Checkpointing":
        r"""Two checkpointed levels :math:`c_1 \mid c_2 \mid T` minimising :meth:`peak_states`.

        Among the pairs that nest with ``save_every`` and ``truncate``; with
        :data:`STEP_RESIDUALS` in the hundreds this checkpoints every step
        (:math:`c_1 = 1`) inside segments of :math:`c_2 \approx \sqrt T`.
        Falls back to one level when ``n_steps`` has no such pair (a prime).
        """
        n = int(n_steps)
        fixed = _fixed_sizes(n, save_every, truncate)
        best = None
        for c2 in _divisors(n):
            if c2 >= n:
                continue
            for c1 in _divisors(c2):
                segs = (c1, c2) if c1 < c2 else (c2,)
                if not _nests(set(segs) | fixed):
                    continue
                plan = cls(segs)
                key = (plan.peak_states(n, step_residuals), -len(segs) if c1 < c2 else 0)
                if best is None or key < best[0]:
                    best = (key, plan)
        return best[1] if best else cls(())

    @classmethod
    def binomial(cls, n_steps: int, save_every: int | None = None, truncate: int | None = None) -> "Checkpointing":
        r"""Every level of the splitting of ``n_steps`` by its prime factors, smallest first.

        Between the fixed block lengths (1, ``truncate``, ``save_every``,
        ``n_steps``) each ratio is split into its prime factors, so
        ``n_steps = 2000 = 2^4 5^3`` gives segments 1, 2, 4, 8, 16, 80, 400
        (with the step itself checkpointed): a recursive bisection for powers of
        two, :math:`\sum p_i + R` stored states, one recomputation per level.
        A prime ``n_steps`` degenerates to checkpointing every step.
        """
        n = int(n_steps)
        fixed = sorted(_fixed_sizes(n, save_every, truncate) | {1})
        if not _nests(set(fixed)):
            raise ValueError(_nest_error(n, save_every, truncate, ()))
        segs = []
        for a, b in zip(fixed, fixed[1:]):
            size = a
            segs.append(size)
            for p in _prime_factors(b // a)[:-1]:
                size *= p
                segs.append(size)
        return cls(tuple(s for s in sorted(set(segs)) if s < n))


def _fixed_sizes(n, save_every, truncate) -> set:
    out = {n}
    if save_every is not None:
        out.add(int(save_every))
    if truncate is not None:
        out.add(int(truncate))
    return out


def _nests(sizes) -> bool:
    s = sorted(sizes)
    return all(b % a == 0 for a, b in zip(s, s[1:]))


def _nest_error(n, save_every, truncate, segments) -> str:
    parts = [f"n_steps={n}", f"save_every={save_every}"] + ([f"truncate={truncate}"] if truncate is not None else [])
    if segments:
        parts.append(f"checkpoint segments {tuple(segments)}")
    return ("block lengths do not nest (" + ", ".join(parts) + "): of any two, the smaller must divide the larger "
            "(there is no remainder segment)")


def checkpoint_plan(n_steps: int, save_every: int | None = None, checkpoint=None,
                    truncate: int | None = None) -> Checkpointing:
    """Resolve ``make_simulate``'s ``checkpoint`` argument to an explicit :class:`Checkpointing`.

    Raises:
      ValueError: for an unknown ``checkpoint``, a segment or ``truncate``
        that does not divide ``n_steps`` (naming both and the nearest
        divisors), or lengths that do not nest with ``save_every``.
    """
    n = int(n_steps)
    if n < 1:
        raise ValueError(f"n_steps={n_steps!r}: must be >= 1")
    save_every = n if save_every is None else int(save_every)
    if save_every < 1 or n % save_every:
        raise ValueError(f"save_every={save_every!r}: must be >= 1 and divide n_steps={n}")
    if truncate is not None:
        if isinstance(truncate, bool) or int(truncate) != truncate or truncate < 1:
            raise ValueError(f"truncate={truncate!r}: must be None or an integer number of steps >= 1")
        truncate = int(truncate)
        if n % truncate:
            raise ValueError(f"truncate={truncate}: the truncation window must divide n_steps={n} "
                             f"(nearest: {_nearest_divisors(truncate, n)})")
    if checkpoint is None or checkpoint is False:
        plan = Checkpointing(())
    elif checkpoint is True:
        plan = Checkpointing((save_every,))
    elif isinstance(checkpoint, Checkpointing):
        plan = checkpoint
    elif isinstance(checkpoint, str):
        if checkpoint == "nested":
            plan = Checkpointing.nested(n, save_every, truncate)
        elif checkpoint == "binomial":
            plan = Checkpointing.binomial(n, save_every, truncate)
        else:
            raise ValueError(f"checkpoint={checkpoint!r}: allowed strings are 'nested' and 'binomial' (or None, "
                             "True, an int segment length, a tuple of them, a Checkpointing)")
    elif isinstance(checkpoint, (int, np.integer)):
        if checkpoint < 1:
            raise ValueError(f"checkpoint={checkpoint!r}: a segment length must be >= 1 step")
        plan = Checkpointing((int(checkpoint),))
    elif isinstance(checkpoint, (tuple, list)):
        plan = Checkpointing(tuple(checkpoint))
    else:
        raise ValueError(f"checkpoint={checkpoint!r}: expected None, a bool, an int segment length, a tuple of "
                         "them, 'nested', 'binomial' or a Checkpointing")
    for s in plan.segments:
        if n % s:
            raise ValueError(f"checkpoint segment {s} does not divide n_steps={n}: there is no remainder segment; "
                             f"choose a length that divides n_steps (nearest: {_nearest_divisors(s, n)})")
    if not _nests(set(plan.segments) | _fixed_sizes(n, save_every, truncate)):
        raise ValueError(_nest_error(n, save_every, truncate, plan.segments))
    return plan


def block_sizes(n, save_every, segments, truncate) -> list[int]:
    """The nest of block lengths of :func:`make_simulate`, from one step to ``n``."""
    return sorted({1} | set(segments) | _fixed_sizes(n, save_every, truncate))
