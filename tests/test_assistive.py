"""The assistive robot-arm tasks: API, seeding, locked joints, scene, rewards, solvability."""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gym_trairl
from gym_trairl.envs import ignore_variant_version_hint
from gym_trairl.envs.assistive import OBS_SIZE, TraIRLAssistiveEnv, scripted_reach_action
from tests.conftest import load_script
from tests.test_envs import _offscreen_rendering_available

IDS = tuple(
    i
    for i in gym_trairl.ENV_IDS
    if i.startswith(("TraIRLFeeding-", "TraIRLScratchItch-", "TraIRLDrinking-"))
)


def test_twelve_tasks_with_the_issue_names_in_two_versions():
    expected = {
        f"TraIRL{task}-{patient}{disabled}-{version}"
        for task, joint in (("Feeding", "Wrist"), ("ScratchItch", "Wrist"), ("Drinking", "Elbow"))
        for patient in ("Static", "Tremor")
        for disabled in ("", f"{joint}Disabled")
        for version in ("v0", "v1", "v2")
        if version != "v2" or task != "Drinking"
    }
    assert set(IDS) == expected


def test_v1_and_v2_place_the_robot_anew_in_every_episode_and_v0_keeps_it():
    from gym_trairl.envs.assistive import PLACEMENT_NOISE_V1, PLACEMENT_NOISE_V2

    widths = {"v1": PLACEMENT_NOISE_V1, "v2": PLACEMENT_NOISE_V2}
    assert np.all(
        np.array(PLACEMENT_NOISE_V2["feeding"]) >= 2 * np.array(PLACEMENT_NOISE_V1["feeding"])
    )
    for version, spread in (("v0", False), ("v1", True), ("v2", True)):
        env = gym.make(f"TraIRLScratchItch-Static-{version}").unwrapped
        bases, targets = [], []
        for seed in range(8):
            obs, _ = env.reset(seed=seed)
            bases.append(env.model.body_pos[env._base].copy())
            # Where the itch lies in the robot's frame: tool tip (rel. base) + tip-to-itch.
            targets.append(obs[14:17] + obs[21:24])
        bases, targets = np.array(bases), np.array(targets)
        offsets = bases - bases.mean(axis=0) if spread else bases - bases[0]
        if spread:
            noise = np.array(widths[version]["scratch_itch"])
            assert np.all(np.abs(bases - np.array([0.0, 0.0, 0.5])) <= noise + 1e-12)
            assert np.all(targets.std(axis=0)[:2] > 0.03)  # beyond v0's +-3 cm target noise
            assert np.ptp(bases, axis=0)[0] > noise[0]  # the draws use the range's width
            # The pedestal moves with the base.
            pedestal = env.model.geom_pos[env._pedestal] - env.model.body_pos[env._base]
            np.testing.assert_allclose(pedestal, [0.0, 0.0, -0.25])
        else:
            np.testing.assert_array_equal(offsets, 0.0)
            assert np.all(targets.std(axis=0) < 0.03)
        env.close()
    # v0 with placement_noise=0 draws exactly what it drew before the option existed: the
    # same seed gives the same episode with or without the argument.
    a = TraIRLAssistiveEnv("feeding", tremor=True)
    b = TraIRLAssistiveEnv("feeding", tremor=True, placement_noise=0.0)
    np.testing.assert_array_equal(a.reset(seed=5)[0], b.reset(seed=5)[0])


@pytest.mark.parametrize(
    "env_id",
    [
        "TraIRLFeeding-Static-v1",
        "TraIRLScratchItch-Static-v1",
        "TraIRLDrinking-Static-v1",
        "TraIRLFeeding-Tremor-v2",
        "TraIRLScratchItch-Static-v2",
    ],
)
def test_the_scripted_reach_gets_to_the_goal_wherever_v1_and_v2_place_the_robot(env_id):
    env = gym.make(env_id)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        closest = np.inf
        for _ in range(200):
            obs, _, _, _, info = env.step(scripted_reach_action(env.unwrapped, obs))
            closest = min(closest, info["distance"])
        assert closest < 0.03
    env.close()


