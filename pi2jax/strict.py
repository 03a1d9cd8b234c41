"""Strict construction of frozen config dataclasses from plain dicts (YAML, CLI).

An unknown key is an error naming it (with the closest valid key); a value of the wrong
type is an error naming the field and the value. Nested dataclass fields are built
recursively; tuples of numbers accept lists. Every float must be finite and every int fit
in int32 (both are used inside jitted code), whatever dataclass declares them; true/false
is never a number. A value quoted in a message is cut to :data:`REPR_LIMIT` characters.
:func:`parse_yaml` reads YAML as configs are read: duplicate keys refused, ``1e3`` a float,
merge keys (``<<: *base``) as PyYAML reads them, and what aliases can expand to bounded.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import difflib
import math
import re
import types
import typing
from typing import Any, Mapping

import yaml

from pi2jax.errors import ConfigError  # noqa: F401  (defined in pi2jax.errors, importable from here as before)


class _OutOfRange(ConfigError):
    """A value of the right type beyond what the computation's dtype holds."""


INT_LIMIT = 2**31  # ints are int32 inside jitted code
FLOAT_LIMIT = 3.4028234663852886e38  # float32's largest: floats are float32 inside jitted code
REPR_LIMIT = 200  # characters of a value quoted in a message
# What aliases may add to a document: an alias repeats the whole node its anchor names, so
# nine levels of nine aliases (a 712-byte file) would expand to 9**9 values. A real config
# reuses a list or a section a few times: a few hundred values.
MAX_ALIAS_NODES = 50_000
MAX_ALIAS_CHARS = 1_000_000  # scalar text repeated by aliases (one long string, many aliases)
MAX_YAML_DEPTH = 100  # nesting (aliases included): deeper overflows the recursive composer and copies


def clip(text: str, limit: int = REPR_LIMIT) -> str:
    """``text``, or its first ``limit`` characters and its length when longer."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def name_list(names, limit: int = 200) -> str:
    """``names`` joined for a message, as many as fit in ``limit`` characters, then how many more."""
    names, shown = list(names), []
    for n in names:
        if shown and len(", ".join([*shown, n])) > limit:
            break
        shown.append(n)
    rest = len(names) - len(shown)
    return ", ".join(shown) + (f", ... and {rest} more" if rest else "")


def short_repr(value: Any, limit: int = REPR_LIMIT) -> str:
    """``repr(value)`` cut to ``limit`` characters, for quoting a user value in a message."""
    try:
        text = repr(value)
    except ValueError:  # an int over sys.get_int_max_str_digits() digits
        text = f"<{type(value).__name__} too large to show>"
    return clip(text, limit)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:  # Optional[X]: X's own message
            return _coerce(value, options[0], where)
        out_of_range = None
        for a in options:
            try:
                return _coerce(value, a, where)
            except _OutOfRange as e:  # of the right type but too large: that is what to say
                out_of_range = out_of_range or e
            except ConfigError:
                continue
        if out_of_range is not None:
            raise out_of_range
        wanted = " or ".join(_describe(a) for a in options) + (" or null" if type(None) in args else "")
        raise ConfigError(f"{where}: expected {wanted}, got {short_repr(value)}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {short_repr(value)}")
        return from_dict(tp, value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {short_repr(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {short_repr(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (dict, Mapping) or tp in (dict,):
        return _coerce_dict(value, args, where)
    if origin is typing.Literal:
        # True == 1: without the type test Literal[1] would take true
        if not any(value == a and isinstance(value, bool) == isinstance(a, bool) for a in args):
            raise ConfigError(f"{where}: {short_repr(value)} is not one of {list(args)}")
        return value
    if _is_callable_type(tp):
        # YAML gives no callables; without this, `float | Callable` let true through as gamma = 1
        if not callable(value):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {short_repr(value)}")
        return value
    return _coerce_scalar(value, tp, where)


def _coerce_dict(value: Any, args: tuple, where: str) -> dict:
    """A mapping; its values coerced to the declared value type (``dict[str, Any]``: as is)."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {short_repr(value)}")
    if len(args) != 2 or args[1] is Any:
        return dict(value)
    return {k: _coerce(v, args[1], f"{where}.{clip(str(k), 40)}") for k, v in value.items()}


