"""Probes of learned rewards: what a reward pays, and where, on states rolled out here.

Each probe takes reward files (:func:`load_rewards`), rolls out seeded episodes with
:func:`~gym_trairl.analysis.abstraction.rollout_states` (the shipped experts, random
actions, or policy files) and returns a dict; a ``*_markdown`` function writes its tables.
``trairl analyze ladder|ant-reward|assistive-reward|flip|episode-ends`` writes both, with a
figure where one helps (:mod:`gym_trairl.analysis.commands`).

- :func:`reward_ladder`: does a reward lead a fresh learner from random actions to the
  expert, or pay only at the expert? Its progress along a ladder of behaviours between them.
- :func:`ant_reward_probe`: why a learner stands on an Ant reward: what it pays for
  standing, flailing and walking, and its slope along the forward velocity.
- :func:`assistive_reward_probe`: where a reward learned on feeding sends the tool in
  another task: toward the target, or toward the place the sources' target was.
- :func:`flip_probe`: how a HalfCheetah reward rates an upside-down cheetah.
- :func:`episode_ends`: why an Ant policy's episodes end: truncation, or which health limit.

Target tasks' experts are rolled out for analysis only; no training reads these states.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np

from gym_trairl.analysis.abstraction import rollout_states
from gym_trairl.rewards import RewardModel


def load_rewards(paths: Iterable[str | Path]) -> dict[str, RewardModel]:
    """``{path: RewardModel}``; a missing file is refused before any is loaded."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("expected at least one reward file, got none")
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"reward files expected, not found: {', '.join(missing)}")
    return {str(p): RewardModel.load(p) for p in paths}


def label(path: str | Path) -> str:
    """A short name for a reward file: ``<run's parent>/<stem>`` (a stage's suite and seed)."""
    p = Path(path)
    return f"{p.parent.parent.name}/{p.name.split('.')[0]}"


def _learned(model: RewardModel, states: np.ndarray) -> np.ndarray:
    return np.asarray(model(states), dtype=np.float64)


def _spread(x: np.ndarray) -> dict:
    lo, mid, hi = np.percentile(x, [5, 50, 95])
    return {"median": float(mid), "p5": float(lo), "p95": float(hi)}


def _expert(env_id: str):
    from gym_trairl.experts import load_expert

    return load_expert(env_id)


def _shipped(env_id: str) -> bool:
    from gym_trairl.experts import load_manifest

    return env_id in load_manifest()


# -- the reward ladder -----------------------------------------------------------------------
#: Shares of random actions on the ladder's rungs, from random actions (1) to the expert (0).
RUNGS = (1.0, 0.75, 0.5, 0.25, 0.1, 0.0)


def mixed_policy(expert, action_space: gym.spaces.Box, eps: float, seed: int):
    """The expert, with a uniform random action at a share ``eps`` of the steps."""
    rng = np.random.default_rng(seed)
    low, high = action_space.low, action_space.high

    def act(obs):
        if rng.random() < eps:
            return rng.uniform(low, high).astype(action_space.dtype)
        return expert(obs)

    return act


def progress(values: Mapping[float, float]) -> dict[float, float | None]:
    """Each rung's value on a scale from random actions (0) to the expert (1); ``None`` when
    the two ends are equal."""
    gap = values[0.0] - values[1.0]
    if abs(gap) < 1e-12:
        return {e: None for e in values}
    return {e: float((v - values[1.0]) / gap) for e, v in values.items()}