def test_the_variants_make_without_gymnasiums_out_of_date_hint():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym.make("TraIRLFeeding-Static-v0").close()  # without the filter: the hint
        ignore_variant_version_hint()
        gym.make("TraIRLFeeding-Static-v0").close()
        gym.make("CartPole-v0").close()  # another package's ID keeps it
    hints = [str(w.message) for w in caught if "out of date" in str(w.message)]
    assert len(hints) == 2
    assert "TraIRLFeeding-Static-v0" in hints[0] and "CartPole-v0" in hints[1]


@pytest.mark.parametrize("env_id", IDS)
def test_env_passes_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (OBS_SIZE,) and env.action_space.shape == (7,)
    env.close()


def _rollout(env_id: str, seed: int, steps: int = 20) -> np.ndarray:
    env = gym.make(env_id)
    env.action_space.seed(seed)
    trace = [env.reset(seed=seed)[0]]
    for _ in range(steps):
        obs, reward, *_ = env.step(env.action_space.sample())
        trace.append(np.append(obs, reward))
    env.close()
    return np.concatenate(trace)


@pytest.mark.parametrize(
    "env_id", ["TraIRLFeeding-Tremor-v0", "TraIRLScratchItch-Static-v0", "TraIRLDrinking-Tremor-v0"]
)
def test_seeded_rollouts_are_reproducible(env_id):
    np.testing.assert_array_equal(_rollout(env_id, 3), _rollout(env_id, 3))
    assert not np.array_equal(_rollout(env_id, 3), _rollout(env_id, 4))


@pytest.mark.parametrize(
    "env_id, joint",
    [
        ("TraIRLFeeding-StaticWristDisabled-v0", 5),
        ("TraIRLScratchItch-TremorWristDisabled-v0", 5),
        ("TraIRLDrinking-StaticElbowDisabled-v0", 3),
    ],
)
def test_a_disabled_joint_stays_locked_at_its_start(env_id, joint):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=1)
    start = obs[joint]
    rng = np.random.default_rng(0)
    moved = 0.0
    for _ in range(60):
        obs, *_ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
        assert abs(obs[joint] - start) < 0.01
        moved = max(moved, abs(obs[0] - env.unwrapped.init_qpos[0]))
    assert moved > 0.05  # the other joints do move
    env.close()


def test_an_enabled_joint_follows_its_action_and_a_zero_action_holds_still():
    def joint1_after(action: np.ndarray) -> tuple[float, float]:
        env = TraIRLAssistiveEnv("feeding")
        start = env.reset(seed=0)[0][0]
        for _ in range(10):
            obs, *_ = env.step(action)
        env.close()
        return start, obs[0]

    turn = np.zeros(7, dtype=np.float32)
    turn[0] = 1.0
    start, turned = joint1_after(turn)
    assert turned - start > 0.05
    start, held = joint1_after(np.zeros(7, dtype=np.float32))
    assert abs(held - start) < 0.005  # gravity-compensated servos: no sag, no drift


@pytest.mark.parametrize("task", ["feeding", "scratch_itch", "drinking"])
def test_the_scene_holds_the_person_and_the_task_tool(task):
    env = TraIRLAssistiveEnv(task)
    m = env.model
    geoms = {m.geom(i).name for i in range(m.ngeom)}
    assert {"head", "torso", "forearm", "upper_arm", "tool_handle", "tool_head"} <= geoms
    tool_type = {"feeding": "ellipsoid", "scratch_itch": "sphere", "drinking": "cylinder"}[task]
    assert m.geom_type[m.geom("tool_head").id] == getattr(
        mujoco.mjtGeom, f"mjGEOM_{tool_type.upper()}"
    )
    assert m.body("tool").parentid[0] == m.body("panda0_link7").id  # in the robot's hand
    for site in ("mouth", "itch", "tool_tip"):
        assert m.site(site).id >= 0
    env.close()


def test_the_observation_is_the_documented_layout():
    env = TraIRLAssistiveEnv("scratch_itch")
    obs, _ = env.reset(seed=2)
    d = env.data
    tip = d.site_xpos[env.model.site("tool_tip").id]
    np.testing.assert_allclose(obs[14:17], tip - d.body("robot_base").xpos)
    np.testing.assert_allclose(obs[21:24], d.site_xpos[env.model.site("itch").id] - tip)
    assert np.linalg.norm(obs[17:21]) == pytest.approx(1.0)
    assert obs[24] == 0.0  # the tool touches nothing at the start


