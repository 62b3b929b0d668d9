"""The whole configuration, :class:`CompanionConfig`, and how it is built from TOML tables and checked.

:func:`load_config` reads a file; :meth:`CompanionConfig.with_overrides` and
:func:`~companion.config.dump.dump_config` give the same checks to keys set in code. Building converts every
value to its key's type, applies the key's rules (:func:`~companion.config.options.opt`), resolves the
paths relative to the config file's folder, fills the defaults that depend on other keys and checks the
rules that involve several keys. Every problem is a :class:`~companion.config.options.ConfigError` naming
the source, the dotted key and the value.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.config.options import ConfigError, hints, type_name
from companion.config.sections import (
    SECTIONS,
    AutopilotConfig,
    CameraConfig,
    ClockConfig,
    LocalisationConfig,
    LogConfig,
    MeshConfig,
    MissionConfig,
    PlannerConfig,
    ScenarioConfig,
    UavConfig,
)

__all__ = ["CompanionConfig", "build", "load_config"]


@dataclass(frozen=True)
class CompanionConfig:
    """The whole configuration: one attribute per TOML section.

    Attributes
    ----------
    source : str
        The file it was loaded from (``"<defaults>"`` when built in code).
    """

    uav: UavConfig = field(default_factory=UavConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    localisation: LocalisationConfig = field(default_factory=LocalisationConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    log: LogConfig = field(default_factory=LogConfig)
    source: str = "<defaults>"

    def __post_init__(self) -> None:
        # defaults that depend on other keys
        i = self.uav.index
        rp = dataclasses.replace
        if self.uav.sysid is None or self.uav.name is None:
            uav = rp(self.uav, sysid=i + 1 if self.uav.sysid is None else self.uav.sysid,
                     name=f"uav{i}" if self.uav.name is None else self.uav.name)
            object.__setattr__(self, "uav", uav)
        if self.scenario.start_index is None:
            object.__setattr__(self, "scenario", rp(self.scenario, start_index=i))
        if self.camera.port is None:
            object.__setattr__(self, "camera", rp(self.camera, port=5600 + i))
        if self.mesh.port is None:
            object.__setattr__(self, "mesh", rp(self.mesh, port=15000 + i))
        if self.planner.time_budget_s is None:
            object.__setattr__(self, "planner", rp(self.planner, time_budget_s=0.5 * self.mission.t_f_s))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict ``{section: {key: value}}`` (paths and tuples as str / list), for logging."""
        out: dict[str, dict[str, Any]] = {}
        for name in SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: _plain(getattr(sec, f.name)) for f in dataclasses.fields(sec)}
        return out

    def flat(self) -> dict[str, str]:
        """``{"section.key": str(value)}`` for every key (``None`` as ``""``), e.g. for MCAP metadata."""
        return {
            f"{s}.{k}": "" if v is None else (v if isinstance(v, str) else _json_str(v))
            for s, sec in self.to_dict().items()
            for k, v in sec.items()
        }

    def with_overrides(self, overrides: Mapping[str, Any] | None = None, /, **dotted: Any) -> CompanionConfig:
        """A copy with some keys replaced, validated as in a file.

        Keys are dotted (``{"mission.t_f_s": 0.5}``) or, as keyword arguments, use ``__`` for the dot
        (``mission__t_f_s=0.5``). Derived defaults (sysid, ports, start index, name) follow a changed
        ``uav.index`` unless they were set explicitly in the file or the overrides.

        Raises
        ------
        ConfigError
            As :func:`load_config`, with source ``"<overrides>"``.
        """
        items = dict(overrides or {})
        items.update({k.replace("__", "."): v for k, v in dotted.items()})
        raw = {s: dict(v) for s, v in self._raw.items()} if hasattr(self, "_raw") else {}
        for key, value in items.items():
            section, dot, name = key.partition(".")
            if not dot or not name:
                raise ConfigError("<overrides>", key, value, 'override keys read "section.key"')
            raw.setdefault(section, {})[name] = value
        base = Path(self._base_dir) if hasattr(self, "_base_dir") else Path.cwd()
        return build(raw, source="<overrides>", base_dir=base)