def reward_ladder(
    models: Mapping[str, RewardModel], task: str, episodes: int = 2, seed: int = 0
) -> dict:
    """Each reward's mean per step and progress on each rung of ``task``'s ladder (the
    shipped expert with a share ``eps`` of random actions), beside the true reward's.

    A reward a fresh learner can climb rises on the middle rungs about as the true reward
    does; one that is flat there and jumps at the expert pays only for states a learner
    cannot reach by chance, whatever its Pearson r over random and expert states together.
    """
    if episodes < 1:
        raise ValueError(f"episodes should be >= 1, found {episodes}")
    if not _shipped(task):
        raise ValueError(f"a task with a shipped expert expected, found {task!r}")
    env = gym.make(task)
    for model in models.values():
        model.check_observation_space(env.observation_space, where=task)
    expert = _expert(task)
    rungs = {}
    for k, eps in enumerate(RUNGS):
        policy = mixed_policy(expert, env.action_space, eps, seed + 1000 * k)
        rungs[eps] = rollout_states(task, policy, episodes, seed)
    env.close()
    true_mean = {e: float(r.mean()) for e, (_, r) in rungs.items()}
    rows = {}
    for path, model in models.items():
        learned = {e: _learned(model, s) for e, (s, _) in rungs.items()}
        means = {e: float(v.mean()) for e, v in learned.items()}
        rows[path] = {
            "mean": means,
            "std": {e: float(v.std()) for e, v in learned.items()},
            "progress": progress(means),
        }
    return {
        "task": task,
        "episodes": episodes,
        "rungs": list(RUNGS),
        "true": {"mean": true_mean, "progress": progress(true_mean)},
        "rewards": rows,
    }


def ladder_markdown(data: dict) -> str:
    def cell(p):
        return "" if p is None else f"{p:.2f}"

    rungs = data["rungs"]
    head = " | ".join(f"eps {e:g}" for e in rungs)
    true = data["true"]
    lines = [
        f"# What a learned reward pays between random actions and the expert: {data['task']}",
        "",
        f"Rungs: the shipped expert with a share eps of its steps replaced by uniform random "
        f"actions ({data['episodes']} episodes each). Progress: a rung's mean reward per step "
        "on a scale from random actions (0) to the expert (1).",
        "",
        f"| reward | {head} |",
        "|---|" + "---:|" * len(rungs),
        "| true reward, per step | " + " | ".join(f"{true['mean'][e]:.2f}" for e in rungs) + " |",
        "| true reward, progress | " + " | ".join(cell(true["progress"][e]) for e in rungs) + " |",
    ]
    for path, row in data["rewards"].items():
        cells = " | ".join(cell(row["progress"][e]) for e in rungs)
        lines.append(f"| `{label(path)}`, progress | {cells} |")
    lines += [
        "",
        "Learned reward per step, mean (std over the rung's steps):",
        "",
        f"| reward | {head} |",
        "|---|" + "---:|" * len(rungs),
    ]
    for path, row in data["rewards"].items():
        cells = " | ".join(f"{row['mean'][e]:.3f} ({row['std'][e]:.3f})" for e in rungs)
        lines.append(f"| `{label(path)}` | {cells} |")
    return "\n".join(lines) + "\n"


def ladder_figure(data: dict, plt):
    rungs = data["rungs"]
    x = [data["true"]["progress"][e] for e in rungs]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot([0, 1], [0, 1], color="grey", lw=1, ls="--", label="as the true reward")
    for path, row in data["rewards"].items():
        y = [row["progress"][e] for e in rungs]
        if None not in y and None not in x:
            ax.plot(x, y, marker="o", lw=1.2, label=label(path))
    ax.set_xlabel("true reward's progress (0 random actions, 1 expert)")
    ax.set_ylabel("learned reward's progress")
    ax.set_title(f"Random-to-expert ladder, {data['task']}", fontsize=10)
    ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    return fig


# -- Ant: standing, flailing, walking ----------------------------------------------------------
X_VELOCITY = 13  # qvel[0] in the 27-dim Ant observation (qpos without x, y, then qvel)
ANT_EPISODES = 2
STILL_STEPS = 300
SLOPE_STEPS = (-1.0, -0.5, 0.5, 1.0)
SETTLE_STEPS = 100  # zero actions: the first steps, while the ant settles, are not standing
GRADIENT_EPS = 0.1  # of a dimension's std, for the central differences at standing