def test_tremor_moves_the_target_and_static_does_not():
    def target_path(tremor: bool) -> np.ndarray:
        env = TraIRLAssistiveEnv("feeding", tremor=tremor)
        env.reset(seed=0)
        mouth = env.model.site("mouth").id
        path = []
        for _ in range(25):
            env.step(np.zeros(7, dtype=np.float32))
            path.append(env.data.site_xpos[mouth].copy())
        return np.array(path)

    assert np.ptp(target_path(False), axis=0).max() < 1e-9
    assert np.ptp(target_path(True), axis=0).max() > 0.01


def test_tremor_noise_is_smooth_with_the_documented_spread():
    """The noise is an Ornstein-Uhlenbeck process (3 mm, 0.2 s), not a fresh draw per step."""
    from gym_trairl.envs.assistive import TREMOR_NOISE, TREMOR_NOISE_TIME

    env = TraIRLAssistiveEnv("scratch_itch", tremor=True)
    noise = []
    for seed in range(20):
        env.reset(seed=seed)
        for _ in range(100):
            env.step(np.zeros(7, dtype=np.float32))
            noise.append(env._noise.copy())
    env.close()
    noise = np.array(noise).reshape(20, 100, 3)
    assert abs(noise.std() / TREMOR_NOISE - 1.0) < 0.15
    steps = np.diff(noise, axis=1).std()  # white noise would step by sqrt(2) * 3 mm
    c = np.exp(-env.dt / TREMOR_NOISE_TIME)
    assert abs(steps / (TREMOR_NOISE * np.sqrt(2 * (1 - c))) - 1.0) < 0.15


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="task must be one of"):
        TraIRLAssistiveEnv("bathing")
    with pytest.raises(ValueError, match="distinct arm joint indices 0-6, got"):
        TraIRLAssistiveEnv("feeding", disabled_joints=(7,))
    for bad in (-0.1, (0.1, 0.1), "wide", float("nan")):
        with pytest.raises(ValueError, match="placement_noise must be a non-negative float"):
            TraIRLAssistiveEnv("feeding", placement_noise=bad)


