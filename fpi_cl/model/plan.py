"""The fixed plan of the free-step generator (docs/method.md §2), shared by kernels and reference.

A path of N free steps is built depth first from the span (0, N): a span of n >= 4
steps is split at lo + n // 2 (unequal halves make every N >= 2 reachable), a span of
3 is a cap and a span of 2 a circle. Depth first, the leaves emit the steps in path
order, so joints are weighed as they appear and pending spans fit in a stack of
~log2(N) slots: memory per path does not grow with M. The plan is data known at build
time, so the kernel loop has no data-dependent branches and every work-item draws its
uniforms in the same order.

Slots: a node reads its span from slot s; a split writes its second half to slot s and
its first half to slot s + 1, which the next node (the first half) reads.
"""
from __future__ import annotations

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
def generator_plan(n_free: int) -> tuple[tuple[int, int, int], ...]:
    """Nodes (lo, hi, slot) in the order the generator visits them (pre-order)."""
    if n_free < 2:
        raise ValueError("the generator needs at least 2 free steps (M >= 4)")
    plan, stack = [], [(0, n_free)]
    while stack:
        slot = len(stack) - 1
        lo, hi = stack.pop()
        plan.append((lo, hi, slot))
        n = hi - lo
        if n >= 4:
            mid = lo + n // 2
            stack.append((mid, hi))     # slot `slot`
            stack.append((lo, mid))     # slot `slot + 1`, visited next
    return tuple(plan)


def slots(n_free: int) -> int:
    return 1 + max(s for _, _, s in generator_plan(n_free)) + 1


def uniforms_per_path(n_free: int) -> int:
    return sum(UNIFORMS[node_kind(hi - lo)] for lo, hi, _ in generator_plan(n_free))


def build_defines(n_free: int) -> dict[str, str]:
    plan = generator_plan(n_free)
    return {
        "FPI_N_FREE": str(n_free),
        "FPI_N_NODES": str(len(plan)),
        "FPI_N_SLOTS": str(slots(n_free)),
        "FPI_PLAN_SPAN": ",".join(str(hi - lo) for lo, hi, _ in plan),
        "FPI_PLAN_SLOT": ",".join(str(s) for _, _, s in plan),
    }