def _standing_gradient(model: RewardModel, sets: dict, task: str) -> dict:
    """Central differences of the learned reward at the standing states, per dimension."""
    from gym_trairl.analysis.commands import observation_names

    states = sets["standing"][0][SETTLE_STEPS:]
    scale_from = "expert" if "expert" in sets else "random"
    std = sets[scale_from][0].std(axis=0) + 1e-8
    per_std = np.empty(states.shape[1])
    for d in range(states.shape[1]):
        step = np.zeros(states.shape[1])
        step[d] = GRADIENT_EPS * std[d]
        diff = _learned(model, states + step) - _learned(model, states - step)
        per_std[d] = float(np.mean(diff) / (2 * GRADIENT_EPS))
    names = observation_names(task, states.shape[1])
    k = int(np.argmax(np.abs(per_std)))
    return {
        "per_std": dict(zip(names, per_std.tolist(), strict=True)),
        "std_from": scale_from,
        "steepest": names[k],
        "steepest_per_std": float(per_std[k]),
        "velocity_per_unit": float(per_std[X_VELOCITY] / std[X_VELOCITY]),
    }


def ant_reward_probe(
    models: Mapping[str, RewardModel], tasks: list[str] | None = None, seed: int = 0
) -> dict:
    """What each reward pays on Ant states, and how it rises along the forward velocity.

    For each task (default: each reward's sources), on its shipped expert's episodes (when
    one ships), random actions' and zero actions' (an ant standing): the learned and the
    true reward per step (median, 5-95 %); the learned reward's mean change per unit of
    forward velocity on the expert's states (the true reward's is 1); and at standing, the
    central difference along each dimension, in units of its std, with the steepest one.
    """
    tasks = tasks or sorted({t for m in models.values() for t in m.source_env_ids})
    not_ant = [t for t in tasks if not t.startswith("TraIRLAnt-")]
    if not tasks or not_ant:
        raise ValueError(f"Ant tasks expected (observation 13 is x_velocity), found {not_ant}")
    rollouts: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for task in tasks:
        env = gym.make(task)
        zeros = np.zeros(env.action_space.shape)
        env.close()
        rollouts[task] = {
            "random": rollout_states(task, None, ANT_EPISODES, seed),
            "standing": rollout_states(
                task, lambda obs, a=zeros: a, 1, seed, max_steps=STILL_STEPS
            ),
        }
        if _shipped(task):
            rollouts[task]["expert"] = rollout_states(task, _expert(task), ANT_EPISODES, seed)
    rows = {}
    for path, model in models.items():
        row = {}
        for task, sets in rollouts.items():
            entry = {
                name: {"learned": _spread(_learned(model, states)), "true": _spread(true)}
                for name, (states, true) in sets.items()
            }
            if "expert" in sets:
                states = sets["expert"][0]
                base = _learned(model, states)
                slopes = []
                for v in SLOPE_STEPS:
                    moved = states.copy()
                    moved[:, X_VELOCITY] += v
                    slopes.append(float(np.mean(_learned(model, moved) - base) / v))
                entry["velocity_slope"] = float(np.mean(slopes))
            entry["standing_gradient"] = _standing_gradient(model, sets, task)
            row[task] = entry
        rows[path] = row
    return {"tasks": tasks, "episodes": ANT_EPISODES, "rewards": rows}


