"""Agents' parameters are checked against declared models before anything is spawned."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from isac_arch.config import DEFAULT_CONFIG, ConfigError, load_config
from isac_arch.supervisor import Group
from isac_arch.testing import write_config

HERE = Path(__file__).parent


def _refused(env: dict[str, str]) -> str:
    with pytest.raises(ConfigError) as ei:
        load_config(DEFAULT_CONFIG, environ=env)
    msg = str(ei.value)
    assert "\n" not in msg
    return msg


def test_the_default_parameters_pass():
    load_config(DEFAULT_CONFIG, environ={})


@pytest.mark.parametrize("key, value, what", [
    ("FORCE_LIMIT_N", "1e9", "force_limit_n: Input should be less than or equal to 200 (got 1000000000.0)"),
    ("WRENCH_LIMIT_N", "-5", "wrench_limit_n: Input should be greater than 0 (got -5)"),
    ("FORCE_LIMIT_N", "inf", "force_limit_n: Input should be a finite number"),
    ("JOINT_MARGIN_RAD", "nan", "joint_margin_rad: Input should be a finite number"),
    ("JOINT_MARGIN_RAD", "3.0", "joint_margin_rad: Input should be less than or equal to 0.5"),
    ("FORCE_LIMIT_N", "true", "force_limit_n: Input should be a valid number"),
    ("FORCE_LIMIT_N", '"15"', "force_limit_n: Input should be a valid number"),
])
def test_safety_limits_outside_a_physical_range_are_refused(key, value, what):
    for agent in ("ACTUATOR", "REHEARSAL"):
        msg = _refused({f"ISAC__AGENTS__{agent}__PARAMS__SAFETY__{key}": value})
        assert f"agents.{agent.lower()}.params.safety." in msg and what in msg


def test_an_unknown_parameter_is_refused_naming_the_known_ones():
    msg = _refused({"ISAC__AGENTS__ACTUATOR__PARAMS__PACINGG": "fast"})
    assert "agents.actuator.params.pacingg: unknown parameter 'pacingg'" in msg and "pacing, rest_after_s, rest_publish_hz, safety" in msg
    msg = _refused({"ISAC__AGENTS__ACTUATOR__PARAMS__SAFETY__FORCE_LIMIT": "10"})
    assert "unknown parameter 'force_limit'; safety knows force_limit_n, joint_margin_rad, wrench_limit_n" in msg
    assert "goal knows confirm_below, confirm_timeout_s" in _refused({"ISAC__AGENTS__GOAL__PARAMS__X": "1"})


def _skill_config(tmp_path: Path, params: dict) -> Path:
    sys.path.insert(0, str(HERE))
    return write_config(tmp_path / "c.toml", data_dir=tmp_path, agents=["ltm"],
                        overrides={"agents.gain": {"module": "params_agent:GainAgent", "params": params}})


def test_an_agent_of_a_skill_declares_its_own_model(tmp_path):
    Group(load_config(_skill_config(tmp_path, {"gain": 2.0}), environ={}))  # takes it
    for params, what in (({"gainn": 2.0}, "agents.gain.params.gainn: unknown parameter 'gainn'; gain knows gain"),
                         ({"gain": 11.0}, "agents.gain.params.gain: Input should be less than or equal to 10")):
        with pytest.raises(ConfigError, match=what):
            Group(load_config(_skill_config(tmp_path, params), environ={}))


def _isac_up(cfg: Path, *extra: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "400", "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
           **(env or {})}
    # --detach: were the refusal missed, the command would return once the group is up, not hang the test
    return subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "up", "--detach", "--config", str(cfg), *extra],
                          capture_output=True, text=True, env=env, timeout=300, cwd=cfg.parent)


def test_isac_up_refuses_bad_parameters_in_one_line_and_starts_nothing(tmp_path):
    cfg = write_config(tmp_path / "ok.toml", data_dir=tmp_path, agents=["ltm"])
    r = _isac_up(cfg, env={"ISAC__AGENTS__LTM__PARAMS__SYNCHRONOUSS": "FULL"})
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        # the bad value came from the environment, and the line says so (issue 15), not the file
        "error: environment ISAC__AGENTS__LTM__PARAMS__SYNCHRONOUSS: agents.ltm.params.synchronouss: unknown "
        "parameter 'synchronouss'; ltm knows full_check_max_mb, synchronous, timeout_s"]
    # the skill's agent is imported and checked before a detached group is started
    r = _isac_up(_skill_config(tmp_path, {"gain": -1.0}))
    assert r.returncode == 2 and "agents.gain.params.gain: Input should be greater than 0" in r.stderr
    assert not (tmp_path / "group-isac.json").exists() and not (tmp_path / "logs").exists()
