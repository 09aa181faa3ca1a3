"""The registered locomotion tasks: IDs, API conformance, seeding and disabled legs.

The assistive tasks have their own tests (tests/test_assistive.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gym_trairl
from gym_trairl.envs import TraIRLAntEnv, TraIRLHalfCheetahEnv
from gym_trairl.envs.disability import DISABLED_RGBA

ALL_IDS = tuple(i for i in gym_trairl.ENV_IDS if i.startswith(("TraIRLHalfCheetah", "TraIRLAnt")))


def test_fifty_ids_are_registered():
    ids = gym_trairl.ENV_IDS
    assert len(ids) == 50
    assert sum(i.startswith("TraIRLHalfCheetah-") for i in ids) == 3
    assert sum(i.startswith("TraIRLAnt-") for i in ids) == 15
    assert (
        sum(i.startswith(("TraIRLFeeding-", "TraIRLScratchItch-", "TraIRLDrinking-")) for i in ids)
        == 32  # twelve tasks, -v0 and -v1; the eight feeding and scratch-itch ones -v2
    )
    for env_id in ids:
        assert gym.spec(env_id).max_episode_steps == (1000 if env_id in ALL_IDS else 200)


def test_the_validation_tasks_are_weaker_and_stronger_cheetahs_outside_the_papers():
    from gym_trairl.envs import VALIDATION_ENV_IDS

    assert VALIDATION_ENV_IDS == (
        "TraIRLHalfCheetah-Weakened-v0",
        "TraIRLHalfCheetah-Strengthened-v0",
    )
    assert not set(VALIDATION_ENV_IDS) & set(gym_trairl.ENV_IDS)
    weak = gym.make("TraIRLHalfCheetah-Weakened-v0")
    full = gym.make("TraIRLHalfCheetah-NoDisability-v0")
    assert weak.spec.max_episode_steps == 1000
    np.testing.assert_allclose(
        weak.unwrapped.model.actuator_gear[:, 0], 0.75 * full.unwrapped.model.actuator_gear[:, 0]
    )
    check_env(weak.unwrapped, skip_render_check=True)
    strong = gym.make("TraIRLHalfCheetah-Strengthened-v0").unwrapped
    np.testing.assert_allclose(
        strong.model.actuator_gear[:, 0], 1.25 * full.unwrapped.model.actuator_gear[:, 0]
    )
    with pytest.raises(ValueError, match="gear_scale must be positive, got 0"):
        TraIRLHalfCheetahEnv(gear_scale=0)


def test_namespaced_make_works_in_a_fresh_interpreter():
    code = (
        "import gymnasium as gym; "
        "e = gym.make('gym_trairl:TraIRLAnt-Legs12Disabled-v0'); "
        "print(e.unwrapped.disabled_legs)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(1, 2)"


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_passes_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_spaces_match_the_paper(env_id):
    env = gym.make(env_id)
    obs_dim, act_dim = (17, 6) if "HalfCheetah" in env_id else (27, 8)
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space.shape == (act_dim,)
    env.close()


def _rollout(env_id: str, seed: int, steps: int = 30) -> np.ndarray:
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        trace.append(np.append(obs, reward))
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return np.concatenate(trace)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_rollouts_are_reproducible(env_id):
    np.testing.assert_array_equal(_rollout(env_id, 3), _rollout(env_id, 3))
    assert not np.array_equal(_rollout(env_id, 3), _rollout(env_id, 4))


def _next_obs(env_id: str, action: np.ndarray, **kwargs) -> np.ndarray:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    obs = env.step(action)[0]
    env.close()
    return obs


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_disabled_joints_ignore_their_actions(env_id):
    env = gym.make(env_id)
    disabled = list(env.unwrapped.disabled_actuators)
    enabled = [i for i in range(env.action_space.shape[0]) if i not in disabled]
    env.close()
    base = np.full(env.action_space.shape, 0.3, dtype=np.float32)
    obs = _next_obs(env_id, base)
    if disabled:
        changed = base.copy()
        changed[disabled] = -0.9
        np.testing.assert_array_equal(_next_obs(env_id, changed), obs)
    if enabled:
        changed = base.copy()
        changed[enabled[0]] = -0.9
        assert not np.array_equal(_next_obs(env_id, changed), obs)


def test_control_cost_charges_the_disabled_actuators_too():
    env = gym.make("TraIRLHalfCheetah-RearDisabled-v0")
    env.reset(seed=0)
    action = np.zeros(6, dtype=np.float32)
    action[0] = 1.0  # bthigh: disabled
    _, _, _, _, info = env.step(action)
    assert info["reward_ctrl"] == pytest.approx(-0.1)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_disabled_legs_are_red_in_the_model(env_id):
    env = gym.make(env_id).unwrapped
    model = env.model
    red = set(env.disabled_geoms)
    for geom in range(model.ngeom):
        is_red = np.allclose(model.geom_rgba[geom], DISABLED_RGBA)
        assert is_red == (geom in red), mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    # Three geoms per HalfCheetah leg, three per Ant leg.
    assert len(red) == 3 * len(env.disabled_legs)
    env.close()


def test_ant_legs_are_the_documented_joints():
    env = TraIRLAntEnv(disabled_legs=(0, 1, 2, 3))
    names = [
        mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in env.disabled_joints
    ]
    assert names == ["hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]


def test_custom_disabilities_need_no_new_id():
    env = gym.make("TraIRLAnt-NoDisability-v0", disabled_legs=(0, 2))
    assert env.unwrapped.disabled_legs == (0, 2)
    assert env.unwrapped.disabled_actuators == (0, 1, 4, 5)
    cheetah = TraIRLHalfCheetahEnv(disabled_legs=("rear", "front"))
    assert cheetah.disabled_actuators == (0, 1, 2, 3, 4, 5)


def test_base_env_keywords_pass_through():
    env = gym.make("TraIRLHalfCheetah-FrontDisabled-v0", ctrl_cost_weight=0.0)
    env.reset(seed=0)
    assert env.step(np.ones(6, dtype=np.float32))[4]["reward_ctrl"] == 0.0
    ant = gym.make("TraIRLAnt-Legs12Disabled-v0", include_cfrc_ext_in_observation=True)
    assert ant.observation_space.shape == (105,)


@pytest.mark.parametrize(
    ("cls", "bad"),
    [(TraIRLAntEnv, (4,)), (TraIRLAntEnv, ("front",)), (TraIRLHalfCheetahEnv, ("left",))],
)
def test_unknown_legs_are_rejected(cls, bad):
    with pytest.raises(ValueError, match="disabled_legs"):
        cls(disabled_legs=bad)


def _offscreen_rendering_available() -> str | None:
    if os.environ.get("MUJOCO_GL") != "egl":
        return "offscreen rendering needs MUJOCO_GL=egl on this machine"
    try:
        env = gym.make("TraIRLHalfCheetah-NoDisability-v0", render_mode="rgb_array")
        env.reset(seed=0)
        env.render()
        env.close()
    except Exception as exc:  # any GL failure means no offscreen context here
        return f"offscreen rendering failed: {exc}"
    return None


@pytest.mark.parametrize(
    "env_id", ["TraIRLHalfCheetah-RearDisabled-v0", "TraIRLAnt-Legs12Disabled-v0"]
)
def test_rendered_frame_shows_red_disabled_legs(env_id):
    reason = _offscreen_rendering_available()
    if reason:
        pytest.skip(reason)

    def red_pixels(env_id: str) -> int:
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render().astype(int)
        env.close()
        return int(((frame[..., 0] - np.maximum(frame[..., 1], frame[..., 2])) > 80).sum())

    healthy = env_id.split("-")[0] + "-NoDisability-v0"
    assert red_pixels(env_id) > 200
    assert red_pixels(healthy) < 20


def test_making_a_task_writes_no_mujoco_log(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    gym.make("TraIRLHalfCheetah-RearDisabled-v0").close()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_ant_episode_ends_are_told_apart():
    """trairl analyze episode-ends: a jump above the healthy range is not a fall."""
    from gym_trairl.analysis.probes import episode_end

    env = gym.make("TraIRLAnt-Legs03Disabled-v0")
    env.reset(seed=0)
    base = env.unwrapped
    qvel = base.data.qvel.copy()
    ends = {}
    for z in (1.05, 0.1, 0.6):
        qpos = base.data.qpos.copy()
        qpos[2] = z
        base.set_state(qpos, qvel)
        ends[z] = episode_end(env, terminated=not base.is_healthy)
    assert ends == {1.05: "above ceiling", 0.1: "below floor", 0.6: "truncated"}
    env.close()


def test_the_ant_reward_probe_measures_where_a_reward_rises_from_standing(tmp_path):
    """trairl analyze ant-reward on a random 27-dim reward and a task without an expert."""
    import json

    from gym_trairl.cli import main
    from tests.conftest import make_reward_model

    path = tmp_path / "ant.safetensors"
    make_reward_model(obs_size=27, latent=16)[0].save(path)
    task = "TraIRLAnt-Leg0Disabled-v0"
    args = ["analyze", "ant-reward", str(path), "--task", task, "--out-dir", str(tmp_path)]
    assert main([*args, "--name", "probe"]) == 0
    entry = json.loads((tmp_path / "probe.json").read_text())["rewards"][str(path)][task]
    assert "expert" not in entry and "velocity_slope" not in entry  # no shipped expert
    g = entry["standing_gradient"]
    assert g["std_from"] == "random" and len(g["per_std"]) == 27
    assert abs(g["steepest_per_std"]) == max(abs(v) for v in g["per_std"].values())
    assert g["steepest"] in g["per_std"]
    assert "at standing" in (tmp_path / "probe.md").read_text()
    assert main(["analyze", "ant-reward", str(path), "--task", "TraIRLHopper-v0"]) == 2


def test_episode_ends_counts_how_the_shipped_experts_episodes_end(tmp_path):
    import json

    from gym_trairl.cli import main

    task = "TraIRLAnt-Legs13Disabled-v0"
    args = ["analyze", "episode-ends", task, "--episodes", "1", "--out-dir", str(tmp_path)]
    assert main([*args, "--name", "ends"]) == 0
    data = json.loads((tmp_path / "ends.json").read_text())
    (row,) = data["per_episode"]
    assert sum(data["ends"].values()) == 1 and row["end"] in data["ends"]
    assert row["end"] == "truncated" or row["length"] < 1000
