"""AbstractRewardWrapper and its batched twins: what they score, under which APIs."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gym_trairl  # noqa: F401
from gym_trairl.rewards import RewardModel
from gym_trairl.wrappers import (
    AbstractRewardVecEnvWrapper,
    AbstractRewardWrapper,
    VectorAbstractRewardWrapper,
)

CHEETAH = "TraIRLHalfCheetah-NoDisability-v0"


def short_cheetah(steps: int = 5):
    return gym.make(CHEETAH, max_episode_steps=steps)


def test_step_returns_the_learned_reward_of_the_state_reached(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    env = AbstractRewardWrapper(gym.make(CHEETAH), cheetah_reward_file)
    raw = gym.make(CHEETAH)
    env.reset(seed=0)
    raw.reset(seed=0)
    action = np.full(6, 0.5, dtype=np.float32)
    obs, reward, terminated, truncated, info = env.step(action)
    raw_obs, raw_reward, *_ = raw.step(action)
    np.testing.assert_array_equal(obs, raw_obs)
    assert reward == pytest.approx(model(obs))
    assert info["env_reward"] == pytest.approx(raw_reward)


def test_scale_and_adding_the_env_reward(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    env = AbstractRewardWrapper(gym.make(CHEETAH), model, scale=3.0, add_env_reward=True)
    env.reset(seed=1)
    obs, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == pytest.approx(3.0 * model(obs) + info["env_reward"])


def test_wrapper_accepts_a_model_or_a_path(cheetah_reward_file):
    by_path = AbstractRewardWrapper(gym.make(CHEETAH), str(cheetah_reward_file))
    assert isinstance(by_path.reward_model, RewardModel)
    with pytest.raises(ValueError, match="RewardModel or a path"):
        AbstractRewardWrapper(gym.make(CHEETAH), 42)


def test_the_spec_records_the_wrapper_so_make_recreates_it(cheetah_reward_file):
    from gymnasium.utils.env_checker import check_env

    model = RewardModel.load(cheetah_reward_file)  # a model object (it deep-copies)
    env = AbstractRewardWrapper(short_cheetah(), model, scale=2.0)
    (record,) = env.spec.additional_wrappers
    assert record.name == "AbstractRewardWrapper"
    assert record.kwargs["scale"] == 2.0
    again = gym.make(env.spec)
    assert isinstance(again, AbstractRewardWrapper) and again.scale == 2.0
    env.reset(seed=4)
    again.reset(seed=4)
    action = np.full(6, 0.3, dtype=np.float32)
    assert env.step(action)[1] == again.step(action)[1]
    with pytest.warns(UserWarning):  # Gymnasium's advice to check the unwrapped env
        check_env(env, skip_render_check=True)


def test_an_env_that_does_not_match_the_reward_is_rejected_at_construction(cheetah_reward_file):
    with pytest.raises(ValueError, match=r"shape \(17,\).*observation space is Box.*\(27,\)"):
        AbstractRewardWrapper(gym.make("TraIRLAnt-Legs12Disabled-v0"), cheetah_reward_file)
    ant_vec = gym.make_vec("TraIRLAnt-Legs12Disabled-v0", num_envs=2)
    with pytest.raises(ValueError, match=r"shape \(17,\)"):
        VectorAbstractRewardWrapper(ant_vec, cheetah_reward_file)


def test_a_missing_reward_file_is_rejected_at_construction(tmp_path):
    with pytest.raises(FileNotFoundError):
        AbstractRewardWrapper(gym.make(CHEETAH), tmp_path / "missing.safetensors")


def test_a_non_finite_observation_raises_at_step(cheetah_reward_file):
    class Broken(gym.ObservationWrapper):
        def observation(self, observation):
            observation = observation.copy()
            observation[3] = np.nan
            return observation

    env = AbstractRewardWrapper(Broken(gym.make(CHEETAH)), cheetah_reward_file)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(env.action_space.sample())


def test_applying_a_reward_does_not_import_torch(cheetah_reward_file):
    code = f"""
