"""Writing a configuration as TOML: :func:`dump_config`.

The harness writes its companions' configuration files with it. The text is checked as a loaded file is
(:func:`~companion.config.loading.build`), so a key or value the companion does not know fails where the file
is written, not when a companion reads it.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from companion.config.loading import build
from companion.config.options import ConfigError, fmt_default
from companion.config.sections import SECTIONS

__all__ = ["dump_config"]


def dump_config(sections: Mapping[str, Mapping[str, Any]]) -> str:
    """The TOML text of a configuration given as ``{section: {key: value}}``, checked as :func:`load_config` checks
    a file.

    ``sections`` holds the keys to set (every other takes its default when the text is loaded) or a whole
    configuration (:meth:`CompanionConfig.to_dict`). Sections and keys are written in the order of the
    dataclasses; a ``None`` value is left out (TOML has no null: the key takes its default, which must then be
    ``None``). Paths are written as given: a relative ``scenario.path`` or ``mesh.key_file`` is read against the
    folder of the file the text goes to, a relative ``log.dir`` against the companion's working directory.

    Parameters
    ----------
    sections : mapping of str to mapping of str to Any
        Values of the TOML types: bool, int, float, str, Path, lists and tuples of them.

    Returns
    -------
    str
        One ``[section]`` table per non-empty section.

    Raises
    ------
    ConfigError
        With source ``"<dump>"``, for an unknown section or key or a wrongly typed, out-of-range or not-allowed
        value, as :func:`load_config` would raise it for the written file; and for ``None`` where the default is
        not.
    """
    raw: dict[str, dict[str, Any]] = {}
    for name, table in sections.items():
        cls = SECTIONS.get(name)
        raw[name] = {}
        for key, value in table.items():
            f = next((f for f in dataclasses.fields(cls) if f.name == key), None) if cls is not None else None
            if value is None and f is not None:
                if f.default is not None:
                    raise ConfigError("<dump>", f"{name}.{key}", None, f"TOML has no null, and the default is "
                                      f"{fmt_default(f)}")
                continue
            raw[name][key] = value
    build(raw, source="<dump>", base_dir=Path.cwd())  # every check of a loaded file
    blocks = []
    for name, cls in SECTIONS.items():
        lines = [f"{key} = {_toml_value(raw[name][key])}" for key in (f.name for f in dataclasses.fields(cls))
                 if key in raw.get(name, {})]
        if lines:
            blocks.append("\n".join([f"[{name}]", *lines]) + "\n")
    return "\n".join(blocks)


def _toml_value(v: Any) -> str:
    """One TOML value: a float in its shortest exact form, a string as a basic string."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(int(v))
    if isinstance(v, float):
        return repr(float(v))  # finite (checked): TOML reads back the same double
    if isinstance(v, str | Path):
        # a JSON string is a TOML basic string once DEL, which TOML forbids raw and JSON does not escape, is escaped
        return json.dumps(str(v), ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__} {v!r}")  # pragma: no cover (the checks come first)
