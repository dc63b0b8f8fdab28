"""Command-line options generated from the config dataclasses.

Every option a command offers for a config field is made here from the field itself: its
type, its default (shown in ``--help``, never restated) and its documentation (the class
docstring's ``Attributes:`` entry or the string under the field). An option left unset is
``None`` and keeps the config's own value, so there is one default per option and one way
to override it: :func:`overrides` collects the options given, and the command builds its
config with ``dataclasses.replace`` (or the config's constructor).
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
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any


def add_config_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    names: Sequence[str],
    *,
    prefix: str = "",
    flags: Mapping[str, Sequence[str]] | None = None,
    choices: Mapping[str, Sequence[Any]] | None = None,
    metavars: Mapping[str, str | tuple[str, ...]] | None = None,
    defaults: Any = None,
) -> None:
    """Add one option per field ``names`` of dataclass ``cls``.

    Each option is ``--<prefix><field-name>`` (``flags`` gives a field its own option
    strings, the first one naming it) and stores under ``<prefix><field_name>`` (dashes as
    underscores). ``choices`` restricts a field's values; ``defaults`` (an instance of
    ``cls``, or a phrase such as ``"the preset's"``) is what ``--help`` shows as each
    default, the class defaults otherwise.
    """
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    for name in names:
        if name not in known:
            raise ValueError(f"{cls.__name__} has no field {name!r}")
        dest = f"{prefix}{name}".replace("-", "_")
        strings = list((flags or {}).get(name, ())) or [f"--{dest.replace('_', '-')}"]
        default = defaults if isinstance(defaults, str) else _default(known[name], defaults)
        kind = _unwrap_optional(hints[name])
        kwargs: dict[str, Any] = {"dest": dest, "default": None}
        shown = "" if default is dataclasses.MISSING else f" (default: {_show(default)})"
        kwargs["help"] = (docs.get(name, "") + shown).strip() or None
        if kind is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(kind) is tuple:
            items = typing.get_args(kind)
            variadic = len(items) == 2 and items[1] is Ellipsis
            kwargs["type"] = items[0]
            kwargs["nargs"] = "+" if variadic else len(items)
        else:
            kwargs["type"] = kind
        if choices and name in choices:
            kwargs["choices"] = tuple(choices[name])
        if metavars and name in metavars:
            kwargs["metavar"] = metavars[name]
        elif kind is not bool and "choices" not in kwargs:
            kwargs["metavar"] = name.upper()
        parser.add_argument(*strings, **kwargs)


def overrides(
    args: argparse.Namespace, cls: type, names: Sequence[str], *, prefix: str = ""
) -> dict[str, Any]:
    """The fields ``names`` of ``cls`` given on the command line (tuples for lists)."""
    given: dict[str, Any] = {}
    for name in names:
        value = getattr(args, f"{prefix}{name}".replace("-", "_"))
        if value is not None:
            given[name] = tuple(value) if isinstance(value, list) else value
    return given


@cache
def field_docs(cls: type) -> dict[str, str]:
    """One-line documentation of each field: the string under it, else its ``Attributes:``
    entry in the class docstring."""
    docs = _attributes_section(inspect.getdoc(cls) or "")
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return docs
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node, after in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = _first_sentence(after.value.value)
    return docs


def _attributes_section(docstring: str) -> dict[str, str]:
    docs: dict[str, str] = {}
    match = re.search(r"^Attributes:\n((?:[ ]+.*\n?)+)", docstring, flags=re.MULTILINE)
    if not match:
        return docs
    name = None
    for line in match.group(1).splitlines():
        entry = re.match(r"^ {4}(\w+):\s*(.*)$", line)
        if entry:
            name = entry.group(1)
            docs[name] = entry.group(2)
        elif name is not None:
            docs[name] += " " + line.strip()
    return {key: _first_sentence(text) for key, text in docs.items()}


def _first_sentence(text: str) -> str:
    """The first sentence, without reStructuredText markup (``x``, :data:`X`)."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", " ".join(text.split()))
    text = text.replace("``", "").replace('"', "")
    return text.split(". ")[0].rstrip(".")


def _unwrap_optional(kind: Any) -> Any:
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        rest = [arg for arg in typing.get_args(kind) if arg is not type(None)]
        if len(rest) == 1:
            return rest[0]
    return kind


def _default(field: dataclasses.Field, instance: Any) -> Any:
    if instance is not None:
        return getattr(instance, field.name)
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    return str(value)