import sys, gymnasium as gym, numpy as np
from gym_trairl.wrappers import AbstractRewardWrapper, VectorAbstractRewardWrapper
env = AbstractRewardWrapper(gym.make("{CHEETAH}"), r"{cheetah_reward_file}")
env.reset(seed=0); env.step(np.zeros(6, dtype=np.float32))
vec = VectorAbstractRewardWrapper(gym.make_vec("{CHEETAH}", num_envs=2), r"{cheetah_reward_file}")
vec.reset(seed=0); vec.step(np.zeros((2, 6), dtype=np.float32))
assert "torch" not in sys.modules, "torch was imported"
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_hand_written_loop_over_an_episode(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    env = AbstractRewardWrapper(short_cheetah(20), model)
    obs, _ = env.reset(seed=0)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert reward == pytest.approx(model(obs))
        total += reward
        steps += 1
        done = terminated or truncated
    assert steps == 20 and np.isfinite(total)


# -- gymnasium.vector -------------------------------------------------------------------------


def _vec(mode: AutoresetMode, reward_file, steps=3):
    vec = gym.vector.SyncVectorEnv(
        [lambda: short_cheetah(steps), lambda: short_cheetah(steps + 1)], autoreset_mode=mode
    )
    return VectorAbstractRewardWrapper(vec, reward_file)


class _IntFlags(gym.vector.VectorWrapper):
    """Terminations and truncations as int8: the wrapper's numpy bookkeeping handles them."""

    def step(self, actions):
        obs, rewards, terms, truncs, info = self.env.step(actions)
        return obs, rewards, terms.astype(np.int8), truncs.astype(np.int8), info


@pytest.mark.parametrize("variant", ["c", "numpy", "int-flags"])
def test_vector_next_step_mode_does_not_score_the_reset_step(
    cheetah_reward_file, monkeypatch, variant
):
    if variant == "numpy":
        monkeypatch.setenv("GYM_TRAIRL_REWARD_BACKEND", "numpy")
    model = RewardModel.load(cheetah_reward_file)
    if variant == "c" and model.backend != "c":
        pytest.skip("the compiled reward kernel is not built")
    vec = gym.vector.SyncVectorEnv(
        [lambda: short_cheetah(3), lambda: short_cheetah(4)],
        autoreset_mode=AutoresetMode.NEXT_STEP,
    )
    if variant == "int-flags":
        vec = _IntFlags(vec)
    env = VectorAbstractRewardWrapper(vec, model)
    env.reset(seed=0)
    actions = np.zeros((2, 6), dtype=np.float32)
    for t in range(1, 7):
        obs, rewards, terms, truncs, info = env.step(actions)
        # Sub-env 0 ends at t = 3 and is reset at t = 4; sub-env 1 ends at t = 4, reset at 5.
        if t == 4:
            assert rewards[0] == 0.0 and info["env_reward"][0] == 0.0
            assert rewards[1] == pytest.approx(model(obs[1]))
            assert truncs[1]
        elif t == 5:
            assert rewards[1] == 0.0
            assert rewards[0] == pytest.approx(model(obs[0]))
        else:
            np.testing.assert_allclose(rewards, model(obs))
        assert info["_env_reward"].all()


def test_vector_same_step_mode_scores_the_final_observation(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    env = _vec(AutoresetMode.SAME_STEP, cheetah_reward_file, steps=3)
    env.reset(seed=0)
    actions = np.zeros((2, 6), dtype=np.float32)
    for _ in range(2):
        env.step(actions)
    obs, rewards, terms, truncs, info = env.step(actions)
    assert truncs[0] and not truncs[1]
    final = info["final_obs"][0]
    assert not np.allclose(final, obs[0])  # obs[0] is already the reset observation
    assert rewards[0] == pytest.approx(model(final))
    assert rewards[1] == pytest.approx(model(obs[1]))


def test_vector_disabled_mode_scores_every_step(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    env = _vec(AutoresetMode.DISABLED, cheetah_reward_file, steps=3)
    env.reset(seed=0)
    actions = np.zeros((2, 6), dtype=np.float32)
    for _ in range(3):
        obs, rewards, terms, truncs, _ = env.step(actions)
        np.testing.assert_allclose(rewards, model(obs))
    assert truncs[0]
    obs, _ = env.reset(options={"reset_mask": np.array([True, False])})
    obs, rewards, *_ = env.step(actions)
    np.testing.assert_allclose(rewards, model(obs))


def test_single_env_wrapper_inside_a_gymnasium_vector_env(cheetah_reward_file):
    vec = gym.make_vec(
        CHEETAH,
        num_envs=2,
        vectorization_mode="sync",
        wrappers=[lambda e: AbstractRewardWrapper(e, cheetah_reward_file)],
    )
    model = RewardModel.load(cheetah_reward_file)
    vec.reset(seed=0)
    obs, rewards, *_ = vec.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_allclose(rewards, model(obs))


# -- Stable-Baselines3 ------------------------------------------------------------------------


@pytest.mark.parametrize("vec_cls", ["dummy", "subproc"])
def test_single_env_wrapper_under_sb3_vec_envs(cheetah_reward_file, vec_cls):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    model = RewardModel.load(cheetah_reward_file)
    # Subprocesses get the model object itself (pickled with the env factory), DummyVecEnv
    # the path.
    reward = str(cheetah_reward_file) if vec_cls == "dummy" else model
    venv = make_vec_env(
        CHEETAH,
        n_envs=2,
        seed=0,
        wrapper_class=AbstractRewardWrapper,
        wrapper_kwargs={"reward": reward},
        vec_env_cls=DummyVecEnv if vec_cls == "dummy" else SubprocVecEnv,
    )
    obs = venv.reset()
    obs, rewards, dones, infos = venv.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_allclose(rewards, model(obs), atol=1e-5)
    assert "env_reward" in infos[0]
    venv.close()


def test_sb3_vec_env_wrapper_scores_the_terminal_observation(cheetah_reward_file):
    from stable_baselines3.common.vec_env import DummyVecEnv

    model = RewardModel.load(cheetah_reward_file)
    venv = AbstractRewardVecEnvWrapper(
        DummyVecEnv([lambda: short_cheetah(3), lambda: short_cheetah(4)]), cheetah_reward_file
    )
    venv.seed(0)
    venv.reset()
    actions = np.zeros((2, 6), dtype=np.float32)
    for _ in range(2):
        obs, rewards, dones, infos = venv.step(actions)
        np.testing.assert_allclose(rewards, model(obs), atol=1e-5)
    obs, rewards, dones, infos = venv.step(actions)
    assert dones[0] and not dones[1]
    terminal = infos[0]["terminal_observation"]
    assert rewards[0] == pytest.approx(model(terminal), abs=1e-5)
    assert rewards[0] != pytest.approx(model(obs[0]), abs=1e-9)
    assert "env_reward" in infos[1]


def test_sb3_ppo_trains_on_a_wrapped_env(cheetah_reward_file):
    from stable_baselines3 import PPO

    env = AbstractRewardWrapper(gym.make(CHEETAH), cheetah_reward_file)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


# -- goal shaping: R(phi(s')) + c * 1[s' in G] ---------------------------------------------
class GoalOnOddSteps(gym.Wrapper):
    """Reports ``info["goal_reached"]`` on every odd step of an episode."""

    def reset(self, **kwargs):
        self.t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        return obs, reward, terminated, truncated, {**info, "goal_reached": self.t % 2 == 1}


def goal_cheetah(steps: int = 5):
    return GoalOnOddSteps(short_cheetah(steps))


def test_goal_bonus_adds_c_on_goal_steps_in_a_single_env(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    env = AbstractRewardWrapper(goal_cheetah(), cheetah_reward_file, goal_bonus=2.5)
    env.reset(seed=0)
    for t in range(1, 5):
        obs, reward, *_ = env.step(np.zeros(6, dtype=np.float32))
        assert reward == pytest.approx(model(obs) + 2.5 * (t % 2), abs=1e-6)
    everywhere = AbstractRewardWrapper(
        short_cheetah(), cheetah_reward_file, goal_bonus=1.0, goal=lambda obs: True
    )
    everywhere.reset(seed=0)
    obs, reward, *_ = everywhere.step(np.zeros(6, dtype=np.float32))
    assert reward == pytest.approx(model(obs) + 1.0, abs=1e-6)


def test_goal_bonus_without_a_goal_signal_is_an_error_and_is_off_by_default(cheetah_reward_file):
    env = AbstractRewardWrapper(short_cheetah(), cheetah_reward_file, goal_bonus=1.0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="goal_reached"):
        env.step(np.zeros(6, dtype=np.float32))
    plain = AbstractRewardWrapper(goal_cheetah(), cheetah_reward_file)
    plain.reset(seed=0)
    obs, reward, *_ = plain.step(np.zeros(6, dtype=np.float32))
    assert reward == pytest.approx(RewardModel.load(cheetah_reward_file)(obs), abs=1e-6)
    with pytest.raises(ValueError, match="goal_bonus should be a finite number >= 0"):
        AbstractRewardWrapper(short_cheetah(), cheetah_reward_file, goal_bonus=-1.0)
    with pytest.raises(ValueError, match="goal should be a callable"):
        AbstractRewardWrapper(short_cheetah(), cheetah_reward_file, goal_bonus=1.0, goal=3)


def test_goal_bonus_in_vector_and_sb3_envs(cheetah_reward_file):
    from stable_baselines3.common.vec_env import DummyVecEnv

    model = RewardModel.load(cheetah_reward_file)
    venv = VectorAbstractRewardWrapper(
        gym.vector.SyncVectorEnv([lambda: goal_cheetah(3), lambda: goal_cheetah(4)]),
        cheetah_reward_file,
        goal_bonus=2.0,
    )
    venv.reset(seed=0)
    for t in range(1, 4):
        obs, rewards, *_ = venv.step(np.zeros((2, 6), dtype=np.float32))
        np.testing.assert_allclose(rewards, model(obs) + 2.0 * (t % 2), atol=1e-5)
    obs, rewards, *_ = venv.step(np.zeros((2, 6), dtype=np.float32))  # env 0 resets: 0
    assert rewards[0] == 0.0 and rewards[1] == pytest.approx(model(obs[1]), abs=1e-5)
    sb3 = AbstractRewardVecEnvWrapper(
        DummyVecEnv([lambda: goal_cheetah(3), lambda: goal_cheetah(4)]),
        cheetah_reward_file,
        goal_bonus=2.0,
    )
    sb3.seed(0)
    sb3.reset()
    obs, rewards, dones, infos = sb3.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_allclose(rewards, model(obs) + 2.0, atol=1e-5)
    obs, rewards, dones, infos = sb3.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_allclose(rewards, model(obs), atol=1e-5)
