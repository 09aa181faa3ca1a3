"""``trairl check``: will a learned reward transfer to a target? Minutes, before any training.

The check rolls out two cheap behaviours in the target and in every source task: uniform
random actions, and temporally correlated random actions (an Ornstein-Uhlenbeck-like
process, which moves the body further than white noise does: the short-horizon
exploration a fresh learner starts with). It encodes their states with the reward's
encoder and measures how far they lie from the source experts' abstract states (stored in
the reward file, format 4, or rolled out from the shipped source experts otherwise):

* ``W1(target exploration, source experts)``, exactly (optimal transport on equal-size
  samples) and as a WGAN critic estimates it;
* the same W1 for each source's own exploration, the yardstick: a reward learned on the
  sources leads a learner from that distance to the experts;
* ``w1_ratio`` = the target's W1 over the sources' mean W1. Near 1, the target's reachable
  abstract states sit where the sources' do and the reward's guidance carries over; well
  above 1, the target starts in a region of z the reward never saw.
* the reward on the target's exploration states against the sources' and the experts'
  (``reward_gap_ratio`` = (expert - target) / (expert - sources)): a reward that rates the
  target's random states as highly as the experts' cannot lead a learner anywhere.

The verdict is ``w1_ratio <= threshold`` (1.5 unless given; fixed before any validation).
No target demonstration and no target reward is read.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from gym_trairl.analysis.abstraction import critic_w1, exact_w1
from gym_trairl.rewards import as_reward_model

#: The verdict's default threshold on ``w1_ratio``.
DEFAULT_THRESHOLD = 1.5
BEHAVIOURS = ("random", "correlated")


def exploration_states(
    env_id: str,
    episodes: int = 10,
    horizon: int = 200,
    seed: int = 0,
    correlation: float = 0.9,
) -> dict[str, np.ndarray]:
    """Next states of short episodes of the two exploration behaviours in ``env_id``.

    ``"random"``: uniform actions. ``"correlated"``: ``a_t = c a_{t-1} + sqrt(1 - c^2) u_t``
    with ``u_t`` uniform in the action box's half-widths, ``c = correlation``, clipped to
    the box. Each behaviour runs ``episodes`` seeded episodes of at most ``horizon`` steps.
    """
    import gymnasium as gym

    if episodes < 1 or horizon < 1:
        raise ValueError(f"episodes and horizon should be >= 1, found {episodes}, {horizon}")
    if not 0.0 <= correlation < 1.0:
        raise ValueError(f"correlation should be in [0, 1), found {correlation}")
    env = gym.make(env_id)
    out: dict[str, list[np.ndarray]] = {b: [] for b in BEHAVIOURS}
    try:
        low, high = env.action_space.low, env.action_space.high
        centre, half = (high + low) / 2, (high - low) / 2
        rng = np.random.default_rng(seed)
        for behaviour in BEHAVIOURS:
            for episode in range(episodes):
                env.reset(seed=seed + episode)
                noise = rng.uniform(-1.0, 1.0, size=low.shape)
                for _ in range(horizon):
                    u = rng.uniform(-1.0, 1.0, size=low.shape)
                    if behaviour == "random":
                        noise = u
                    else:
                        noise = correlation * noise + np.sqrt(1 - correlation**2) * u
                    action = np.clip(centre + half * noise, low, high).astype(np.float32)
                    obs, _, terminated, truncated, _ = env.step(action)
                    out[behaviour].append(np.asarray(obs, dtype=np.float64))
                    if terminated or truncated:
                        break
    finally:
        env.close()
    return {b: np.asarray(v) for b, v in out.items()}


def shipped_expert_states(env_id: str, episodes: int = 3, seed: int = 0) -> np.ndarray:
    """States of ``episodes`` seeded episodes of ``env_id``'s shipped expert."""
    from gym_trairl.analysis.abstraction import rollout_states
    from gym_trairl.experts import load_expert

    states, _ = rollout_states(env_id, load_expert(env_id), episodes=episodes, seed=seed)
    return states


def _summary(r: np.ndarray) -> dict:
    return {
        "mean": float(np.mean(r)),
        "min": float(np.min(r)),
        "p05": float(np.quantile(r, 0.05)),
        "p95": float(np.quantile(r, 0.95)),
        "max": float(np.max(r)),
    }


