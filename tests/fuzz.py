"""Seeded mutation of config documents for the fuzz tests: a few keys deleted, unknown keys
added, values replaced by hostile ones."""
from __future__ import annotations

import json


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


def mutate(base: dict, hostile: list, rng) -> dict:
    """A copy of `base` with 1-3 mutations drawn from `rng` (numpy Generator)."""
    data = json.loads(json.dumps(base))
    for _ in range(int(rng.integers(1, 4))):
        keys = list(_paths(data))
        path = keys[int(rng.integers(len(keys)))]
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        kind = rng.integers(5)
        if kind == 0:
            parent.pop(path[-1], None)
        elif kind == 1:
            parent["unknown_" + str(rng.integers(9))] = 1
        else:
            parent[path[-1]] = hostile[int(rng.integers(len(hostile)))]
    return data
