"""Configuration: defaults, TOML overrides, one-line errors that name the key."""

from __future__ import annotations

import math

import pytest

from adsmon.config import load_config
from adsmon.core.config import ConfigError, EngineConfig, config_from_mapping


def test_defaults_are_the_papers_case():
    cfg = EngineConfig()
    assert cfg.tas.sigma == 0.1 and cfg.alpha.sigma == pytest.approx(math.radians(0.1))
    assert cfg.accel_sigma_m_s2 == 0.01 and cfg.gyro_sigma_rad_s == pytest.approx(math.radians(0.01))


def test_toml_overrides(tmp_path):
    path = tmp_path / "tuning.toml"
    path.write_text("accel_sigma_m_s2 = 0.05\n[alpha]\nwindow = 20\nthreshold_multiple = 5.0\n")
    cfg = load_config(path)
    assert cfg.accel_sigma_m_s2 == 0.05
    assert cfg.alpha.window == 20 and cfg.alpha.threshold_multiple == 5.0
    assert cfg.beta.window == 50  # untouched


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("acel_sigma_m_s2 = 1\n", "unknown configuration key 'acel_sigma_m_s2'"),
        ("[alpha]\nwindw = 3\n", "unknown configuration key 'alpha.windw'"),
        ("[beta]\nwindow = 1\n", "invalid value for 'beta.window'"),
        ("gap_s = -1\n", "invalid value for 'gap_s'"),
        ("tas = 3\n", "invalid value for 'tas'"),
        ("[tas\n", "not valid TOML"),
    ],
)
def test_bad_keys_are_one_line_errors_naming_the_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert message in str(info.value)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(tmp_path / "nope.toml")


def test_config_is_frozen():
    cfg = config_from_mapping({})
    with pytest.raises(AttributeError):
        cfg.gap_s = 1.0  # type: ignore[misc]