def ant_reward_markdown(data: dict) -> str:
    lines = [
        "# What an Ant reward pays for standing, flailing and walking",
        "",
        f"Per step, median [5-95 %] over {data['episodes']} episodes of each task's shipped "
        f"expert and of random actions, and {STILL_STEPS} steps of zero actions (standing). "
        "Velocity slope: the learned reward's mean change per unit of forward velocity "
        "(observation 13) on the expert's states; the true reward's is 1.",
        "",
        "| reward | task | states | learned reward | true reward |",
        "|---|---|---|---|---|",
    ]
    for path, row in data["rewards"].items():
        for task, entry in row.items():
            for name in ("expert", "standing", "random"):
                if name in entry:
                    v = entry[name]
                    cells = [
                        f"{v[k]['median']:.2f} [{v[k]['p5']:.2f}, {v[k]['p95']:.2f}]"
                        for k in ("learned", "true")
                    ]
                    lines.append(f"| `{label(path)}` | {task} | {name} | {cells[0]} | {cells[1]} |")
    lines += [
        "",
        "| reward | task | velocity slope on the expert's states (per m/s) | at standing: "
        "velocity slope (per m/s) | at standing: steepest dimension (per std) |",
        "|---|---|---:|---:|---|",
    ]
    for path, row in data["rewards"].items():
        for task, entry in row.items():
            expert = f"{entry['velocity_slope']:.3f}" if "velocity_slope" in entry else ""
            g = entry["standing_gradient"]
            lines.append(
                f"| `{label(path)}` | {task} | {expert} | {g['velocity_per_unit']:.3f} | "
                f"{g['steepest']} {g['steepest_per_std']:+.3f} |"
            )
    return "\n".join(lines) + "\n"


# -- assistive: toward the target, or toward the sources' target's place ---------------------
TOOL = slice(14, 17)  # tool-tip position, robot base frame
TO_TARGET = slice(21, 24)  # target minus tool tip
ASSISTIVE_EPISODES = 3
ASSISTIVE_SEED = 5


def assistive_reward_probe(
    models: Mapping[str, RewardModel],
    source: str = "TraIRLFeeding-Static-v0",
    target: str = "TraIRLScratchItch-Static-v0",
    policies: Mapping[str, str | Path] | None = None,
) -> dict:
    """Pearson r of each reward, on the target's expert's, random actions' and each given
    policy file's states, with the true reward, with minus the tool-to-target distance, and
    with minus the tool tip's distance to where ``source``'s expert holds it at the end of
    its episodes. A reward that learned "bring the tool to the target" correlates with the
    second; one that learned "bring the tool to where the source's target was", the third.
    """
    from scipy.stats import pearsonr

    from gym_trairl.experts import ExpertPolicy

    for name, file in (policies or {}).items():
        if not Path(file).is_file():
            raise FileNotFoundError(f"policy {name!r}: expected a policy file, not found: {file}")
    episodes, seed = ASSISTIVE_EPISODES, ASSISTIVE_SEED
    source_states, _ = rollout_states(source, _expert(source), episodes, seed=seed)
    steps = gym.spec(source).max_episode_steps
    ends = source_states.reshape(episodes, steps, -1)[:, -50:]
    source_tool = ends[..., TOOL].reshape(-1, 3).mean(0)
    space = gym.make(target).action_space
    space.seed(seed)
    rollers: dict[str, Callable] = {"expert": _expert(target), "random": lambda o: space.sample()}
    rollers.update({name: ExpertPolicy.load(file) for name, file in (policies or {}).items()})
    rollouts = {name: rollout_states(target, p, episodes, seed=seed) for name, p in rollers.items()}
    rows = {}
    for path, model in models.items():
        row = {}
        for name, (states, true) in rollouts.items():
            learned = _learned(model, states)
            to_target = -np.linalg.norm(states[:, TO_TARGET], axis=1)
            to_source = -np.linalg.norm(states[:, TOOL] - source_tool, axis=1)
            row[name] = {
                "r_true": float(pearsonr(learned, true)[0]),
                "r_toward_target": float(pearsonr(learned, to_target)[0]),
                "r_toward_source_target": float(pearsonr(learned, to_source)[0]),
                "mean_learned_reward": float(learned.mean()),
                "mean_distance_to_target": float(-to_target.mean()),
                "mean_distance_to_source_target": float(-to_source.mean()),
            }
        rows[path] = row
    return {
        "source": source,
        "target": target,
        "episodes": episodes,
        "source_tool_position": source_tool.tolist(),
        "rewards": rows,
    }


