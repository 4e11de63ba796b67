"""The fixed plan of the free-step generator (SPEC §2), shared by kernels and reference.

A path of N free steps is built breadth first from the span (0, N): a span of n >= 4
steps is split at lo + n // 2 (unequal halves make every N >= 2 reachable), a span of
3 is a cap and a span of 2 a circle. The plan is data known at build time, so the
kernel loop has no data-dependent branches and every work-item draws its uniforms in
the same order.
"""
from __future__ import annotations

from collections import deque
from functools import lru_cache

# Uniforms each node kind consumes, in this order (kernels/paths.clh, reference/paths.py).
UNIFORMS = {"circle": 1, "cap": 3, "split": 4}


def node_kind(n: int) -> str:
    if n == 2:
        return "circle"
    if n == 3:
        return "cap"
    if n >= 4:
        return "split"
    raise ValueError(f"a span of {n} free steps has no generator node")


@lru_cache(maxsize=None)
def plan_children(n_free: int) -> tuple[int, ...]:
    """For each node, the index of its first child node (the second follows), or -1."""
    plan = generator_plan(n_free)
    index = {span: i for i, span in enumerate(plan)}
    out = []
    for lo, hi in plan:
        n = hi - lo
        out.append(index[(lo, lo + n // 2)] if n >= 4 else -1)
    return tuple(out)


@lru_cache(maxsize=None)
def generator_plan(n_free: int) -> tuple[tuple[int, int], ...]:
    """Spans (lo, hi) in the order the generator visits them."""
    if n_free < 2:
        raise ValueError("the generator needs at least 2 free steps (M >= 4)")
    plan, queue = [], deque([(0, n_free)])
    while queue:
        lo, hi = queue.popleft()
        plan.append((lo, hi))
        n = hi - lo
        if n >= 4:
            mid = lo + n // 2
            queue.append((lo, mid))
            queue.append((mid, hi))
    return tuple(plan)


def uniforms_per_path(n_free: int) -> int:
    return sum(UNIFORMS[node_kind(hi - lo)] for lo, hi in generator_plan(n_free))


def build_defines(n_free: int) -> dict[str, str]:
    plan = generator_plan(n_free)
    return {
        "FPI_N_FREE": str(n_free),
        "FPI_N_NODES": str(len(plan)),
        "FPI_PLAN_LO": ",".join(str(lo) for lo, _ in plan),
        "FPI_PLAN_HI": ",".join(str(hi) for _, hi in plan),
        "FPI_PLAN_KID": ",".join(str(k) for k in plan_children(n_free)),
    }