def _is_callable_type(tp: Any) -> bool:
    """``Callable`` or ``Callable[[...], ...]`` (typing or collections.abc)."""
    return tp in (typing.Callable, collections.abc.Callable) or typing.get_origin(tp) is collections.abc.Callable


def _coerce_scalar(value: Any, tp: Any, where: str) -> Any:
    """bool, int (int32 range), float (finite), str; anything else unchecked."""
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {short_repr(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {short_repr(value)}")
        if not -INT_LIMIT <= value < INT_LIMIT:
            raise _OutOfRange(f"{where}: {short_repr(value)} is out of range (integers must lie in [-2**31, 2**31))")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {short_repr(value)}")
        try:
            value = float(value)
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {short_repr(value)}")
        if abs(value) > FLOAT_LIMIT:
            raise _OutOfRange(f"{where}: {short_repr(value)} is out of range (numbers must lie within float32's "
                              f"±{FLOAT_LIMIT:.4g})")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {short_repr(value)}")
        return value
    return value


def _describe(tp: Any) -> str:
    """``tuple[float, ...]`` -> "a list of numbers" (for messages)."""
    names = {int: "an integer", float: "a number", str: "a string", bool: "true/false"}
    if tp in names:
        return names[tp]
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            inner = _describe(args[0])
            return "a list of " + {"a number": "numbers", "an integer": "integers"}.get(inner, inner.replace("a list", "lists"))
        return f"a list of {len(args)} values"
    if _is_callable_type(tp):
        return "a function (given from Python)"
    return "a mapping" if dataclasses.is_dataclass(tp) or typing.get_origin(tp) is dict else str(tp)


def from_dict(cls: type, data: Mapping[str, Any] | None, where: str = "") -> Any:
    """Build dataclass ``cls`` from ``data``; every error names the dotted field path."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f"; did you mean {'.'.join(filter(None, [where, close[0]]))!r}?" if close else ""
            raise ConfigError(f"unknown config key {short_repr('.'.join(filter(None, [where, str(key)])))}{hint}")
    kwargs = {k: _coerce(v, hints[k], ".".join(filter(None, [where, k]))) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:  # a check of ``cls`` itself: its text may quote a value in full
        raise ConfigError(f"{where or cls.__name__}: {clip(str(e), 2 * REPR_LIMIT)}") from None


def to_dict(obj: Any) -> Any:
    """Plain (YAML-safe) dict of a dataclass, tuples as lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


_MERGE_TAG = "tag:yaml.org,2002:merge"
_MERGE = object()  # stands for the merge key ``<<`` among a mapping's keys


class _Size(typing.NamedTuple):
    """What a node expands to once its aliases are followed."""

    nodes: int
    chars: int  # of scalar text
    depth: int


def _own_size(node: yaml.Node, sizes: Mapping[int, _Size]) -> _Size:
    """A node's expanded size from its children's (an alias child counts its whole target)."""
    if isinstance(node, yaml.ScalarNode):
        return _Size(1, len(node.value), 1)
    children = node.value if isinstance(node, yaml.SequenceNode) else [n for pair in node.value for n in pair]
    below = [sizes[id(c)] for c in children]
    depth = 1 + max((b.depth for b in below), default=0)
    return _Size(1 + sum(b.nodes for b in below), sum(b.chars for b in below), depth)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, stricter and closer to YAML 1.2: a key repeated in a mapping is
    an error (YAML 1.1 lets the last one win silently), and ``2e1`` / ``1e300`` are floats
    (YAML 1.1 reads a float without a dot as a string). Merge keys (``<<: *base``) read as
    with ``yaml.safe_load`` (keys of the mapping win over merged ones).

    What aliases add is counted while the document is composed, before anything is built
    from it (building shares an anchored object, but copying, printing or checking it
    walks every repetition): past :data:`MAX_ALIAS_NODES` values, :data:`MAX_ALIAS_CHARS`
    characters or :data:`MAX_YAML_DEPTH` levels the document is refused, as is an alias
    inside the node its anchor names (a recursive structure).
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._sizes: dict[int, _Size] = {}  # id(node) -> size, for nodes composed completely
        self._added = _Size(0, 0, 0)  # what aliases added so far (depth unused)
        self._depth = 0  # nesting of the node being composed
        self._checked: set[int] = set()  # ids of mappings whose own keys were checked

    def compose_document(self):
        self._sizes, self._added, self._depth, self._checked = {}, _Size(0, 0, 0), 0, set()
        try:
            return super().compose_document()
        finally:
            self._sizes = {}  # construction needs none of it

    def compose_node(self, parent, index):
        mark = self.peek_event().start_mark
        if self.check_event(yaml.AliasEvent):
            return self._compose_alias(parent, index, mark)
        if self._depth >= MAX_YAML_DEPTH:  # before recursing: the composer is recursive
            raise _too_large(f"values nested more than {MAX_YAML_DEPTH} levels deep", mark)
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        size = self._sizes[id(node)] = _own_size(node, self._sizes)
        if size.depth > MAX_YAML_DEPTH:  # aliases nest too: &b [*a], &c [*b], ...
            raise _too_large(f"values nested more than {MAX_YAML_DEPTH} levels deep (aliases included)", mark)
        return node

    def _compose_alias(self, parent, index, mark):
        """The anchored node, after adding what this repetition of it adds to the count."""
        node = super().compose_node(parent, index)  # PyYAML refuses an undefined alias
        size = self._sizes.get(id(node))
        if size is None:  # its anchor's node is still being composed
            raise _too_large("found a recursive alias (inside the node its anchor names)", mark)
        added = self._added = _Size(self._added.nodes + size.nodes, self._added.chars + size.chars, 0)
        if added.nodes > MAX_ALIAS_NODES:
            raise _too_large(
                f"aliases expand to more than {MAX_ALIAS_NODES} values (each alias repeats its anchor's node)", mark
            )
        if added.chars > MAX_ALIAS_CHARS:
            raise _too_large(f"aliases repeat more than {MAX_ALIAS_CHARS} characters of text", mark)
        return node

    def flatten_mapping(self, node):
        # PyYAML merges in place (merged pairs first, so the mapping's own keys win) and may
        # flatten a merge source before constructing it: check a mapping's keys once, before.
        if id(node) not in self._checked:
            self._checked.add(id(node))
            self._refuse_duplicate_keys(node)
        super().flatten_mapping(node)

    def _refuse_duplicate_keys(self, node: yaml.MappingNode) -> None:
        seen = set()
        for key_node, _ in node.value:
            key = _MERGE if key_node.tag == _MERGE_TAG else self.construct_object(key_node, deep=True)
            try:
                repeated = key in seen
            except TypeError:
                continue  # unhashable: reported by the base class
            if repeated:
                shown = "'<<' (merge several mappings with <<: [*a, *b])" if key is _MERGE else short_repr(key)
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping", node.start_mark, f"found a duplicate key {shown}", key_node.start_mark
                )
            seen.add(key)

    def construct_yaml_int(self, node):
        try:
            return super().construct_yaml_int(node)
        except ValueError:  # more digits than sys.get_int_max_str_digits(): not a YAMLError
            raise yaml.constructor.ConstructorError(
                None, None, f"integer of {len(node.value)} characters is too long", node.start_mark
            ) from None


def _too_large(problem: str, mark: yaml.Mark) -> yaml.composer.ComposerError:
    """A YAML error (read by :func:`yaml_problem`, turned into a ConfigError by the config loader)."""
    return yaml.composer.ComposerError(None, None, problem, mark)


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789")
)


def yaml_problem(e: yaml.YAMLError) -> str:
    """One line for a YAML error: the problem and where (PyYAML's own text spans lines)."""
    mark = getattr(e, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{clip(getattr(e, 'problem', None) or ' '.join(str(e).split()), 2 * REPR_LIMIT)}{where}"


def parse_yaml(text: str) -> Any:
    """Parse YAML text as configs are read (duplicate keys refused, ``1e3`` a float, aliases bounded).

    Raises:
        yaml.YAMLError: not valid YAML, a duplicate key, or aliases that expand too far.
    """
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a subclass of SafeLoader
