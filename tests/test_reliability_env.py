"""Hardening of the simulator's entry points: scene YAML errors name the file, the env's
``config`` argument is checked, and a closed env says so (issue rows 7 and 14)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import envs  # noqa: F401  (registers TetheredStair-v0)
from envs.config import ConfigError, load_config


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"grid: {resolution: [1,\n", "not valid YAML: line"),
        (b"\xff\xfe\x00\x01binary", "not UTF-8"),
        (b"- 1\n- 2\n", "expected a mapping"),
    ],
)
def test_bad_scene_yaml_is_a_config_error_naming_the_file(tmp_path, content, needle):
    f = tmp_path / "scene.yaml"
    f.write_bytes(content)
    with pytest.raises(ConfigError, match=needle) as exc:
        load_config(f)
    assert str(f) in str(exc.value)


def test_missing_scene_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")


@pytest.mark.parametrize("config", [{"grid": {}}, 123, [1, 2]])
def test_env_config_must_be_a_stairconfig_or_a_path(config):
    with pytest.raises(ValueError, match="config must be a StairConfig"):
        gym.make("TetheredStair-v0", config=config)


def test_reset_and_step_after_close_raise_a_clear_error():
    env = gym.make("TetheredStair-v0").unwrapped
    env.reset(seed=0)
    env.close()
    env.close()  # twice is fine (gymnasium's contract)
    with pytest.raises(RuntimeError, match=r"reset\(\) called after close"):
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"step\(\) called after close"):
        env.step(0)
