"""Command-line arguments generated from frozen config dataclasses: one source of truth for every option.

Each field of a config dataclass becomes one option, named after the field (``loss_scale`` → ``--loss-scale``),
typed after its annotation, with the dataclass default (or a preset's value) as its default and the field's
docstring as its help text. Field docstrings are read from the class source: an attribute docstring (a string
right after the field) or the entry of the Google-style ``Attributes:`` section. So the defaults and their
documentation live once, in the config class, and the CLI cannot drift from them.

Supported annotations: ``bool`` (``--x`` / ``--no-x``), ``int``, ``float``, ``str``, ``Literal[...]``
(choices), ``X | None`` (the word ``none`` gives ``None``), ``tuple[T, T]`` (a fixed count), ``tuple[T, ...]``
(any count), and ``tuple[tuple[str, float], ...]`` (``NAME=WEIGHT`` items). Other fields (nested configs) are
left to the command, which composes them.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import re
import textwrap
import types
import typing
from collections.abc import Callable, Iterable
from functools import lru_cache
from typing import Any

NONE = "none"
"""The word that stands for ``None`` in an optional option."""


@lru_cache(maxsize=64)
def field_docs(cls: type) -> dict[str, str]:
    """The documentation of each field of a dataclass, from attribute docstrings or ``Attributes:``.

    Returns:
        Field name → the text, whitespace collapsed and reStructuredText roles removed.
    """
    docs: dict[str, str] = {}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):  # no source (e.g. a frozen interpreter)
        tree = None
    if tree is not None and isinstance(tree.body[0], ast.ClassDef):
        body = tree.body[0].body
        for node, following in itertools.pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)
            ):
                docs[node.target.id] = following.value.value
    docs = {**_attributes_section(inspect.getdoc(cls) or ""), **docs}
    return {name: _plain(text) for name, text in docs.items()}


def _attributes_section(doc: str) -> dict[str, str]:
    """Entries of a Google-style ``Attributes:`` section."""
    out: dict[str, str] = {}
    lines = doc.splitlines()
    if "Attributes:" not in (line.strip() for line in lines):
        return out
    start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:") + 1
    current = None
    for line in lines[start:]:
        if line.strip() and not line.startswith(" "):
            break  # the next section
        match = re.match(r"^ {4}(\w+):\s*(.*)$", line)
        if match:
            current = match.group(1)
            out[current] = match.group(2)
        elif current is not None and line.strip():
            out[current] += " " + line.strip()
    return out


def _plain(text: str) -> str:
    text = " ".join(text.split())
    text = re.sub(r":\w+:`~?([^`]+)`", lambda m: m.group(1).split(".")[-1], text)
    return text.replace("``", "").replace("%", "%%")  # argparse formats help strings with %


def flag(name: str, prefix: str = "") -> str:
    """The option string of field ``name``: ``--{prefix}{name with - for _}``."""
    return "--" + (prefix + name).replace("_", "-")


def dest(name: str, prefix: str = "") -> str:
    """The attribute of the parsed namespace that holds field ``name``."""
    return (prefix + name).replace("-", "_")


def _optional(annotation: Any) -> tuple[Any, bool]:
    """``(T, True)`` for ``T | None``, else ``(annotation, False)``."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(rest) == 1 and len(rest) < len(typing.get_args(annotation)):
            return rest[0], True
    return annotation, False


def _scalar(kind: Any, optional: bool) -> Callable[[str], Any]:
    """A converter of one command-line word to ``kind`` (``none`` → ``None`` when optional)."""

    def convert(text: str) -> Any:
        if optional and text.lower() == NONE:
            return None
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        return text

    convert.__name__ = getattr(kind, "__name__", "value")  # argparse names the type in its error messages
    return convert


def _weighted(text: str) -> tuple[str, float]:
    name, sep, weight = text.partition("=")
    if not name:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT, got {text!r}")
    try:
        return name, float(weight) if sep else 1.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT, got {text!r}") from None


def _option(annotation: Any) -> dict[str, Any] | None:
    """The ``add_argument`` keywords of a field annotation; ``None`` if the CLI cannot express it."""
    kind, optional = _optional(annotation)
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is bool and not optional:
        return {"action": argparse.BooleanOptionalAction}
    if kind in (int, float, str):
        return {"type": _scalar(kind, optional), "metavar": kind.__name__.upper()}
    if origin is typing.Literal:
        return {"type": _scalar(type(args[0]), optional), "choices": [*args, *([None] if optional else [])]}
    if origin is tuple and args:
        return _tuple_option(args, optional)
    return None