def assistive_reward_markdown(data: dict) -> str:
    lines = [
        f"# Where a reward learned on the sources sends the tool in {data['target']}",
        "",
        f"Pearson r of the learned reward over {data['episodes']} episodes of the target's "
        "expert and of random actions (target states read for this analysis only): with the "
        "true reward, with minus the tool-to-itch distance, and with minus the distance of the "
        f"tool tip to where the {data['source']} expert holds it at the end of its episodes.",
        "",
        "| reward | states | r (true reward) | r (toward the target) | r (toward the source's "
        "target) | mean learned reward | mean distance to the target (m) | to the source's "
        "target (m) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for path, row in data["rewards"].items():
        for name, v in row.items():
            lines.append(
                f"| `{label(path)}` | {name} | {v['r_true']:.2f} | {v['r_toward_target']:.2f}"
                f" | {v['r_toward_source_target']:.2f} | {v['mean_learned_reward']:.2f}"
                f" | {v['mean_distance_to_target']:.3f}"
                f" | {v['mean_distance_to_source_target']:.3f} |"
            )
    return "\n".join(lines) + "\n"


# -- HalfCheetah: upside down -------------------------------------------------------------------
FLIP_ANGLES = tuple(float(a) for a in np.linspace(-np.pi, np.pi, 9))
ROOT_ANGLE = 1  # the root angle in HalfCheetah's observation (qpos without x)


def _turn_over(env: gym.Env) -> None:
    """Start the cheetah on its back: root angle pi, at rest."""
    sim = env.unwrapped
    qpos = sim.data.qpos.copy()
    qpos[2] = np.pi
    sim.set_state(qpos, np.zeros_like(sim.data.qvel))


def flip_probe(
    models: Mapping[str, RewardModel],
    tasks: list[str] | None = None,
    episodes: int = 3,
    seed: int = 0,
    steps: int = 300,
) -> dict:
    """Each reward's mean per step, in each HalfCheetah task (default: its sources), on the
    shipped expert's states, on random actions' from the usual start and from a start turned
    upside down (the cheetah stays on its back), and on the expert's states with the root
    angle set to each of :data:`FLIP_ANGLES`. A reward that rates the flipped cheetah like
    the upright random one, or that keeps rising with the angle past pi / 2, gives a fully
    actuated target no reason to stay upright."""
    tasks = tasks or sorted({t for m in models.values() for t in m.source_env_ids})
    wrong = [t for t in tasks if not t.startswith("TraIRLHalfCheetah-")]
    if not tasks or wrong:
        raise ValueError(f"HalfCheetah tasks expected, found {wrong or 'none'}")
    sets = {}
    for task in tasks:
        expert, _ = rollout_states(task, _expert(task), 1, seed)
        sets[task] = {
            "expert": expert,
            "random": rollout_states(task, None, episodes, seed, max_steps=steps)[0],
            "random, upside down": rollout_states(
                task, None, episodes, seed, max_steps=steps, on_reset=_turn_over
            )[0],
        }
    rows = {}
    for path, model in models.items():
        row = {}
        for task, s in sets.items():
            entry = {name: float(_learned(model, states).mean()) for name, states in s.items()}
            sweep = []
            for angle in FLIP_ANGLES:
                turned = s["expert"][::10].copy()
                turned[:, ROOT_ANGLE] = angle
                sweep.append(float(_learned(model, turned).mean()))
            entry["expert, root angle swept"] = sweep
            row[task] = entry
        rows[path] = row
    return {"tasks": tasks, "episodes": episodes, "angles": list(FLIP_ANGLES), "rewards": rows}


def flip_markdown(data: dict) -> str:
    angles = " | ".join(f"{a:+.2f}" for a in data["angles"])
    lines = [
        "# How a HalfCheetah reward rates an upside-down cheetah",
        "",
        "Learned reward per step: one episode of each task's shipped expert; "
        f"{data['episodes']} episodes of random actions from the usual start and from a start "
        "on its back; the expert's states with the root angle set to each value.",
        "",
        f"| reward | task | expert | random | random, upside down | root angle {angles} |",
        "|---|---|---:|---:|---:|" + "---:|" * len(data["angles"]),
    ]
    for path, row in data["rewards"].items():
        for task, e in row.items():
            cells = [e[k] for k in ("expert", "random", "random, upside down")]
            cells += e["expert, root angle swept"]
            short = task.removeprefix("TraIRLHalfCheetah-").removesuffix("-v0")
            numbers = " | ".join(f"{c:.2f}" for c in cells)
            lines.append(f"| `{label(path)}` | {short} | {numbers} |")
    return "\n".join(lines) + "\n"


# -- Ant: how episodes end ---------------------------------------------------------------------
def episode_end(env: gym.Env, terminated: bool) -> str:
    """How an Ant episode ended, from the env's state at its last step: ``truncated``,
    ``above ceiling`` (torso z over ``healthy_z_range``, a jump), ``below floor`` (a fall),
    ``non-finite state`` or ``terminated (other)``."""
    if not terminated:
        return "truncated"
    base = env.unwrapped
    state = base.state_vector()
    if not np.isfinite(state).all():
        return "non-finite state"
    low, high = base._healthy_z_range
    z = float(state[2])
    if z > high:
        return "above ceiling"
    if z < low:
        return "below floor"
    return "terminated (other)"


class EndRecorder(gym.Wrapper):
    """Records, per finished episode, how it ended and the torso's highest z."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.ends: list[str] = []
        self.tops: list[float] = []
        self._top = 0.0

    def reset(self, **kwargs):
        self._top = 0.0
        return self.env.reset(**kwargs)

    def step(self, action):
        out = self.env.step(action)
        self._top = max(self._top, float(self.env.unwrapped.data.qpos[2]))
        if out[2] or out[3]:
            self.ends.append(episode_end(self.env, out[2]))
            self.tops.append(self._top)
        return out


def episode_ends(env_id: str, policy=None, episodes: int = 25, seed: int = 0) -> dict:
    """Per episode of ``policy`` (default: the shipped expert) on the seeded episodes of
    ``trairl expert eval``: its length, true return, highest torso z and how it ended."""
    from gym_trairl.evaluation import evaluate

    if not env_id.startswith("TraIRLAnt-"):
        raise ValueError(f"expected a TraIRLAnt-* task ID, got {env_id!r}")
    policy = policy if policy is not None else _expert(env_id)
    env = EndRecorder(gym.make(env_id))
    try:
        result = evaluate(env, policy, episodes, seed)
    finally:
        env.close()
    rows = [
        {"length": int(n), "return": float(r), "max_z": float(z), "end": end}
        for n, r, z, end in zip(result.lengths, result.returns, env.tops, env.ends, strict=True)
    ]
    return {
        "env_id": env_id,
        "episodes": episodes,
        "seed": seed,
        "mean_return": float(np.mean(result.returns)),
        "ends": dict(Counter(env.ends).most_common()),
        "per_episode": rows,
    }


def episode_ends_markdown(data: dict) -> str:
    ends = ", ".join(f"{n} {end}" for end, n in data["ends"].items())
    lines = [
        f"# How the episodes of a policy in {data['env_id']} end",
        "",
        f"{data['episodes']} seeded episodes (seed {data['seed']} on, as `trairl expert eval`): "
        f"mean return {data['mean_return']:,.1f}; {ends}.",
        "",
        "| episode | steps | return | highest torso z | end |",
        "|---:|---:|---:|---:|---|",
    ]
    for i, r in enumerate(data["per_episode"]):
        lines.append(f"| {i} | {r['length']} | {r['return']:.1f} | {r['max_z']:.2f} | {r['end']} |")
    return "\n".join(lines) + "\n"
