"""The companion's one typed configuration, loaded from a TOML file.

Every parameter of the system lives here, with its unit in its name (``_s``, ``_m``, ``_deg``, ``_hz`` ...),
a default (the paper's value where the paper gives one, see ``docs``/DESIGN.md) and a range. A file
names only what it changes::

    [uav]
    index = 1

    [autopilot]
    url = "udpin://127.0.0.1:14541"

Sections are frozen dataclasses (:class:`UavConfig`, :class:`ScenarioConfig`, ...), gathered in a
:class:`CompanionConfig`. :func:`load_config` checks every key: an unknown section or key, a wrongly
typed, out-of-range or not-allowed value raises :class:`ConfigError`, whose message reads::

    deploy/config/sim-uav0.toml: mission.t_f_s = -1.0: must be > 0

Defaults that depend on other keys (``uav.sysid = uav.index + 1``, ``camera.port = 5600 + uav.index``,
``mesh.port = 15000 + uav.index``, ``scenario.start_index = uav.index``, ``planner.time_budget_s =
0.5 * mission.t_f_s``) are filled in when the configuration is built, so
a loaded configuration holds concrete values only, except ``mission.target_tag_ids`` (``None``: the
scenario's targets, see :func:`companion.assembly.target_tag_ids`), the optional start
overrides and ``log.result_file``. Relative paths of ``scenario.path`` and ``mesh.key_file`` are resolved against
the config file's folder; ``log.dir`` and ``log.result_file`` are taken as given (relative to the working
directory).

:func:`dump_config` writes a configuration (the keys to set, or a whole one) as TOML, checked as a loaded file is:
the harness writes its companions' files with it. :func:`config_reference_markdown` renders the reference of every
key (type, default, unit and range). This package parses and checks only: it does not import the world model. The
scenario, map and start pose it names are loaded by :mod:`companion.assembly`.

Modules: :mod:`~companion.config.options` (declaring a key: :func:`~companion.config.options.opt`, and
describing one), :mod:`~companion.config.sections` (the sections and their keys),
:mod:`~companion.config.loading` (:class:`CompanionConfig`, building and checking it, :func:`load_config`),
:mod:`~companion.config.dump` (:func:`dump_config`) and :mod:`~companion.config.reference`
(:func:`config_reference_markdown`).
"""

from companion.config import sections
from companion.config.dump import dump_config
from companion.config.loading import CompanionConfig, load_config
from companion.config.options import ConfigError
from companion.config.reference import config_reference_markdown
from companion.config.sections import *  # noqa: F403 (the sections' dataclasses: its __all__)

__all__ = [
    *sections.__all__,
    "CompanionConfig",
    "ConfigError",
    "config_reference_markdown",
    "dump_config",
    "load_config",
]
