"""Declaring a configuration key: :func:`opt` and how a declared key is described.

A key of a section is a dataclass field made by :func:`opt`, which keeps the key's documentation and
validation rules (bounds, choices, length, an extra check, whether a path is relative to the config file,
the description of a default that depends on other keys) in the field's metadata. The loader
(:mod:`companion.config.loading`) enforces these rules, and the writers (:mod:`companion.config.dump`,
:mod:`companion.config.reference`) describe them with :func:`type_name`, :func:`fmt_default` and
:func:`fmt_range`: one declaration per key, read by every part of the package.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import field
from pathlib import Path
from typing import Any

from companion.errors import FileKeyError

__all__ = ["ConfigError", "fmt_default", "fmt_range", "hints", "opt", "type_name"]


class ConfigError(FileKeyError):
    """An invalid configuration file or override (the source is ``"<overrides>"`` for
    :meth:`CompanionConfig.with_overrides`)."""


def opt(
    default: Any,
    doc: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
    check: Callable[[Any], str | None] | None = None,
    relative_to_config: bool = False,
    auto: str | None = None,
) -> Any:
    """A dataclass field with its documentation and validation rules.

    Parameters
    ----------
    default : Any
        Default value (``None`` with ``auto`` for a default that depends on other keys).
    doc : str
        Unit and meaning, one line.
    gt, ge, lt, le : float, optional
        Bounds (of each element, for a list).
    choices : tuple, optional
        Allowed values.
    length : int, optional
        Exact length of a list.
    check : callable, optional
        Extra check of the converted value: returns a problem or ``None``.
    relative_to_config : bool
        A path resolved against the config file's folder.
    auto : str, optional
        Description of the default when it depends on other keys (shown in the reference).
    """
    meta = {
        "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "length": length,
        "check": check, "relative_to_config": relative_to_config, "auto": auto,
    }
    return field(default=default, metadata=meta)


def hints(cls: type) -> dict[str, Any]:
    """The resolved type of every field of a section dataclass (``Path`` resolved even for a dataclass made
    elsewhere from these fields)."""
    return typing.get_type_hints(cls, globalns=globals())


def type_name(tp: Any) -> str:
    """The type of a key as the reference and the error messages name it (``float``, ``list[int]``, ``path`` ...)."""
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        return " | ".join(type_name(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is tuple:
        return f"list[{type_name(typing.get_args(tp)[0])}]"
    if tp is Path:
        return "path"
    return getattr(tp, "__name__", str(tp))


def fmt_default(f: dataclasses.Field) -> str:
    """A key's default as the reference shows it (TOML-like; the ``auto`` description for a derived one)."""
    if f.metadata.get("auto") and f.default is None:
        return f.metadata["auto"]
    d = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str | Path):
        return f'"{d}"'
    if isinstance(d, tuple):
        return "[" + ", ".join(repr(x) if not isinstance(x, str) else f'"{x}"' for x in d) + "]"
    return repr(d)


def fmt_range(meta: Mapping[str, Any]) -> str:
    """A key's bounds, choices and length as the reference shows them (``"> 0.0, <= 10.0"``)."""
    parts = []
    for k, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(k) is not None:
            parts.append(f"{sym} {meta[k]}")
    if meta.get("choices"):
        parts.append("one of " + ", ".join(f'"{c}"' if isinstance(c, str) else repr(c) for c in meta["choices"]))
    if meta.get("length"):
        parts.append(f"{meta['length']} elements")
    return ", ".join(parts)

