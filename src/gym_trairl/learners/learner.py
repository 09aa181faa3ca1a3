"""The RL learners of Algorithms 1 and 2: SB3 PPO or SAC on a reward that keeps changing.

A :class:`Learner` runs in lock-step with the reward update of Algorithm 1:

1. :meth:`Learner.collect` gathers ``steps`` env steps with the current policy and returns
   the states reached (line 5, state-only);
2. the trainer updates the reward (line 9);
3. :meth:`Learner.update` improves the policy on the *updated* reward (line 10).

So that step 3 sees the reward of step 2, nothing is frozen at collection time: PPO's
rollout is relabelled with the new reward (and its returns and advantages recomputed), and
SAC's replay buffer recomputes rewards from the stored next states each time it is sampled.
The env's true reward is kept for monitoring (``Monitor``) and never reaches the learner,
except for the oracle (``reward_fn=None``), which learns from it.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.running_mean_std import RunningMeanStd

from gym_trairl.experts.presets import PAPER_SAC_ACTION_NOISE
from gym_trairl.irl.config import TraIRLConfig
from gym_trairl.irl.tasks import EnvLike, make_env, task_name
from gym_trairl.learners.backends import (
    GaussianActorCritic,
    LeanDummyVecEnv,
    LeanVecNormalize,
    algorithms,
    build_model,
)

RewardFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Rollout:
    """One rollout's transitions, as a reward learner reads them (raw observations).

    Attributes:
        states: ``(n, d)`` the states the transitions started from.
        actions: ``(n, a)`` the actions the env received.
        next_states: ``(n, d)`` the states reached (what a state-only reward learner keeps).
        terminated: ``(n,)`` whether each transition terminated its episode.
        episode_ends: ``(n,)`` whether each ended its episode (terminated or truncated).
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    terminated: np.ndarray
    episode_ends: np.ndarray

    @property
    def transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(states, actions, next_states, terminated)``."""
        return self.states, self.actions, self.next_states, self.terminated


class StateRecorder(gym.Wrapper):
    """Record each transition (state, action, state reached, termination) and the env's
    reward; emit a reward of 0.

    The learner's reward is filled in later (relabelling), so the reward returned here is
    a placeholder; ``info["env_reward"]`` keeps the env's own reward.
    """

    def __init__(self, env: gym.Env, goal_reward: float = 0.0, track_goals: bool = False):
        super().__init__(env)
        #: Emitted reward of a transition that reached a goal (``info["goal_reached"]``),
        #: 0 otherwise: SAC's replay buffer keeps it beside the relabelled reward.
        self.goal_reward = float(goal_reward)
        self.track_goals = track_goals or bool(goal_reward)
        self._clear()
        self._obs = None

    def _clear(self) -> None:
        self.states: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.next_states: list[np.ndarray] = []
        self.terminated: list[bool] = []
        self.ended: list[bool] = []
        self.env_rewards: list[float] = []
        self.goals: list[bool] = []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.states.append(self._obs)
        self.actions.append(np.asarray(action))
        self.next_states.append(obs)
        self.terminated.append(bool(terminated))
        self.ended.append(bool(terminated or truncated))
        self.env_rewards.append(float(reward))
        self._obs = obs
        info["env_reward"] = reward
        goal = False
        if self.track_goals:
            if "goal_reached" not in info:
                raise ValueError(
                    f"goal_bonus needs info['goal_reached'] from the env, which "
                    f"{self.env.spec.id if self.env.spec else self.env} does not report "
                    "(the assistive tasks do); set goal_bonus=0 for this task"
                )
            goal = bool(info["goal_reached"])
        self.goals.append(goal)
        return obs, self.goal_reward * goal, terminated, truncated, info

    def pop(self) -> tuple[np.ndarray, np.ndarray]:
        """``(states reached, env rewards)`` since the last pop; the whole transitions stay
        in :attr:`last_transitions`."""
        states, rewards = np.asarray(self.next_states), np.asarray(self.env_rewards)
        #: ``(states, actions, next_states, terminated)`` of the transitions last popped.
        self.last_transitions = (
            np.asarray(self.states),
            np.asarray(self.actions),
            states,
            np.asarray(self.terminated),
        )
        #: Whether each of those transitions ended its episode (terminated or truncated).
        self.last_episode_ends = np.asarray(self.ended, dtype=bool)
        #: Whether each of those transitions reached a goal (False unless goals are tracked).
        self.last_goals = np.asarray(self.goals, dtype=bool)
        self._clear()
        return states, rewards


class RelabelingReplayBuffer(ReplayBuffer):
    """A replay buffer whose rewards are recomputed from next states each time it is sampled.

    So SAC always learns from the current learned reward, never from the one in force when
    a transition was stored. ``reward_fn`` (batch of next states -> rewards) is set by the
    learner and added to the stored reward (0, or a transfer's goal bonus); while it is
    ``None`` the stored rewards alone are used.
    """

    reward_fn: RewardFn | None = None

    def _get_samples(self, batch_inds, env=None):
        if self.reward_fn is None:
            return super()._get_samples(batch_inds, env)
        # The reward reads raw next states: sample without the env's normalization, relabel,
        # then normalize the observations as the policy sees them.
        samples = super()._get_samples(batch_inds, None)
        next_states = samples.next_observations.cpu().numpy()
        rewards = np.asarray(self.reward_fn(next_states), dtype=np.float32).reshape(-1, 1)
        # What the env emitted is kept: 0, or the goal bonus of a transfer (StateRecorder).
        samples = samples._replace(rewards=samples.rewards + self.to_torch(rewards))
        if env is None:
            return samples
        return samples._replace(
            observations=self.to_torch(env.normalize_obs(samples.observations.cpu().numpy())),
            next_observations=self.to_torch(env.normalize_obs(next_states)),
        )

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("reward_fn", None)  # a learner's bound method: not part of the data
        return state


def reward_lower_bound(reward_fn) -> float | None:
    """The least value a reward file's reward can take (None: unbounded below, or not a
    reward file): tanh -1, clip -clip, softplus 0; a support penalty has no bound."""
    from gym_trairl.rewards import RewardModel

    if not isinstance(reward_fn, RewardModel) or reward_fn.config.get("support") is not None:
        return None
    head = reward_fn.config["reward"]
    return {"tanh": -1.0, "softplus": 0.0}.get(
        head["output"], -float(head["clip"]) if head["output"] == "clip" else None
    )


#: Random-action steps whose learned reward sets ``offset_quantile``'s offset, and their seed:
#: one seed for every learner, so that every learner of one task and reward (and the
#: candidates' ranking, :func:`gym_trairl.irl.transfer.own_reward_return`) shifts it alike.
OFFSET_STATES_STEPS = 2_000
OFFSET_STATES_SEED = 3_000_000


#: The ``learner_termination`` values that shift the learned reward by c (per step, or as
#: a penalty on termination).
SHIFTED = ("offset", "penalty")


def needs_offset_states(config: TraIRLConfig, reward_fn=None) -> bool:
    """Whether :func:`alive_offset` or :func:`termination_penalty` reads random actions'
    states: with ``offset_quantile``, or for ``reward_fn`` without a lower bound (None: the
    true reward, which is never shifted)."""
    if config.learner_termination not in SHIFTED:
        return False
    if config.offset_quantile is not None:
        return True
    return reward_fn is not None and reward_lower_bound(reward_fn) is None


def random_action_states(
    env: EnvLike, steps: int = OFFSET_STATES_STEPS, seed: int = OFFSET_STATES_SEED
) -> np.ndarray:
    """The next states ``(steps, d)`` of uniform random actions in a fresh ``env``, reset
    (seeds ``seed``, ``seed + 1``, ...) whenever an episode ends."""
    e = make_env(env)
    try:
        e.action_space.seed(seed)
        e.reset(seed=seed)
        states, episode = [], 0
        while len(states) < steps:
            obs, _, terminated, truncated, _ = e.step(e.action_space.sample())
            states.append(np.asarray(obs, dtype=np.float64))
            if terminated or truncated:
                episode += 1
                e.reset(seed=seed + episode)
    finally:
        e.close()
    return np.asarray(states)


def alive_offset(reward_fn, config: TraIRLConfig, states: np.ndarray | None = None) -> float:
    """What a learner adds to each step's learned reward with ``learner_termination=
    "offset"``: the shift c of :func:`termination_shift`. Else 0; always 0 for the true
    reward (``reward_fn=None``)."""
    if reward_fn is None or config.learner_termination != "offset":
        return 0.0
    return termination_shift(reward_fn, config, states)


def termination_penalty(reward_fn, config: TraIRLConfig, states: np.ndarray | None = None) -> float:
    """What a learner subtracts from the learned reward of a step that ends its episode by
    termination, with ``learner_termination="penalty"``: ``gamma * c / (1 - gamma)``, c of
    :func:`termination_shift` and gamma the learner's discount. Per episode its discounted
    return is then ``"offset"``'s less the constant ``c / (1 - gamma)``. Else 0; always 0
    for the true reward."""
    if reward_fn is None or config.learner_termination != "penalty":
        return 0.0
    gamma = float(config.learner_kwargs.get("gamma", 0.99))
    return gamma * termination_shift(reward_fn, config, states) / (1.0 - gamma)


def termination_shift(reward_fn, config: TraIRLConfig, states: np.ndarray | None = None) -> float:
    """c of ``learner_termination`` ``"offset"`` and ``"penalty"``: minus the reward's lower
    bound (so that staying alive is never worse than ending); for a reward without one
    (an identity output, as AIRL-ME's, I2L's and SFM's rewards have, or a support penalty),
    minus its minimum on ``states`` (random actions' states, :func:`random_action_states`):
    staying alive is then never worse than ending on any state random actions reach. With
    ``offset_quantile`` q, minus the q-quantile of the reward on ``states``. At least 0.

    Raises:
        ValueError: without ``states`` where they are needed (``offset_quantile``, or a
            reward without a lower bound).
    """
    bound = reward_lower_bound(reward_fn) if config.offset_quantile is None else None
    if bound is not None:
        return -bound
    if states is None or len(states) == 0:
        why = "offset_quantile" if config.offset_quantile is not None else "an unbounded reward"
        raise ValueError(
            f"learner_termination={config.learner_termination!r} with {why} needs the "
            "states of random actions in the learner's task (random_action_states), found "
            f"none (reward {reward_fn!r})"
        )
    values = np.asarray(reward_fn(states), dtype=np.float64)
    q = config.offset_quantile
    return max(0.0, -float(np.min(values) if q is None else np.quantile(values, q)))


class IgnoreTermination(gym.Wrapper):
    """Episodes that end only when truncated (the time limit): ``terminated`` is always
    False, and ``info["terminated_by_env"]`` says when the env would have ended it
    (``learner_termination="ignore"``)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            info = {**info, "terminated_by_env": True}
        return obs, reward, False, truncated, info


class Learner:
    """One SB3 learner in one task, trained on a replaceable reward function.

    Args:
        env: the task: a registered env ID, or a callable returning a new env
            (:mod:`gym_trairl.irl.tasks`).
        config: the TraIRL configuration (``learner``, ``learner_kwargs``, ...).
        seed: seed of the policy and the env.
        reward_fn: batch of next states ``(n, d)`` -> rewards ``(n,)``; ``None`` trains on
            the env's true reward (the oracle). Replace it with :meth:`set_reward`.
        log_dir: where SB3 writes its CSV/TensorBoard logs and Monitor files (optional).
        goal_bonus: c of the paper's goal shaping: the learner's reward is
            ``reward_fn(s') + c * 1[info["goal_reached"]]`` (needs a ``reward_fn``; the env
            must report ``goal_reached``). 0: none. Algorithm 2's transfer passes the
            config's ``goal_bonus``.
        center_reward: PPO only: subtract the running mean of the learned reward before the
            return normalization (the config's ``transfer_center_reward``, which
            Algorithm 2's transfer passes; needs a ``reward_fn``).
        reset_states: ``(n, d)`` states of the task's expert demonstrations that
            ``config.learner_demo_reset`` of the training episodes start from (a source
            learner's; required when that share is positive, refused otherwise).
    """

    def __init__(
        self,
        env: EnvLike,
        config: TraIRLConfig,
        seed: int,
        reward_fn: RewardFn | None,
        log_dir: str | os.PathLike | None = None,
        goal_bonus: float = 0.0,
        center_reward: bool = False,
        reset_states: np.ndarray | None = None,
    ):
        from stable_baselines3.common.monitor import Monitor

        if config.learner_demo_reset > 0 and reset_states is None:
            raise ValueError(
                f"learner_demo_reset={config.learner_demo_reset} starts episodes from expert "
                "demonstration states, which only a source learner has (a transfer's target "
                "has none): set learner_demo_reset=0 for this learner"
            )
        if reset_states is not None and not config.learner_demo_reset > 0:
            raise ValueError(
                "reset_states are used only with learner_demo_reset > 0, found "
                f"learner_demo_reset={config.learner_demo_reset}"
            )

        self.env_id, self.config, self.seed = task_name(env), config, seed
        if not (np.isfinite(goal_bonus) and goal_bonus >= 0):
            raise ValueError(f"goal_bonus should be a finite number >= 0, found {goal_bonus}")
        if goal_bonus and reward_fn is None:
            raise ValueError(
                "goal_bonus shapes a learned reward; the oracle (no reward_fn) has none"
            )
        self.goal_bonus = float(goal_bonus)
        if center_reward and (reward_fn is None or config.learner != "PPO"):
            raise ValueError(
                "center_reward centres a learned reward for PPO: it needs a reward_fn and "
                f"learner='PPO', found reward_fn={reward_fn!r}, learner={config.learner!r}"
            )
        self.center_reward = bool(center_reward)
        self.steps = config.learner_steps_per_iteration
        # PPO gathers an iteration's steps in rollouts of ``rollout_steps`` (its n_steps),
        # and updates the policy after each one.
        self.rollout_steps = self.steps
        if config.learner == "PPO" and config.learner_rollout_steps is not None:
            if self.steps % config.learner_rollout_steps:
                raise ValueError(
                    "learner_steps_per_iteration must be a multiple of learner_rollout_steps, "
                    f"got {self.steps} and {config.learner_rollout_steps}"
                )
            self.rollout_steps = config.learner_rollout_steps
        self.recorders: list[StateRecorder] = []
        monitor_file = None
        if log_dir is not None:
            Path(log_dir).mkdir(parents=True, exist_ok=True)
            monitor_file = str(Path(log_dir) / "monitor.csv")

        def make() -> gym.Env:
            base = make_env(env)
            if reset_states is not None:
                from gym_trairl.learners.demonstration_resets import DemonstrationResets

                base = DemonstrationResets(base, reset_states, config.learner_demo_reset, seed)
            if config.learner_termination == "ignore":
                base = IgnoreTermination(base)
            # SAC keeps the bonus in its replay buffer (the env emits it); PPO adds it when
            # it relabels (update), before its reward normalization.
            emitted = self.goal_bonus if config.learner == "SAC" else 0.0
            recorder = StateRecorder(
                Monitor(base, monitor_file), goal_reward=emitted, track_goals=bool(goal_bonus)
            )
            self.recorders.append(recorder)
            return recorder

        venv = LeanDummyVecEnv([make])
        venv.seed(seed)
        if config.learner == "PPO" or config.learner_normalize_observations:
            # Observations normalized for the policy; rewards are relabelled, not normalized.
            # SAC's replay buffer keeps the raw observations (SB3 stores the originals) and
            # normalizes them as it samples them, with the statistics of that moment.
            venv = LeanVecNormalize(venv, norm_obs=True, norm_reward=False)
        self.venv = venv
        self.reward_fn = reward_fn
        # The offset's states (offset_quantile, or a reward without a lower bound): random
        # actions' in this task, drawn once, by set_reward when a reward first needs them.
        self._env = env
        self._offset_states = None
        # Running variance of discounted returns, as VecNormalize(norm_reward=True) keeps:
        # VecNormalize cannot do it here, since the rewards are only known after relabelling.
        self.return_rms = RunningMeanStd(shape=())
        self._running_return = np.zeros(venv.num_envs)
        self.reward_rms = RunningMeanStd(shape=())  # center_reward's running mean
        # Returns of finished training episodes on the reward this learner maximizes (see
        # recent_learner_returns), and the running sum of the episode in progress.
        self._learner_returns: deque[float] = deque(maxlen=100)
        self._learner_episode_return = 0.0
        self.model = self._new_model(seed)
        self.log_dir = log_dir
        self._setup()

    # -- construction ------------------------------------------------------------------------
    def _new_model(self, seed: int):
        """The SB3 or SBX model of ``config.learner`` (the factory the experts use too)."""
        cfg = self.config
        kwargs = dict(cfg.learner_kwargs)
        if cfg.learner == "PPO":
            kwargs["n_steps"] = self.rollout_steps
            kwargs["batch_size"] = min(kwargs.get("batch_size", 64), self.rollout_steps)
        return build_model(
            cfg.learner,
            self.venv,
            seed,
            net_arch=cfg.learner_net_arch,
            activation=cfg.learner_activation,
            hyperparameters=kwargs,
            backend=cfg.learner_backend,
            ortho_init=cfg.learner_ortho_init,
            log_std_init=cfg.learner_log_std_init,
            action_noise_std=PAPER_SAC_ACTION_NOISE if cfg.learner == "SAC" else None,
            replay_buffer_class=RelabelingReplayBuffer if cfg.learner == "SAC" else None,
        )

    def _setup(self) -> None:
        from stable_baselines3.common.logger import configure

        if self.log_dir is not None:
            self.model.set_logger(configure(str(self.log_dir), ["csv", "tensorboard"]))
        horizon = self.steps * max(self.config.iterations, 1)
        _, self.callback = self.model._setup_learn(horizon, None, reset_num_timesteps=False)
        self.callback.on_training_start(locals(), globals())
        self._horizon = self.model.num_timesteps + horizon
        if self.config.learner == "PPO":
            self._actor_critic = GaussianActorCritic.from_model(self.model)
            self._rollout_rng = np.random.default_rng([self.seed, self.model.num_timesteps])
        self.set_reward(self.reward_fn)

    def set_reward(self, reward_fn: RewardFn | None) -> None:
        """Use ``reward_fn`` from now on (also for samples already in SAC's buffer)."""
        self.reward_fn = reward_fn
        if self._offset_states is None and needs_offset_states(self.config, reward_fn):
            self._offset_states = random_action_states(self._env)
        self.alive_offset = alive_offset(reward_fn, self.config, self._offset_states)
        self.termination_penalty = termination_penalty(reward_fn, self.config, self._offset_states)
        if self.config.learner == "SAC":
            self.model.replay_buffer.reward_fn = self._scaled if reward_fn is not None else None

    def _scaled(self, states: np.ndarray) -> np.ndarray:
        r = np.asarray(self.reward_fn(states), dtype=np.float64) + self.alive_offset
        return self.config.reward_scale * r

    # -- Algorithm 1, lines 5 and 10 ---------------------------------------------------------
    @property
    def rollouts_per_iteration(self) -> int:
        """Rollouts in an iteration's ``steps``: PPO's ``steps / learner_rollout_steps``
        (it trains after each one), 1 for SAC."""
        return self.steps // self.rollout_steps if self.config.learner == "PPO" else 1

    def collect_rollout(self) -> np.ndarray:
        """Run the policy for one rollout; return the states reached ``(n, d)``.

        PPO: ``rollout_steps`` steps into its rollout buffer; SAC: ``steps`` steps into its
        replay buffer. :meth:`update` then trains on them with the reward in force.
        """
        from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

        model = self.model
        if self.config.learner == "PPO":
            self._collect_ppo_rollout()
        else:
            model.collect_rollouts(
                model.env,
                self.callback,
                TrainFreq(self.steps, TrainFrequencyUnit.STEP),
                model.replay_buffer,
                model.action_noise,
                model.learning_starts,
            )
        self._pending = self.recorders[0].pop()
        return self._pending[0]

    def collect(self) -> np.ndarray:
        """Run the policy for ``steps`` env steps; return the states reached ``(steps, d)``.

        Each rollout but the last is followed by an :meth:`update` on the reward in force
        (PPO with ``learner_rollout_steps`` below ``steps``); the last waits for the caller's
        :meth:`update`, which sees the reward as updated in between.
        """
        states = []
        for j in range(self.rollouts_per_iteration):
            if j:
                self.update()
            states.append(self.collect_rollout())
        return np.concatenate(states)

    def collect_iteration(self) -> list[Rollout]:
        """:meth:`collect`'s rollouts, each as a :class:`Rollout`: what a reward learner
        reads of one iteration, in one call (which a learner in a worker process answers
        with one message)."""
        rollouts = []
        for j in range(self.rollouts_per_iteration):
            if j:
                self.update()
            self.collect_rollout()
            rollouts.append(Rollout(*self.last_transitions, self.last_episode_ends))
        return rollouts

    def _collect_ppo_rollout(self) -> None:
        """Fill PPO's rollout buffer with ``rollout_steps`` steps of the current policy.

        The policy is evaluated with numpy on a snapshot of its weights (refreshed after each
        update): per step this costs ~30 us where the backend's own forward pass costs
        ~450 us (torch) or ~500 us (JAX), about a third of PPO's time per step
        (``docs/learner_speed.md``). Actions, log-probabilities and values are those of
        SB3's ``collect_rollouts``, including its bootstrap of truncated episodes.
        """
        import torch as th

        model, buffer, env = self.model, self.model.rollout_buffer, self.model.env
        policy = self._actor_critic
        low, high = env.action_space.low, env.action_space.high
        buffer.reset()
        for _ in range(self.rollout_steps):
            obs = model._last_obs
            actions, log_probs, values = policy.sample(obs, self._rollout_rng)
            new_obs, rewards, dones, infos = env.step(np.clip(actions, low, high))
            model.num_timesteps += env.num_envs
            model._update_info_buffer(infos, dones)
            for i, done in enumerate(dones):
                # A truncated episode is bootstrapped with the value of its last state.
                if done and infos[i].get("TimeLimit.truncated", False):
                    _, terminal_value = policy(infos[i]["terminal_observation"][None])
                    rewards[i] += model.gamma * terminal_value[0]
            buffer.add(
                obs,
                actions,
                rewards,
                model._last_episode_starts,
                th.as_tensor(values),
                th.as_tensor(log_probs),
            )
            model._last_obs, model._last_episode_starts = new_obs, dones

    def update(self) -> None:
        """Improve the policy on the current reward, using what :meth:`collect` gathered."""
        import torch as th

        model = self.model
        states, env_rewards = self._pending
        model._update_current_progress_remaining(model.num_timesteps, self._horizon)
        # The rewards of these transitions as this learner sees them, before normalization.
        rewards = env_rewards if self.reward_fn is None else self._scaled(states)
        if self.termination_penalty:
            terminated = self.recorders[0].last_transitions[3]
            rewards = rewards - self.config.reward_scale * self.termination_penalty * terminated
        if self.goal_bonus:
            rewards = rewards + self.goal_bonus * self.recorders[0].last_goals
        self._log_learner_returns(rewards)
        if self.config.learner == "PPO":
            buffer = model.rollout_buffer
            # The buffer holds only SB3's timeout bootstrap terms (the env emitted 0).
            rewards = rewards.reshape(buffer.rewards.shape)
            if self.center_reward:
                self.reward_rms.update(rewards.reshape(-1))
                rewards = rewards - self.reward_rms.mean
            if self.config.learner_normalize_reward:
                rewards = self._normalized(rewards, buffer.episode_starts)
            buffer.rewards += rewards.astype(np.float32)
            _, last_values = self._actor_critic(model._last_obs)
            buffer.compute_returns_and_advantage(
                th.as_tensor(last_values), model._last_episode_starts
            )
            model.train()
            self._actor_critic = GaussianActorCritic.from_model(model)
        else:
            if self.reward_fn is None:
                self._store_true_rewards(env_rewards)
            if model.num_timesteps > model.learning_starts:
                model.train(gradient_steps=self.steps, batch_size=model.batch_size)

    def _log_learner_returns(self, rewards: np.ndarray) -> None:
        """Add the rewards of the last rollout's transitions to the episode in progress and
        keep the return of every episode that ended among them."""
        ends = self.recorders[0].last_episode_ends
        total = self._learner_episode_return
        for reward, ended in zip(np.asarray(rewards, dtype=float).reshape(-1), ends, strict=True):
            total += reward
            if ended:
                self._learner_returns.append(float(total))
                total = 0.0
        self._learner_episode_return = total

    def _normalized(self, rewards: np.ndarray, episode_starts: np.ndarray) -> np.ndarray:
        """Divide by the running std of discounted returns (VecNormalize's reward scaling)."""
        gamma = self.model.gamma
        returns = np.empty_like(rewards)
        running = self._running_return
        for t in range(len(rewards)):
            running = np.where(episode_starts[t] > 0, 0.0, running) * gamma + rewards[t]
            returns[t] = running
        self._running_return = running
        self.return_rms.update(returns.reshape(-1))
        return rewards / np.sqrt(self.return_rms.var + 1e-8)

    def _store_true_rewards(self, env_rewards: np.ndarray) -> None:
        """Oracle SAC: write the true rewards of the last ``steps`` transitions."""
        buf = self.model.replay_buffer
        n = len(env_rewards)
        idx = (buf.pos - n + np.arange(n)) % buf.buffer_size
        buf.rewards[idx, 0] = env_rewards

    # -- monitoring and evaluation -----------------------------------------------------------
    @property
    def env_steps(self) -> int:
        return int(self.model.num_timesteps)

    def recent_true_returns(self) -> list[float]:
        """True returns of the episodes in SB3's info buffer (the last 100 finished)."""
        return [float(e["r"]) for e in self.model.ep_info_buffer]

    def recent_learner_returns(self) -> list[float]:
        """Returns of the last (up to 100) finished training episodes on the reward this
        learner maximizes: the learned reward as it was when each rollout was relabelled
        (with ``reward_scale``, the offset or penalty of ``learner_termination`` and the
        goal bonus), before any normalization; for the oracle, the true reward. A transfer can
        compare its learners by it without the target's true reward."""
        return list(self._learner_returns)

    @property
    def last_transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(states, actions, next_states, terminated)`` of the last :meth:`collect_rollout`
        (raw observations, the actions the env received)."""
        return self.recorders[0].last_transitions

    @property
    def last_episode_ends(self) -> np.ndarray:
        """Per transition of :attr:`last_transitions`: whether it ended its episode
        (terminated or truncated), so rollouts can be cut into episodes."""
        return self.recorders[0].last_episode_ends

    def log_prob(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log pi(a | s) of the current PPO policy for raw states and actions ``(n,)``
        (an adversarial reward learner's discriminator needs them)."""
        if self.config.learner != "PPO":
            raise ValueError(f"log_prob needs a PPO learner, this one is {self.config.learner}")
        obs = np.asarray(states)
        if hasattr(self.venv, "normalize_obs"):
            obs = self.venv.normalize_obs(obs)
        policy = self._actor_critic
        # Blocks of a fixed size: a large matrix product's rounding can depend on how many
        # BLAS threads share it; a block's does not.
        mean = np.concatenate(
            [
                policy.actor(np.asarray(obs[i : i + 256], np.float32))
                for i in range(0, len(obs), 256)
            ]
        )
        noise = (np.asarray(actions, dtype=np.float64) - mean) / policy.std
        return (-0.5 * noise**2 - policy.log_std - 0.5 * np.log(2 * np.pi)).sum(-1)

    def clone_behaviour(self, states: np.ndarray, actions: np.ndarray, steps: int) -> float:
        """Start the policy from the expert's: its observation normalization takes in the
        expert's ``states`` ``(m, d)``, then its action mean is fit to ``actions``
        ``(m, a)`` (clipped to the action space) at those states by ``steps`` steps of
        behaviour cloning (:func:`~gym_trairl.learners.backends.clone_behaviour`). PPO
        only. Returns the last minibatch's mean squared error."""
        from gym_trairl.learners.backends import clone_behaviour

        if self.config.learner != "PPO":
            raise ValueError(
                f"clone_behaviour needs a PPO learner, this one is {self.config.learner}"
            )
        states = np.asarray(states, dtype=np.float64)
        space = self.venv.action_space
        actions = np.asarray(actions, dtype=np.float64)
        width = self.venv.observation_space.shape
        if states.shape[1:] != width or actions.shape != (len(states), *space.shape):
            raise ValueError(
                f"clone_behaviour: states (m, {self.venv.observation_space.shape[0]}) and "
                f"actions (m, {space.shape[0]}) expected, found {states.shape} and "
                f"{actions.shape}"
            )
        self.venv.obs_rms.update(states)
        observations = self.venv.normalize_obs(states)
        loss = clone_behaviour(
            self.model, observations, np.clip(actions, space.low, space.high), steps, self.seed
        )
        self._actor_critic = GaussianActorCritic.from_model(self.model)
        return loss

    def evaluate(self, episodes: int, seed: int) -> dict:
        """The deterministic policy (:meth:`act`) on the task's true reward: ``episodes``
        episodes of a fresh env of the task, seeded from ``seed``
        (:func:`gym_trairl.evaluation.evaluate`'s summary as a dict)."""
        from gym_trairl.evaluation import evaluate

        env = make_env(self._env)
        try:
            return evaluate(env, self.act, episodes=episodes, seed=seed).to_dict()
        finally:
            env.close()

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action for a raw observation (normalized as in training)."""
        obs = np.asarray(observation)[None]
        if hasattr(self.venv, "normalize_obs"):
            obs = self.venv.normalize_obs(obs)
        if self.config.learner == "PPO":
            mean, _ = self._actor_critic(obs)
            space = self.venv.action_space
            return np.clip(mean[0], space.low, space.high).astype(np.float32)
        action, _ = self.model.predict(obs, deterministic=True)
        return action[0]

    def export_policy(self, metadata: dict[str, str] | None = None):
        """The deterministic policy of :meth:`act` as an
        :class:`~gym_trairl.experts.policy.ExpertPolicy` (a numpy safetensors file that
        ``trairl render --policy`` and ``gym_trairl.evaluation.evaluate`` take).

        PPO and SAC of either backend, with the observation statistics of a learner that
        normalizes its observations.
        """
        from gym_trairl.experts.policy import ExpertPolicy, export_sb3_policy

        meta = {"env_id": self.env_id, **(metadata or {})}
        if self.config.learner == "SAC":
            norm = self.venv if hasattr(self.venv, "obs_rms") else None
            return export_sb3_policy(self.model, norm, metadata=meta)
        actor = self._actor_critic.actor
        space = self.venv.action_space
        norm = self.venv
        return ExpertPolicy(
            list(zip(actor.weights, actor.biases, strict=True)),
            actor.activations,
            "clip",
            space.low,
            space.high,
            norm.obs_rms.mean.copy(),
            norm.obs_rms.var.copy(),
            norm.epsilon,
            norm.clip_obs,
            metadata={"algorithm": "PPO", "backend": self.config.learner_backend, **meta},
        )

    # -- checkpoints -------------------------------------------------------------------------
    #: Attributes by which an algorithm names its policy's own networks (SBX's ``actor``,
    #: ``vf`` and ``qf``): SB3's ``save`` would pickle each a second time beside the policy
    #: in every checkpoint. They are left out and linked again on load.
    POLICY_ALIASES = ("actor", "vf", "qf")

    def save(self, prefix: Path) -> None:
        """Write ``<prefix>.zip`` (+ VecNormalize / replay buffer); SB3's formats, our files."""
        policy = self.model.policy
        aliases = [
            name
            for name in self.POLICY_ALIASES
            if getattr(self.model, name, None) is not None
            and getattr(self.model, name) is getattr(policy, name, None)
        ]
        self.model.save(f"{prefix}.zip", exclude=aliases)
        rms = self.return_rms
        np.savez(
            f"{prefix}.returns.npz",
            mean=rms.mean,
            var=rms.var,
            count=rms.count,
            running=self._running_return,
            learner_returns=np.asarray(self._learner_returns, dtype=float),
            reward_mean=self.reward_rms.mean,
            reward_var=self.reward_rms.var,
            reward_count=self.reward_rms.count,
        )
        if hasattr(self.venv, "obs_rms"):
            self.venv.save(f"{prefix}.vecnormalize.pkl")
        if self.config.learner == "SAC":
            self.model.save_replay_buffer(f"{prefix}.replay.pkl")

    def load(self, prefix: Path) -> None:
        """Restore what :meth:`save` wrote (env state restarts from a reset)."""
        if hasattr(self.venv, "obs_rms"):
            self.venv = LeanVecNormalize.load(f"{prefix}.vecnormalize.pkl", self.venv.venv)
            self.venv.norm_reward = False
        algo = algorithms(self.config.learner_backend)[self.config.learner]
        self.model = algo.load(f"{prefix}.zip", env=self.venv, device="cpu")
        for name in self.POLICY_ALIASES:  # what save() left out: the policy's own networks
            if getattr(self.model, name, None) is None and hasattr(self.model.policy, name):
                setattr(self.model, name, getattr(self.model.policy, name))
        if self.config.learner == "SAC":
            self.model.load_replay_buffer(f"{prefix}.replay.pkl")
        saved = np.load(f"{prefix}.returns.npz")
        self.return_rms.mean, self.return_rms.var = saved["mean"], saved["var"]
        self.return_rms.count = float(saved["count"])
        self._running_return = saved["running"]
        if "reward_mean" in saved:
            self.reward_rms.mean, self.reward_rms.var = saved["reward_mean"], saved["reward_var"]
            self.reward_rms.count = float(saved["reward_count"])
        if "learner_returns" in saved:  # the episode in progress restarts from a reset
            self._learner_returns = deque(saved["learner_returns"].tolist(), maxlen=100)
        self._learner_episode_return = 0.0
        self._setup()

    def close(self) -> None:
        self.venv.close()