def check_transfer(
    reward,
    target: str,
    *,
    episodes: int = 10,
    horizon: int = 200,
    sample_size: int = 1000,
    critic_steps: int = 1000,
    threshold: float = DEFAULT_THRESHOLD,
    seed: int = 0,
    expert_states: Mapping[str, np.ndarray] | None = None,
    explore: Callable[[str], dict[str, np.ndarray]] | None = None,
) -> dict:
    """Measure whether ``reward`` (a :class:`RewardModel` or a path) is likely to transfer
    to ``target``; returns a JSON-ready dict with ``verdict`` (``"likely"`` or
    ``"unlikely"``) and every figure behind it.

    Args:
        reward: the learned reward.
        target: the target task's env ID (its observations must fit the reward).
        episodes, horizon: each exploration behaviour's episodes per task and their length.
        sample_size: rows per set for the exact W1.
        critic_steps: updates of the WGAN critic estimate.
        threshold: the verdict's bound on ``w1_ratio``.
        seed: seeds the rollouts, the samples and the critic.
        expert_states: source ID -> expert states, used only when the reward file holds no
            expert sample (default: rolled out from the shipped source experts).
        explore: env ID -> ``{behaviour: states}`` (default :func:`exploration_states`);
            lets a caller reuse rollouts across rewards.
    """
    import gymnasium as gym

    model = as_reward_model(reward)
    if threshold <= 0:
        raise ValueError(f"threshold should be positive, found {threshold}")
    env = gym.make(target)
    try:
        model.check_observation_space(env.observation_space, where=target)
    finally:
        env.close()
    sources = model.source_env_ids
    if not sources:
        raise ValueError("the reward file names no source tasks (config 'source_env_ids')")
    explore = explore or (
        lambda env_id: exploration_states(env_id, episodes=episodes, horizon=horizon, seed=seed)
    )
    sample = model.expert_sample
    if sample is not None:
        expert_z = np.concatenate([sample[t]["abstract"] for t in sample])
        expert_r = np.concatenate([sample[t]["reward"] for t in sample])
        expert_from = "the reward file's expert sample"
    else:
        states = dict(expert_states or {})
        for env_id in sources:
            if env_id not in states:
                states[env_id] = shipped_expert_states(env_id, seed=seed)
        expert = np.concatenate([np.asarray(states[e]) for e in sources])
        expert_z, expert_r = model.abstract_state(expert), np.asarray(model(expert))
        expert_from = "rollouts of the shipped source experts (the file holds no sample)"

    def measure(env_id: str) -> dict:
        x = np.concatenate(list(explore(env_id).values()))
        z = model.abstract_state(x)
        return {
            "states": len(x),
            "w1_exact": exact_w1(z, expert_z, sample_size, seed),
            "w1_critic": critic_w1(expert_z, z, steps=critic_steps, seed=seed),
            "reward": _summary(np.asarray(model(x))),
        }

    per_source = {env_id: measure(env_id) for env_id in sources}
    tgt = measure(target)
    out: dict = {
        "target": target,
        "sources": sources,
        "expert_sample": {"from": expert_from, "rows": len(expert_z)},
        "exploration": {"behaviours": list(BEHAVIOURS), "episodes": episodes, "horizon": horizon},
        "target_measures": tgt,
        "source_measures": per_source,
        "expert_reward": _summary(expert_r),
        "sample_size": sample_size,
        "critic_steps": critic_steps,
        "distance": "euclidean in the abstract space",
        "threshold": threshold,
        "seed": seed,
    }
    for kind in ("exact", "critic"):
        yardstick = float(np.mean([m[f"w1_{kind}"] for m in per_source.values()]))
        out[f"w1_ratio_{kind}"] = tgt[f"w1_{kind}"] / max(yardstick, 1e-12)
    out["w1_ratio"] = out["w1_ratio_exact"]
    source_mean = float(np.mean([m["reward"]["mean"] for m in per_source.values()]))
    gap = out["expert_reward"]["mean"] - source_mean
    out["reward_gap_ratio"] = (
        (out["expert_reward"]["mean"] - tgt["reward"]["mean"]) / gap if abs(gap) > 1e-12 else None
    )
    out["verdict"] = "likely" if out["w1_ratio"] <= threshold else "unlikely"
    return out


def report(result: dict) -> str:
    """A few lines a person reads: the verdict and the figures behind it."""
    t, s = result["target_measures"], result["source_measures"]
    lines = [
        f"trairl check: {result['target']} with a reward of {', '.join(result['sources'])}",
        f"  verdict: {result['verdict'].upper()} to transfer "
        f"(w1_ratio {result['w1_ratio']:.2f} {'<=' if result['verdict'] == 'likely' else '>'} "
        f"threshold {result['threshold']:.2f})",
        f"  W1 to the source experts in z (exact / critic): target {t['w1_exact']:.3f} / "
        f"{t['w1_critic']:.3f}; "
        + "; ".join(f"{e} {m['w1_exact']:.3f} / {m['w1_critic']:.3f}" for e, m in s.items()),
        f"  w1_ratio exact {result['w1_ratio_exact']:.2f}, critic {result['w1_ratio_critic']:.2f}",
        f"  reward mean: experts {result['expert_reward']['mean']:.3f}, target exploration "
        f"{t['reward']['mean']:.3f} (5-95% {t['reward']['p05']:.3f}..{t['reward']['p95']:.3f}), "
        + ", ".join(f"{e} {m['reward']['mean']:.3f}" for e, m in s.items()),
    ]
    if result["reward_gap_ratio"] is not None:
        lines.append(f"  reward_gap_ratio {result['reward_gap_ratio']:.2f}")
    lines.append(f"  expert states: {result['expert_sample']['from']}")
    return "\n".join(lines)