@pytest.mark.parametrize(
    "env_id",
    [
        "TraIRLFeeding-Static-v0",
        "TraIRLFeeding-TremorWristDisabled-v0",
        "TraIRLDrinking-Tremor-v0",
        # With the elbow locked near its start pose the cup must still reach the mouth.
        "TraIRLDrinking-StaticElbowDisabled-v0",
        "TraIRLDrinking-TremorElbowDisabled-v0",
    ],
)
def test_the_goal_is_reachable_and_reported(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    reached, total, random_total = False, 0.0, 0.0
    for _ in range(200):
        obs, reward, _, truncated, info = env.step(scripted_reach_action(env.unwrapped, obs))
        reached |= info["goal_reached"]
        total += reward
        assert {"distance", "action_penalty", "bonus", "goal_reached"} <= set(info)
    assert truncated and reached
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(200):
        random_total += env.step(env.action_space.sample())[1]
    assert total > random_total + 50
    env.close()


@pytest.mark.parametrize("task", ["feeding", "scratch_itch", "drinking"])
def test_every_task_starts_with_the_tool_near_its_target(task):
    """Each task's home pose puts the tool tip 0.15-0.4 m from its target (scratch itch has
    its own: from the feeding home its tip started 0.56 m from the itch)."""
    for seed in range(5):
        env = TraIRLAssistiveEnv(task)
        obs, _ = env.reset(seed=seed)
        assert 0.15 < np.linalg.norm(obs[21:24]) < 0.4, (task, seed)
        env.close()


def test_scratching_rewards_a_comfortable_moving_contact_at_the_itch():
    env = TraIRLAssistiveEnv("scratch_itch")
    env.reset(seed=0)
    env._last_tip = env.data.site_xpos[env._tip] - [0.01, 0.0, 0.0]  # moving at 0.5 m/s
    itch = env.data.site_xpos[env._target_site]
    env.data.site_xpos[env._tip] = itch  # the reward reads positions only
    reward, info = env._reward(np.zeros(7), force=3.0)
    assert info["goal_reached"] and info["bonus"] == 0.5
    env._last_tip = itch.copy()
    _, info = env._reward(np.zeros(7), force=3.0)
    assert not info["goal_reached"]  # not moving along the skin
    _, info = env._reward(np.zeros(7), force=25.0)
    assert info["force_penalty"] == 0.5 and not info["goal_reached"]


def test_rendered_frame_shows_the_scene():
    reason = _offscreen_rendering_available()
    if reason:
        pytest.skip(reason)
    env = gym.make("TraIRLFeeding-Static-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (360, 480, 3) and frame.std() > 10


def test_evaluation_reports_the_share_of_episodes_that_reach_the_goal():
    from gym_trairl.evaluation import Evaluation, evaluate
    from gym_trairl.experts import meets_quality_bar

    env = gym.make("TraIRLFeeding-Static-v0")
    scripted = evaluate(env, lambda obs: scripted_reach_action(env.unwrapped, obs), episodes=2)
    random = evaluate(env, None, episodes=2)
    env.close()
    assert scripted.goal_share == 1.0 and random.goal_share == 0.0
    record = scripted.to_dict()
    assert Evaluation.from_dict(record).goal_share == 1.0
    assert meets_quality_bar(record, None) and not meets_quality_bar(random.to_dict(), None)
    assert evaluate("TraIRLHalfCheetah-NoDisability-v0", None, episodes=1).goal_share is None


def test_the_expert_presets_cover_the_assistive_domain():
    from gym_trairl.experts.presets import domain_of, get_preset

    assert domain_of("TraIRLScratchItch-Tremor-v0") == "Assistive"
    assert get_preset("cpu").total_timesteps["Assistive"] > 0
    with pytest.raises(ValueError, match="TraIRLDrinking-\\* env ID, got 'Hopper-v5'"):
        domain_of("Hopper-v5")


def test_the_locked_elbow_can_reach_the_mouth_from_the_drinking_start():
    """scripts/assistive_diagnostics.py: from the one start pose shared by every task the
    locked elbow keeps the cup out of reach; from the drinking start the other six joints
    reach the mouth."""
    module = load_script("assistive_diagnostics")
    rows = {(r["env_id"], r["start"]): r for r in module.reachability(seeds=2)}
    drinking = "TraIRLDrinking-StaticElbowDisabled-v0"
    assert rows[(drinking, "current")]["worst_m"] < 0.04
    assert rows[(drinking, "HOME_QPOS (one start pose for all tasks)")]["median_m"] > 0.06
    assert rows[("TraIRLScratchItch-StaticWristDisabled-v0", "current")]["worst_m"] < 0.01
    from gym_trairl.envs.assistive import TASK_HOME_QPOS

    assert "drinking" in TASK_HOME_QPOS  # drinking has a start pose of its own


@pytest.mark.parametrize(
    "env_id", ["TraIRLDrinking-StaticElbowDisabled-v0", "TraIRLDrinking-TremorElbowDisabled-v0"]
)
def test_the_scripted_controller_drinks_with_the_elbow_locked(env_id):
    """Solvable, not just reachable: the goal in most seeded episodes with the elbow locked."""
    from gym_trairl.evaluation import evaluate

    env = gym.make(env_id)
    result = evaluate(env, lambda obs: scripted_reach_action(env.unwrapped, obs), episodes=8)
    env.close()
    assert result.goal_share >= 0.75, result.goal_share


def test_the_assistive_reward_probe_compares_target_and_source_places(tmp_path):
    """trairl analyze assistive-reward: r of a reward with the true reward and the two
    distances, on the target expert's and random actions' states; a missing policy file
    is refused before any rollout."""
    import json

    from gym_trairl.cli import main
    from tests.conftest import make_reward_model

    size = gym.make("TraIRLScratchItch-Static-v0").observation_space.shape[0]
    path = tmp_path / "r.safetensors"
    make_reward_model(obs_size=size, latent=4)[0].save(path)
    args = ["analyze", "assistive-reward", str(path), "--out-dir", str(tmp_path)]
    assert main([*args, "--policy", f"x={tmp_path / 'none.safetensors'}"]) == 2
    assert main([*args, "--name", "probe"]) == 0
    data = json.loads((tmp_path / "probe.json").read_text())
    row = data["rewards"][str(path)]
    assert set(row) == {"expert", "random"} and len(data["source_tool_position"]) == 3
    assert all(-1 <= v["r_true"] <= 1 and v["mean_distance_to_target"] > 0 for v in row.values())
    assert row["expert"]["mean_distance_to_target"] < row["random"]["mean_distance_to_target"]