def _plain(v: Any) -> Any:
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _json_str(v: Any) -> str:
    return json.dumps(v)


def _convert_scalar(tp: Any, value: Any) -> tuple[bool, Any]:
    """Convert ``value`` to the scalar type ``tp``; (ok, converted)."""
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and _is_finite(value)
        return ok, float(value) if ok else value
    if tp is str:
        return isinstance(value, str), value
    if tp is Path:
        ok = isinstance(value, str | Path) and str(value) != ""
        return ok, Path(value) if ok else value
    raise TypeError(f"unsupported config type {tp!r}")  # pragma: no cover


def _is_finite(value: float) -> bool:
    """Whether a TOML number is a finite float (an integer of 309 digits or more is not: it overflows)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _convert(tp: Any, value: Any) -> tuple[bool, Any]:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        for arg in typing.get_args(tp):
            if arg is type(None):
                continue
            ok, v = _convert(arg, value)
            if ok:
                return True, v
        return False, value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False, value
        elem = typing.get_args(tp)[0]
        out = []
        for x in value:
            ok, v = _convert_scalar(elem, x)
            if not ok:
                return False, value
            out.append(v)
        return True, tuple(out)
    return _convert_scalar(tp, value)


def _range_problem(meta: Mapping[str, Any], v: Any) -> str | None:
    if meta["gt"] is not None and not v > meta["gt"]:
        return f"must be > {meta['gt']}"
    if meta["ge"] is not None and not v >= meta["ge"]:
        return f"must be >= {meta['ge']}"
    if meta["lt"] is not None and not v < meta["lt"]:
        return f"must be < {meta['lt']}"
    if meta["le"] is not None and not v <= meta["le"]:
        return f"must be <= {meta['le']}"
    return None


def _field_value(source: str, key: str, f: dataclasses.Field, tp: Any, value: Any, base_dir: Path) -> Any:
    meta = f.metadata
    ok, v = _convert(tp, value)
    if not ok:
        number = isinstance(value, int | float) and not isinstance(value, bool)
        finite = " a finite" if number and type_name(tp) == "float" else ""  # nan, inf, or a 309-digit integer
        raise ConfigError(source, key, value, f"must be{finite} {type_name(tp)}")
    if meta["choices"] is not None and v not in meta["choices"]:
        raise ConfigError(source, key, value, f"must be one of {list(meta['choices'])}")
    if isinstance(v, tuple):
        if meta["length"] is not None and len(v) != meta["length"]:
            raise ConfigError(source, key, value, f"must have exactly {meta['length']} elements")
        for i, x in enumerate(v):
            problem = (_range_problem(meta, x) if isinstance(x, int | float) else None) or (
                meta["check"](x) if meta["check"] else None
            )
            if problem:
                raise ConfigError(source, f"{key}[{i}]", x, problem)
    else:
        problem = _range_problem(meta, v) if isinstance(v, int | float) and not isinstance(v, bool) else None
        if problem is None and meta["check"] is not None:
            problem = meta["check"](v)
        if problem:
            raise ConfigError(source, key, value, problem)
    if meta["relative_to_config"] and isinstance(v, Path):
        try:
            home = v.expanduser()
        except RuntimeError:  # ~user of no such user, or ~ without a home folder
            raise ConfigError(source, key, value, f"{v.parts[0]}: no such user's home folder") from None
        v = home if home.is_absolute() else (base_dir / home).resolve()
    return v


def _build_section(source: str, name: str, cls: type, table: Any, base_dir: Path) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(source, name, table, "must be a table [" + name + "]")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    cls_hints = hints(cls)
    for key in table:
        if key not in fields:
            raise ConfigError(source, f"{name}.{key}", table[key], f"unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for key, value in table.items():
        kwargs[key] = _field_value(source, f"{name}.{key}", fields[key], cls_hints[key], value, base_dir)
    return cls(**kwargs)


def build(raw: dict[str, Any], source: str, base_dir: Path) -> CompanionConfig:
    """A checked configuration from raw ``{section: {key: value}}`` tables.

    Parameters
    ----------
    raw : dict of str to Any
        The tables as :func:`tomllib.load` returns them (missing sections and keys take their defaults).
    source : str
        Names the origin in error messages: the file, ``"<overrides>"`` or ``"<dump>"``.
    base_dir : Path
        Folder that relative ``scenario.path`` and ``mesh.key_file`` are resolved against.

    Returns
    -------
    CompanionConfig

    Raises
    ------
    ConfigError
        For an unknown section or key, or a wrongly typed, out-of-range or not-allowed value.
    """
    for name, table in raw.items():
        if name not in SECTIONS:
            raise ConfigError(source, name, table, f"unknown section (known: {', '.join(SECTIONS)})")
    secs = {name: _build_section(source, name, cls, raw.get(name, {}), base_dir) for name, cls in SECTIONS.items()}

    if "path" not in raw.get("scenario", {}):
        secs["scenario"] = dataclasses.replace(secs["scenario"], path=(base_dir / secs["scenario"].path).resolve())
    cfg = CompanionConfig(**secs, source=source)  # fills the derived defaults
    _cross_checks(source, {name: getattr(cfg, name) for name in SECTIONS})
    object.__setattr__(cfg, "_raw", {k: dict(v) for k, v in raw.items()})
    object.__setattr__(cfg, "_base_dir", str(base_dir))
    return cfg


def _cross_checks(source: str, s: dict[str, Any]) -> None:
    m, uav, mesh, sc, pl = s["mission"], s["uav"], s["mesh"], s["scenario"], s["planner"]
    if uav.sysid > 255:
        raise ConfigError(source, "uav.sysid", uav.sysid, "must be <= 255 (default uav.index + 1)")
    if m.t_f_s > m.t_max_s:
        raise ConfigError(source, "mission.t_f_s", m.t_f_s, f"must be <= mission.t_max_s = {m.t_max_s}")
    if not m.min_altitude_m < m.max_altitude_m:
        raise ConfigError(source, "mission.min_altitude_m", m.min_altitude_m,
                          f"must be < mission.max_altitude_m = {m.max_altitude_m}")
    if not m.min_altitude_m <= m.search_altitude_m <= m.max_altitude_m:
        raise ConfigError(source, "mission.search_altitude_m", m.search_altitude_m,
                          f"must be within [mission.min_altitude_m, mission.max_altitude_m] = "
                          f"[{m.min_altitude_m}, {m.max_altitude_m}]")
    if uav.index >= mesh.team_size:
        raise ConfigError(source, "uav.index", uav.index, f"must be < mesh.team_size = {mesh.team_size}")
    if sc.start_index >= mesh.team_size:
        raise ConfigError(source, "scenario.start_index", sc.start_index,
                          f"must be < mesh.team_size = {mesh.team_size}")
    if pl.time_budget_s >= m.t_f_s:
        raise ConfigError(source, "planner.time_budget_s", pl.time_budget_s, f"must be < mission.t_f_s = {m.t_f_s}")
    if mesh.enabled and mesh.key_file is None:
        raise ConfigError(source, "mesh.key_file", None, "required when mesh.enabled = true")


def load_config(path: str | Path) -> CompanionConfig:
    """Load and validate a companion configuration file.

    Parameters
    ----------
    path : str or Path
        TOML file; missing sections and keys take their defaults.

    Returns
    -------
    CompanionConfig

    Raises
    ------
    ConfigError
        For a missing or unparsable file, an unknown section or key, or a wrongly typed, out-of-range or
        not-allowed value; the message names the file, the dotted key and the value.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(path, "<file>", str(path), "no such file") from None
    except IsADirectoryError:
        raise ConfigError(path, "<file>", str(path), "a folder, not a configuration file") from None
    except OSError as e:
        raise ConfigError(path, "<file>", str(path), f"cannot read it: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(path, "<file>", str(path), f"not valid TOML: not UTF-8 ({e.reason} at byte {e.start})"
                          ) from None
    except ValueError as e:  # tomllib.TOMLDecodeError, and an integer beyond Python's digit limit
        raise ConfigError(path, "<file>", str(path), f"not valid TOML: {e}") from None
    return build(raw, source=str(path), base_dir=path.resolve().parent)