def _tuple_option(args: tuple[Any, ...], optional: bool) -> dict[str, Any] | None:
    """Keywords of ``tuple[T, ...]`` (any count) and ``tuple[T, T]`` (a fixed count, optionally ``None``)."""
    if len(args) == 2 and args[1] is Ellipsis:
        item, option = args[0], None
        if typing.get_origin(item) is tuple and typing.get_args(item) == (str, float):
            option = {"type": _weighted, "metavar": "NAME=WEIGHT"}
        elif typing.get_origin(item) is typing.Literal:
            choices = typing.get_args(item)
            option = {"type": _scalar(type(choices[0]), False), "choices": list(choices)}
        elif item in (int, float, str):
            option = {"type": _scalar(item, False), "metavar": item.__name__.upper()}
        return None if option is None else {**option, "nargs": "*"}
    if all(a in (int, float, str) for a in args) and len(set(args)) == 1:
        metavar = args[0].__name__.upper()
        if optional:  # N values, or the one word "none"
            return {"action": _optional_tuple(len(args), args[0]), "nargs": "+", "metavar": metavar}
        return {"type": _scalar(args[0], False), "nargs": len(args), "metavar": metavar}
    return None


def _optional_tuple(count: int, kind: type) -> type[argparse.Action]:
    """An action that takes exactly ``count`` values of ``kind``, or the single word ``none``."""

    class OptionalTuple(argparse.Action):
        def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
            if len(values) == 1 and values[0].lower() == NONE:
                setattr(namespace, self.dest, None)
                return
            if len(values) != count:
                raise argparse.ArgumentError(self, f"expected {count} values or {NONE!r}, got {len(values)}")
            try:
                setattr(namespace, self.dest, tuple(kind(v) for v in values))
            except ValueError:
                raise argparse.ArgumentError(self, f"expected {count} {kind.__name__} values, got {values}") from None

    return OptionalTuple


def _show(value: Any) -> str:
    if value is None:
        return NONE
    if isinstance(value, tuple):
        return " ".join(f"{v[0]}={v[1]:g}" if isinstance(v, tuple) else f"{v}" for v in value) or "empty"
    return f"{value}"


def add_config(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    prefix: str = "",
    exclude: Iterable[str] = (),
    defaults: dict[str, Any] | None = None,
) -> list[str]:
    """Add one option per field of dataclass ``cls`` that the CLI can express.

    Args:
        parser: The parser or argument group.
        cls: A dataclass.
        prefix: Prepended to every option name (e.g. ``"filter_"`` gives ``--filter-margin``).
        exclude: Fields left out (the command sets or composes them).
        defaults: Values replacing the dataclass defaults (a preset).

    Returns:
        The names of the fields added.
    """
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    defaults = defaults or {}
    added = []
    for f in dataclasses.fields(cls):
        if f.name in exclude or not f.init:
            continue
        if f.name in defaults:
            default = defaults[f.name]
        elif f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = None
        option = _option(hints[f.name])
        if option is None:
            continue
        text = docs.get(f.name, "")
        positional = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if positional:
            parser.add_argument(dest(f.name, prefix), help=text, **{k: v for k, v in option.items() if k != "metavar"})
        else:
            help_text = f"{text} (default: {_show(default)})" if text else f"(default: {_show(default)})"
            key = dest(f.name, prefix)
            parser.add_argument(flag(f.name, prefix), dest=key, default=default, help=help_text, **option)
        added.append(f.name)
    return added


def build(cls: type, namespace: argparse.Namespace, *, prefix: str = "", **fixed: Any) -> Any:
    """An instance of ``cls`` from the options :func:`add_config` added, plus ``fixed`` fields.

    Raises:
        ValueError: the config's own validation, naming the field.
    """
    values = {}
    for f in dataclasses.fields(cls):
        key = dest(f.name, prefix)
        if f.name in fixed:
            values[f.name] = fixed[f.name]
        elif hasattr(namespace, key):
            value = getattr(namespace, key)
            values[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**values)
