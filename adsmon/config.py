"""Read an engine configuration (TOML) from a file; the mapping rules are in adsmon.core.config."""

from __future__ import annotations

import sys
from pathlib import Path

from .core.config import ConfigError, EngineConfig, config_from_mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def load_config(path: str | Path | None) -> EngineConfig:
    """The defaults, overridden by the TOML file at ``path`` (if given).

    Raises
    ------
    ConfigError
        One line naming the file and the bad key or syntax.
    """
    if path is None:
        return EngineConfig()
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    try:
        return config_from_mapping(table)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
