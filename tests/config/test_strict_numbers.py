"""A quoted number where a number goes (`segments: "6"`, `sigma_b: "0.1"`) is an error naming
the key, in every config model and every nested block: the test walks the models' fields, so
a key added later is covered without being listed here."""
from __future__ import annotations

import copy
import types
import typing

import pytest
from pydantic import BaseModel

from fpi_cl.config.scene import RenderConfig, parse_render_config
from fpi_cl.config.solve import SolveConfig, parse_solve_config
from fpi_cl.config.validation import ValidationConfig, parse_validation_config
from fpi_cl.errors import UserError

# Valid documents that hold every optional block, so each nested field can be reached.
SOLVE = dict(segments=6, paths=1000, seed=3, arclength=12.0,
             sweep=dict(arclength=[12.0, 14.0], receiver_angle_deg=[0.0, 90.0]),
             chain=dict(length=100), smc=dict(particles=64), batch_paths=512, work_group_size=64)
RENDER = dict(segments=10, paths_per_pixel=100, receiver=dict(pixels=[5, 4]),
              objects=[dict(type="sphere", center=[0, 0, 5], radius=1.0),
                       dict(type="vdb", file="cloud.vdb", transform=dict(scale=2.0))],
              batch_paths=512, work_group_size=64)
VALIDATION = dict(segments=5, sweep=dict(arclength=[12.0], receiver_angle_deg=[0.0]),
                  convergence=dict(paths=[1000, 10000], full=[100000]), smc=dict(runs=2))
# weight: physical's medium keys (medium.g, medium.refractive_index) are refused with the
# other weights, and the forward block and receiver.voxel with other solvers, so they are
# walked in a physical (forward, direction-integrated) solve only.
PHYSICAL = dict(weight="physical", segments=6, paths=1000, arclength=12.0,
                medium=dict(g=0.9, refractive_index=1.4, epsilon=0.0), forward=dict(guide="diffusion"),
                receiver=dict(position=[10.0, 0.0, 0.0], direction="integrate", voxel=1.0))
PHYSICAL_ONLY = {("medium", "g"), ("medium", "refractive_index"), ("forward", "defensive"),
                 ("receiver", "voxel")}
# Each walked in its resolved form, every key present (a required key inside a default
# block, such as source.position, then has its neighbours).
KINDS = [(kind, model, parse, parse(doc).model_dump(mode="json"))
         for kind, model, parse, doc in [("solve", SolveConfig, parse_solve_config, SOLVE),
                                         ("render", RenderConfig, parse_render_config, RENDER),
                                         ("validation", ValidationConfig, parse_validation_config,
                                          VALIDATION),
                                         ("physical", SolveConfig, parse_solve_config, PHYSICAL)]]

NUMBERS = (int, float)


def _strip(annotation):
    """The annotation without Optional / Annotated wrappers; a union of models stays."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(args) != 1:
                return args
            annotation = args[0]
        else:
            return annotation


def _is_model(t) -> bool:
    return isinstance(t, type) and issubclass(t, BaseModel)


def _get(doc, path):
    for key in path:
        if isinstance(doc, dict):
            doc = doc.get(key)
        elif isinstance(doc, list) and isinstance(key, int) and key < len(doc):
            doc = doc[key]
        else:
            return None
    return doc


def numeric_fields(model, doc, path=()):
    """(key path, number that is valid there, element index or None) for every numeric
    field of `model` and the models inside it; list-valued fields give their first element."""
    for name, info in model.model_fields.items():
        here = path + (name,)
        t = _strip(info.annotation)
        current = _get(doc, here)
        if current is None and not info.is_required() and info.default is not None:
            current = info.default
        if _is_model(t):
            yield from numeric_fields(t, doc, here)
        elif t in NUMBERS:
            yield here, current if current is not None else 1, None
        elif typing.get_origin(t) in (tuple, list):
            args = typing.get_args(t)
            item_type = _strip(args[0]) if args else None
            if item_type in NUMBERS:
                yield here, list(current) if current else [1], 0
            elif isinstance(item_type, list):      # a union of object models (render objects)
                for i, item in enumerate(current or []):
                    member = next(m for m in item_type if
                                  typing.get_args(m.model_fields["type"].annotation)[0] == item["type"])
                    yield from numeric_fields(member, doc, here + (i,))


def _set(doc, path, value):
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        if isinstance(node, dict):
            node = node.setdefault(key, {})
        else:
            node = node[key]
    node[path[-1]] = value
    return doc


def _cases():
    for kind, model, parse, doc in KINDS:
        for path, value, index in numeric_fields(model, doc):
            if (path in PHYSICAL_ONLY) != (kind == "physical"):
                continue      # the physical solve adds its own keys, the rest walk the others
            yield pytest.param(kind, parse, doc, path, value, index,
                               id=f"{kind}:{'.'.join(map(str, path))}")


CASES = list(_cases())


def test_the_walk_finds_the_nested_fields():
    ids = {c.id for c in CASES}
    for expected in ("solve:segments", "solve:medium.sigma_b", "solve:source.position",
                     "solve:sweep.arclength", "solve:chain.length", "solve:smc.cess",
                     "render:receiver.pixels", "render:objects.0.radius",
                     "render:objects.1.transform.scale", "render:arclength.max_factor",
                     "validation:convergence.full", "validation:smc.particles",
                     "physical:medium.g", "physical:medium.refractive_index",
                     "physical:forward.defensive", "physical:receiver.voxel"):
        assert expected in ids, expected


@pytest.mark.parametrize("kind, parse, doc, path, value, index", CASES)
def test_a_quoted_number_is_refused(kind, parse, doc, path, value, index):
    if index is None:
        good, quoted = value, str(value)
    else:
        good = list(value)
        quoted = list(value)
        quoted[index] = str(value[index])
    parse(_set(doc, path, good), "c.yaml")          # the number itself is valid there
    key = ".".join(map(str, path))
    with pytest.raises(UserError) as err:
        parse(_set(doc, path, quoted), "c.yaml")
    message = str(err.value)
    assert message.startswith(f"c.yaml: {key}"), message
    assert "\n" not in message
