from pathlib import Path

import pytest

from isac_arch.config import DEFAULT_CONFIG, ConfigError, load_config


def test_default_config_loads_with_every_architecture_agent():
    cfg = load_config(DEFAULT_CONFIG, environ={})
    assert cfg.zenoh.listen == ["tcp/127.0.0.1:7447"] and cfg.zenoh.multicast_scouting is False
    for a in ("ltm", "stm", "wms", "actuator", "encoder", "goal", "executive", "rehearsal"):
        assert a in cfg.agents
    assert Path(cfg.paths.ltm).name == "ltm.sqlite"


def test_bad_key_is_refused_with_the_key_what_was_expected_and_what_came(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(DEFAULT_CONFIG.read_text().replace('restart = "on-failure"\nmax_restarts = 10',
                                                    'restart = "sometimes"\nmax_restarts = 10', 1))
    with pytest.raises(ConfigError) as ei:
        load_config(p, environ={})
    msg = str(ei.value)
    assert "agents.ltm.restart" in msg and "'never', 'on-failure' or 'always'" in msg and "'sometimes'" in msg


def test_unknown_key_refused(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(DEFAULT_CONFIG.read_text() + "\n[zenoh.extra_thing]\nx = 1\n")
    with pytest.raises(ConfigError, match="zenoh.extra_thing"):
        load_config(p, environ={})


def test_environment_overrides():
    cfg = load_config(DEFAULT_CONFIG, environ={"ISAC__ROBOT": "isac2",
                                               "ISAC__ZENOH__LISTEN": '["tcp/127.0.0.1:7500"]',
                                               "ISAC__AGENTS__STM__RATE_HZ": "5"})
    assert cfg.robot == "isac2" and cfg.zenoh.listen == ["tcp/127.0.0.1:7500"]
    assert cfg.agents["stm"].rate_hz == 5.0


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "nope.toml", environ={})
    (tmp_path / "x.toml").write_text("robot = ")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(tmp_path / "x.toml", environ={})
