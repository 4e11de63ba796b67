"""Config files as YAML, read strictly and within bounds.

- Scalars follow YAML 1.2's core schema, not 1.1's: `010` is ten (not octal eight),
  `1:30` is text (not ninety), only true/false are booleans (not yes/no/on/off).
- A key given twice in one mapping is an error, not a silent "last one wins".
- The input is bounded before anything is built: at most MAX_BYTES of text, MAX_DEPTH
  levels of nesting, MAX_VALUES values once aliases are expanded (an alias bomb is
  refused in microseconds instead of hanging).
Errors are UserError lines naming the file and line.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from fpi_cl.errors import UserError

MAX_BYTES = 1 << 20        # a config is a few hundred bytes; this is a generous bound
MAX_DEPTH = 32
MAX_VALUES = 100_000
QUOTE_CHARS = 40           # at most this much of a bad value is quoted in an error

_CORE_RESOLVERS = [
    ("tag:yaml.org,2002:bool", r"^(?:true|True|TRUE|false|False|FALSE)$", "tTfF"),
    ("tag:yaml.org,2002:int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", "-+0123456789"),
    ("tag:yaml.org,2002:float",
     r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
     r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$", "-+0123456789."),
    ("tag:yaml.org,2002:null", r"^(?:~|null|Null|NULL|)$", ["~", "n", "N", ""]),
]


class StrictLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core scalars and no duplicate keys."""


StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers
            if tag not in {t for t, _, _ in _CORE_RESOLVERS}]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
for _tag, _pattern, _first in _CORE_RESOLVERS:
    StrictLoader.add_implicit_resolver(_tag, re.compile(_pattern), list(_first))


MAX_INT_DIGITS = 40     # far past any count or seed (2^64 has 20 digits)


def _construct_int(loader, node):
    # An explicit !!int tag can put any text here; long digit strings are refused before
    # Python's own conversion limit turns them into a traceback.
    text = loader.construct_scalar(node)
    digits = text.lstrip("+-")
    if len(digits) > MAX_INT_DIGITS:
        raise ConstructorError(None, None, f"an integer of {len(digits)} digits", node.start_mark)
    try:
        return int(text, 0) if digits[:2] in ("0o", "0x") else int(text, 10)
    except ValueError:
        raise ConstructorError(None, None, f"{_quote(text)} is not an integer", node.start_mark) from None


def _construct_float(loader, node):
    text = loader.construct_scalar(node).lower()
    if text.endswith(".inf"):
        return float("-inf") if text.startswith("-") else float("inf")
    if text == ".nan":
        return float("nan")
    try:
        return float(text)
    except ValueError:        # an explicit !!float tag on text that is no number
        raise ConstructorError(None, None, f"{_quote(text)} is not a number", node.start_mark) from None


def _construct_mapping(loader, node, deep=False):
    loader.flatten_mapping(node)
    out = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise ConstructorError(None, None, "a key must be a plain value", key_node.start_mark)
        if key in out:
            raise ConstructorError(None, None, f"duplicate key {_quote(key)}", key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


StrictLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
StrictLoader.add_constructor("tag:yaml.org,2002:float", _construct_float)
StrictLoader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)


def _quote(value) -> str:
    text = repr(value)
    return text if len(text) <= QUOTE_CHARS else text[:QUOTE_CHARS - 3] + "..."


def _check_size(root) -> None:
    """Depth and expanded size of the node graph (aliases count every time they are used)."""
    stack, values = [(root, 1)], 0
    while stack:
        node, depth = stack.pop()
        values += 1
        if values > MAX_VALUES:
            raise ConstructorError(None, None, f"more than {MAX_VALUES} values once aliases are "
                                   "expanded", node.start_mark)
        if depth > MAX_DEPTH:
            raise ConstructorError(None, None, f"nested more than {MAX_DEPTH} levels deep",
                                   node.start_mark)
        if isinstance(node, SequenceNode):
            stack.extend((child, depth + 1) for child in node.value)
        elif isinstance(node, MappingNode):
            for k, v in node.value:
                stack.extend(((k, depth + 1), (v, depth + 1)))
        elif not isinstance(node, ScalarNode):
            raise ConstructorError(None, None, "unexpected YAML node", node.start_mark)


def load_yaml_text(text: str, source: str):
    """The document in `text` (None when empty); UserError naming `source` when it is not
    valid YAML or exceeds the bounds."""
    if len(text) > MAX_BYTES:
        raise UserError(f"{source}: larger than {MAX_BYTES // 1024} KiB; a config is a few lines")
    if "\0" in text:
        raise UserError(f"{source}: holds a NUL character; a config is text")
    loader = None
    try:
        loader = StrictLoader(text)     # reads the text: a control character fails here
        try:
            root = loader.get_single_node()
        except RecursionError:
            raise UserError(f"{source}: invalid YAML: nested more than {MAX_DEPTH} levels deep") from None
        if root is None:
            return None
        _check_size(root)
        return loader.construct_document(root)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or "invalid YAML"
        if isinstance(err, yaml.reader.ReaderError):     # a control character, bad encoding
            problem = f"character U+{err.character:04X} at position {err.position} is not allowed in YAML"
        raise UserError(f"{source}: invalid YAML{where}: {problem}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml(path):
    """The YAML document in the file at `path`, read strictly (see the module's notes)."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir() and not path.is_file():
            # a FIFO would block the read, /dev/zero never end it
            raise UserError(f"{_quote(str(path))}: not a regular file; a config is a file")
        if path.stat().st_size > MAX_BYTES:
            raise UserError(f"{path}: larger than {MAX_BYTES // 1024} KiB; a config is a few lines")
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as err:
        raise UserError(f"{path}: cannot read ({err.__class__.__name__})") from None
    except (OSError, ValueError) as err:      # a NUL or an over-long name in the path itself
        raise UserError(f"{_quote(str(path))}: cannot read ({err.__class__.__name__})") from None
    return load_yaml_text(text, str(path))


MAX_SETTINGS = 100


def parse_setting(text: str) -> tuple[list[str], object]:
    """`KEY.SUB=VALUE` of a `--set` option: the key path and the value, read as YAML
    (`--set receiver.pixels=[128,128]`, `--set sampler=generator`)."""
    source = f"--set {text}"
    key, sep, value = text.partition("=")
    path = key.strip().split(".")
    if not sep or not all(p and p.replace("_", "").isalnum() for p in path):
        raise UserError(f"{_quote(source)}: must be KEY=VALUE or KEY.SUB=VALUE (keys as in the config)")
    return path, load_yaml_text(value, source)


def apply_settings(data, settings, source: str):
    """`data` (a config's YAML document) with each `--set` applied: nested keys are made as
    needed; setting a key inside a non-mapping is an error naming it."""
    if not settings:
        return data
    if len(settings) > MAX_SETTINGS:
        raise UserError(f"--set: at most {MAX_SETTINGS} settings")
    out = dict(data) if isinstance(data, dict) else {}
    if data is not None and not isinstance(data, dict):
        raise UserError(f"{source}: the config must be a mapping of keys to use --set")
    for text in settings:
        path, value = parse_setting(text)
        node = out
        for i, key in enumerate(path[:-1]):
            child = node.get(key)
            if child is None:
                child = {}
            elif not isinstance(child, dict):
                raise UserError(f"--set {text}: {'.'.join(path[:i + 1])} is not a mapping in {source}")
            node[key] = child = dict(child)
            node = child
        node[path[-1]] = value
    return out
