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
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from typing import Any


def add_config_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: Callable[..., Any],
    names: Sequence[str],
    *,
    prefix: str = "",
    flags: Mapping[str, Sequence[str]] | None = None,
    choices: Mapping[str, Sequence[Any]] | None = None,
    metavars: Mapping[str, str | tuple[str, ...]] | None = None,
    types: Mapping[str, type] | None = None,
    defaults: Any = None,
) -> None:
    """Add one option per field ``names`` of dataclass ``cls`` (or per parameter of a
    function ``cls``, documented in its ``Args:`` section).

    Each option is ``--<prefix><field-name>`` (``flags`` gives a field its own option
    strings, the first one naming it) and stores under ``<prefix><field_name>`` (dashes as
    underscores). ``choices`` restricts a field's values; ``defaults`` (an instance of
    ``cls``, or a phrase such as ``"the preset's"``) is what ``--help`` shows as each
    default, the class defaults otherwise. ``types`` gives the command-line type of a
    field whose annotation admits more than the command line can say (a union of kinds).
    """
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    known = _defaults(cls)
    for name in names:
        if name not in known:
            raise ValueError(f"{cls.__name__} has no field {name!r}")
        dest = f"{prefix}{name}".replace("-", "_")
        strings = list((flags or {}).get(name, ())) or [f"--{dest.replace('_', '-')}"]
        if isinstance(defaults, str):
            default = defaults
        else:
            default = known[name] if defaults is None else getattr(defaults, name)
        kind = (types or {}).get(name) or _unwrap_optional(hints[name])
        kwargs: dict[str, Any] = {"dest": dest, "default": None}
        doc = docs.get(name, "")
        said = default is dataclasses.MISSING or "default" in doc.lower()
        shown = "" if said else f" (default: {_show(default)})"
        kwargs["help"] = (doc + shown).strip() or None
        if kind is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(kind) is tuple:
            items = typing.get_args(kind)
            variadic = len(items) == 2 and items[1] is Ellipsis
            kwargs["type"] = items[0]
            kwargs["nargs"] = "+" if variadic else len(items)
        elif typing.get_origin(kind) in (list, Sequence):
            kwargs["type"] = typing.get_args(kind)[0]
            kwargs["nargs"] = "+"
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
    args: argparse.Namespace, cls: Callable[..., Any], names: Sequence[str], *, prefix: str = ""
) -> dict[str, Any]:
    """The fields ``names`` of ``cls`` given on the command line (tuples for lists)."""
    given: dict[str, Any] = {}
    for name in names:
        value = getattr(args, f"{prefix}{name}".replace("-", "_"))
        if value is not None:
            given[name] = tuple(value) if isinstance(value, list) else value
    return given


@cache
def field_docs(cls: Callable[..., Any]) -> dict[str, str]:
    """One-line documentation of each field: the string under it, else its ``Attributes:``
    entry in the class docstring (a function's: its ``Args:`` entries)."""
    section = "Attributes" if isinstance(cls, type) else "Args"
    docs = _attributes_section(inspect.getdoc(cls) or "", section)
    if not isinstance(cls, type):
        return docs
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


def _attributes_section(docstring: str, section: str = "Attributes") -> dict[str, str]:
    docs: dict[str, str] = {}
    match = re.search(rf"^{section}:\n((?:[ ]+.*\n?)+)", docstring, flags=re.MULTILINE)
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


def _defaults(cls: Callable[..., Any]) -> dict[str, Any]:
    """Each field's (or parameter's) default; ``dataclasses.MISSING`` where it has none."""
    if dataclasses.is_dataclass(cls):
        found: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                found[f.name] = f.default
            elif f.default_factory is not dataclasses.MISSING:
                found[f.name] = f.default_factory()
            else:
                found[f.name] = dataclasses.MISSING
        return found
    return {
        name: dataclasses.MISSING if p.default is inspect.Parameter.empty else p.default
        for name, p in inspect.signature(cls).parameters.items()
    }


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    return str(value)
