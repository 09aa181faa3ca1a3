"""``trairl analyze ...``: the abstraction analyses as commands writing JSON, Markdown and PNG.

    trairl analyze sensitivity REWARD [--env ENV ...] [--episodes 3] [--name NAME]
    trairl analyze w1 REWARD --tasks ENV [ENV ...] [--pairs A:B ...] [--sample 1000]
    trairl analyze pearson REWARD --target ENV [--policy FILE ...] [--episodes 5]
    trairl analyze tsne REWARD --tasks ENV [ENV ...] [--per-set 500] [--perplexity 30]
    trairl analyze ladder REWARD [REWARD ...] --task ENV [--episodes 2]
    trairl analyze ant-reward REWARD [REWARD ...] [--task ENV ...]
    trairl analyze assistive-reward REWARD [REWARD ...] [--source ENV] [--target ENV]
        [--policy NAME=FILE ...]
    trairl analyze flip REWARD [REWARD ...] [--task ENV ...]
    trairl analyze episode-ends ENV [--policy FILE_OR_RUN_DIR] [--episodes 25]

The first four analyse one reward's abstraction; the probes after them
(:mod:`gym_trairl.analysis.probes`) compare what several rewards pay, and where.

Each writes ``<out-dir>/<name>.{json,md,png}`` (default out-dir
``benchmarks/results/analysis``) with the command line that made it, the machine and the
commit. States come from seeded rollouts of the shipped experts (and of random actions, or
of the given policies); target experts are rolled out for analysis only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gym_trairl.analysis import probes
from gym_trairl.analysis.abstraction import reward_correlation, rollout_states, w1_table
from gym_trairl.analysis.latent_sensitivity import sensitivity_profile
from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
from gym_trairl.provenance import machine, machine_line
from gym_trairl.rewards import RewardModel

DEFAULT_OUT = Path("benchmarks/results/analysis")


def observation_names(env_id: str, size: int) -> list[str]:
    """The observation dimensions' names of a HalfCheetah or Ant task, else ``dim i``."""
    from gym_trairl.envs.ant import ANT_OBSERVATION_NAMES
    from gym_trairl.envs.half_cheetah import HALF_CHEETAH_OBSERVATION_NAMES

    for prefix, names in (
        ("TraIRLHalfCheetah", HALF_CHEETAH_OBSERVATION_NAMES),
        ("TraIRLAnt", ANT_OBSERVATION_NAMES),
    ):
        if env_id.startswith(prefix) and len(names) == size:
            return list(names)
    return [f"dim {i}" for i in range(size)]


def _expert(env_id: str):
    from gym_trairl.experts import load_expert

    return load_expert(env_id)


def _write(args, name: str, data: dict, markdown: str, figure) -> list[Path]:
    """``<out_dir>/<name>.{json,md,png}``, each atomically, with the command and machine."""
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    m = machine()
    data = {**data, "command": getattr(args, "command_line", ""), "machine": m}
    footer = f"\n`{data['command']}`\n\n{machine_line(m)}\n"
    paths = [out_dir / f"{name}.json", out_dir / f"{name}.md", out_dir / f"{name}.png"]
    write_json_atomic(paths[0], data)
    write_bytes_atomic(paths[1], (markdown + footer).encode())
    if figure is None:
        return paths[:2]
    import io

    buf = io.BytesIO()
    figure.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    write_bytes_atomic(paths[2], buf.getvalue())
    return paths


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# -- sensitivity ---------------------------------------------------------------------------------
def sensitivity(args) -> dict:
    model = RewardModel.load(args.reward)
    envs = args.env or model.source_env_ids
    if not envs:
        raise ValueError(f"{args.reward} names no source tasks: give --env")
    states = np.concatenate(
        [rollout_states(e, _expert(e), args.episodes, args.seed)[0] for e in envs]
    )
    eps = args.eps
    if args.relative:  # eps in units of each dimension's std (the reward's normalization)
        eps = args.eps * model.tensors.get("obs_norm.std", np.ones(model.observation_size))
    profile = sensitivity_profile(model, states, eps)
    names = observation_names(envs[0], model.observation_size)
    order = np.argsort(profile)
    data = {
        "reward": str(args.reward),
        "states": {"tasks": envs, "policy": "shipped experts", "episodes": args.episodes},
        "eps": args.eps,
        "eps_unit": "expert std of each dimension" if args.relative else "observation units",
        "similarity": profile.tolist(),
        "names": names,
        "most_sensitive": [int(i) for i in order[:3]],
    }
    rows = "\n".join(f"| {i} | {names[i]} | {profile[i]:.4f} |" for i in range(len(profile)))
    top = ", ".join(f"{i} ({names[i]})" for i in order[:3])
    md = (
        f"# Abstraction sensitivity (Algorithm 3): `{args.reward}`\n\n"
        f"Mean cosine similarity of phi(s + eps e_d) and phi(s - eps e_d), eps = {args.eps} "
        f"{'expert stds' if args.relative else '(observation units)'}, over "
        f"{len(states):,} states of the shipped experts of {', '.join(envs)} "
        f"({args.episodes} episodes each). Low = the abstraction is sensitive to d.\n\n"
        f"Most sensitive: {top}.\n\n| d | dimension | similarity |\n|---|---|---:|\n{rows}\n"
    )
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 0.28 * len(profile) + 1))
    ax.barh(range(len(profile)), 1.0 - profile, color="tab:blue")
    ax.set_yticks(range(len(profile)), [f"{i}: {n}" for i, n in enumerate(names)], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("1 - cosine similarity (higher = more sensitive)")
    ax.set_title(f"Algorithm 3 sensitivity, eps = {args.eps}")
    _write(args, args.name or f"sensitivity-{Path(args.reward).stem}", data, md, fig)
    plt.close(fig)
    return data


# -- W1 ------------------------------------------------------------------------------------------
def w1(args) -> dict:
    model = RewardModel.load(args.reward)
    tasks = list(args.tasks)
    pairs = [tuple(p.split(":")) for p in args.pairs] if args.pairs else None
    if pairs is None:
        sources = [t for t in tasks if t in model.source_env_ids]
        others = [t for t in tasks if t not in sources]
        pairs = [(a, b) for i, a in enumerate(sources) for b in sources[i + 1 :]]
        pairs += [(s, t) for s in sources for t in others]
    for pair in pairs:
        if len(pair) != 2 or any(t not in tasks for t in pair):
            raise ValueError(f"--pairs should be A:B with A and B among --tasks, found {pair}")
    expert = {t: rollout_states(t, _expert(t), args.episodes, args.seed)[0] for t in tasks}
    random = {t: rollout_states(t, None, args.episodes, args.seed)[0] for t in tasks}
    table = w1_table(model, expert, random, pairs, args.sample, args.critic_steps, args.seed)
    data = {"reward": str(args.reward), "tasks": tasks, "episodes": args.episodes, **table}
    lines = []
    for row in table["pairs"]:
        a, b = (t.removeprefix("TraIRL").removesuffix("-v0") for t in row["tasks"])
        ab, gr = row["abstract"], row["ground"]
        lines.append(
            f"| {a} vs {b} | {ab['exact']:.3f} | {ab['exact_normalized']:.3f} | "
            f"{ab['critic_normalized']:.3f} | {gr['exact']:.3f} | {gr['exact_normalized']:.3f} | "
            f"{gr['critic_normalized']:.3f} |"
        )
    md = (
        f"# W1 between expert state densities: `{args.reward}`\n\n"
        f"Abstract space: the reward's mu_phi; ground space: the normalized observation (same "
        f"normalization). Exact: optimal transport on {table['sample_size']} states per side "
        f"(Euclidean). Critic: a WGAN-GP critic trained {args.critic_steps} steps on the two "
        f"sets. Normalized: divided by the space's mean W1 (exact) of each task's expert against "
        f"random actions (abstract {table['scale']['abstract']:.3f}, ground "
        f"{table['scale']['ground']:.3f}). States: {args.episodes} episodes of each shipped "
        "expert; target experts are rolled out here for this analysis only.\n\n"
        "| pair | abstract W1 | abstract, normalized | abstract critic, normalized | "
        "ground W1 | ground, normalized | ground critic, normalized |\n"
        "|---|---:|---:|---:|---:|---:|---:|\n" + "\n".join(lines) + "\n"
    )
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(lines) + 1.5))
    y = np.arange(len(table["pairs"]))
    for k, (space, color) in enumerate((("abstract", "tab:blue"), ("ground", "tab:gray"))):
        vals = [r[space]["exact_normalized"] for r in table["pairs"]]
        ax.barh(y + 0.4 * k, vals, height=0.4, color=color, label=space)
    labels = [
        " vs ".join(t.removeprefix("TraIRL").removesuffix("-v0") for t in r["tasks"])
        for r in table["pairs"]
    ]
    ax.set_yticks(y + 0.2, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("W1 / W1(expert, random) in the same space")
    ax.legend()
    _write(args, args.name or f"w1-{Path(args.reward).stem}", data, md, fig)
    plt.close(fig)
    return data


# -- Pearson r -----------------------------------------------------------------------------------
def pearson(args) -> dict:
    from gym_trairl.render import load_policy

    model = RewardModel.load(args.reward)
    policies = {"expert": _expert(args.target)}
    for spec in args.policy or []:
        policy, label = load_policy(spec, args.target)
        policies[label] = policy
    rows, states, rewards = {}, [], []
    for name, policy in policies.items():
        s, r = rollout_states(args.target, policy, args.episodes, args.seed)
        rows[name] = reward_correlation(model, s, r)
        states.append(s)
        rewards.append(r)
    rows["all of them"] = reward_correlation(model, np.concatenate(states), np.concatenate(rewards))
    data = {"reward": str(args.reward), "target": args.target, "episodes": args.episodes}
    data["correlation"] = rows
    lines = "\n".join(
        f"| {k} | {v['r']:.3f} | {v['p']:.2g} | {v['n']:,} |" for k, v in rows.items()
    )
    md = (
        f"# Learned vs true reward in `{args.target}`: `{args.reward}`\n\n"
        f"Pearson r between the learned reward r(s') and the env's true reward, per step, on "
        f"{args.episodes} episodes of each policy (the target's shipped expert is rolled out "
        "for this analysis only).\n\n| states of | r | p | steps |\n|---|---:|---:|---:|\n"
        f"{lines}\n"
    )
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    for (name, _), s, r in zip(policies.items(), states, rewards, strict=True):
        ax.scatter(r, model(s), s=2, alpha=0.3, label=name)
    ax.set_xlabel("true reward")
    ax.set_ylabel("learned reward")
    ax.set_title(f"r = {rows['all of them']['r']:.2f}")
    ax.legend(fontsize=7, markerscale=4)
    stem = Path(args.reward).stem
    _write(args, args.name or f"pearson-{stem}-{args.target}", data, md, fig)
    plt.close(fig)
    return data


# -- t-SNE ---------------------------------------------------------------------------------------
def tsne(args) -> dict:
    from gym_trairl.analysis.tsne import tsne_embeddings

    model = RewardModel.load(args.reward)
    tasks = list(args.tasks)
    expert = {t: rollout_states(t, _expert(t), args.episodes, args.seed)[0] for t in tasks}
    random = {t: rollout_states(t, None, args.episodes, args.seed)[0] for t in tasks}
    emb = tsne_embeddings(
        model, expert, random, per_set=args.per_set, perplexity=args.perplexity, seed=args.seed
    )
    short = {t: t.removeprefix("TraIRL").removesuffix("-v0") for t in tasks}
    sources = [t for t in tasks if t in model.source_env_ids]
    data = {
        "reward": str(args.reward),
        "tasks": tasks,
        "sources": sources,
        "episodes": args.episodes,
        "neighbour_mixing": emb["mixing"],
        **{k: emb[k] for k in ("per_set", "perplexity", "k", "seed", "rows")},
        # The embedding itself is the PNG; the JSON keeps the numbers and how many points.
        "points_per_task_and_kind": {
            f"{t} {kind}": int(np.sum((emb["task"] == t) & (emb["kind"] == kind)))
            for t in tasks
            for kind in ("expert", "other")
        },
    }
    mix = emb["mixing"]
    fmt = lambda v: "n/a" if v is None else f"{v:.2f}"  # noqa: E731
    md = (
        f"# t-SNE of abstract vs ground states: `{args.reward}`\n\n"
        f"Tasks: {', '.join(short[t] for t in tasks)} (sources of the reward: "
        f"{', '.join(short[t] for t in sources) or 'none of them'}). States: {args.episodes} "
        f"episodes of each task's shipped expert and of random actions, {args.per_set} drawn "
        f"from each set; t-SNE (scikit-learn, perplexity {args.perplexity}, PCA init, seed "
        f"{args.seed}) of mu_phi(s) and of the normalized observation. Target experts are "
        "rolled out here for this analysis only.\n\n"
        f"Neighbour mixing of the expert states ({emb['k']} nearest neighbours in each space, "
        "before the embedding; share of another task's experts over chance: 1 interleaved, "
        f"0 apart): abstract {fmt(mix['abstract'])}, ground {fmt(mix['ground'])}.\n"
    )
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    colors = plt.get_cmap("tab10")
    for ax, space in zip(axes, ("abstract", "ground"), strict=True):
        pts = emb["points"][space]
        for i, t in enumerate(tasks):
            for kind, marker, alpha in (("other", "x", 0.25), ("expert", "o", 0.5)):
                m = (emb["task"] == t) & (emb["kind"] == kind)
                label = f"{short[t]} {'expert' if kind == 'expert' else 'random'}"
                ax.scatter(*pts[m].T, s=4, marker=marker, alpha=alpha, color=colors(i), label=label)
        ax.set_title(f"{space} space (expert mixing {fmt(mix[space])})")
        ax.set_xticks([])
        ax.set_yticks([])
    axes[1].legend(fontsize=7, markerscale=3, loc="best")
    _write(args, args.name or f"tsne-{Path(args.reward).stem}", data, md, fig)
    plt.close(fig)
    return data


# -- the reward probes ---------------------------------------------------------------------------
def _probe(args, name: str, data: dict, markdown: str, figure=None) -> dict:
    _write(args, args.name or name, data, markdown, figure)
    print(markdown)
    return data


def ladder(args) -> dict:
    models = probes.load_rewards(args.rewards)
    data = probes.reward_ladder(models, args.task, args.episodes, args.seed)
    plt = _plt()
    fig = probes.ladder_figure(data, plt)
    _probe(args, f"reward-ladder-{args.task}", data, probes.ladder_markdown(data), fig)
    plt.close(fig)
    return data


def ant_reward(args) -> dict:
    data = probes.ant_reward_probe(probes.load_rewards(args.rewards), args.task, args.seed)
    return _probe(args, "ant-reward-probe", data, probes.ant_reward_markdown(data))


def assistive_reward(args) -> dict:
    policies = {}
    for item in args.policy:
        name, sep, file = item.partition("=")
        if not sep or not name or not file:
            raise ValueError(f"--policy: expected NAME=FILE, got {item!r}")
        policies[name] = file
    models = probes.load_rewards(args.rewards)
    data = probes.assistive_reward_probe(models, args.source, args.target, policies)
    return _probe(args, "assistive-reward-probe", data, probes.assistive_reward_markdown(data))


def flip(args) -> dict:
    models = probes.load_rewards(args.rewards)
    data = probes.flip_probe(models, args.task, args.episodes, args.seed)
    return _probe(args, "flip-probe", data, probes.flip_markdown(data))


def episode_ends(args) -> dict:
    from gym_trairl.experts import load_expert_or_checkpoint

    policy = load_expert_or_checkpoint(args.env_id, args.policy)
    data = probes.episode_ends(args.env_id, policy, args.episodes, args.seed)
    name = f"episode-ends-{args.env_id}"
    return _probe(args, name, data, probes.episode_ends_markdown(data))


def add_parser(sub) -> None:
    """Register ``trairl analyze`` and its commands on the CLI's subparsers."""
    analyze = sub.add_parser("analyze", help="analyses of a learned reward and its abstraction")
    asub = analyze.add_subparsers(dest="analysis", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("reward", help="a reward file")
        p.add_argument(
            "--episodes", type=int, default=3, help="expert episodes rolled out per task (3)"
        )
        p.add_argument("--seed", type=int, default=0, help="seed of the rollouts (0)")
        p.add_argument(
            "--out-dir",
            default=str(DEFAULT_OUT),
            help=f"where the .md, .json and .png go ({DEFAULT_OUT})",
        )
        p.add_argument("--name", default=None, help="file name stem of the outputs")

    p = asub.add_parser("sensitivity", help="Algorithm 3: which state dimensions phi keeps")
    common(p)
    p.add_argument("--env", nargs="+", default=None, help="tasks whose experts give the states")
    p.add_argument(
        "--eps", type=float, default=0.1, help="the perturbation epsilon of Algorithm 3 (0.1)"
    )
    p.add_argument(
        "--relative",
        action="store_true",
        help="eps in units of each dimension's expert std (default: observation units, as "
        "the paper's Algorithm 3)",
    )
    p.set_defaults(func=sensitivity)

    p = asub.add_parser("w1", help="W1 between expert densities, abstract vs ground space")
    common(p)
    p.add_argument(
        "--tasks", nargs="+", required=True, help="env IDs whose experts' states are compared"
    )
    p.add_argument(
        "--pairs",
        nargs="+",
        default=None,
        metavar="A:B",
        help="pairs of --tasks env IDs to compare (default: the reward's sources with each "
        "other and with every other task)",
    )
    p.add_argument("--sample", type=int, default=1000, help="states per side for exact OT")
    p.add_argument(
        "--critic-steps", type=int, default=2000, help="training steps of the W1 critic (2000)"
    )
    p.set_defaults(func=w1)

    p = asub.add_parser("pearson", help="Pearson r of the learned and the true reward")
    common(p)
    p.add_argument("--target", required=True, help="the env ID whose true reward is compared")
    p.add_argument(
        "--policy", nargs="+", default=None, help="policy files, transfer run dirs, or 'random'"
    )
    p.set_defaults(func=pearson)

    p = asub.add_parser("tsne", help="t-SNE of abstract vs ground states, by task and policy")
    common(p)
    p.add_argument(
        "--tasks", nargs="+", required=True, help="env IDs whose expert and random states are drawn"
    )
    p.add_argument("--per-set", type=int, default=500, help="states drawn from each set")
    p.add_argument("--perplexity", type=float, default=30.0, help="t-SNE's perplexity (30)")
    p.set_defaults(func=tsne)

    def outputs(p: argparse.ArgumentParser, seed: bool = True) -> None:
        if seed:
            p.add_argument("--seed", type=int, default=0, help="seed of the rollouts (0)")
        p.add_argument(
            "--out-dir",
            default=str(DEFAULT_OUT),
            help=f"where the .md and .json (and .png) go ({DEFAULT_OUT})",
        )
        p.add_argument("--name", default=None, help="file name stem of the outputs")

    p = asub.add_parser(
        "ladder", help="probe: rewards along a ladder of behaviours from random to expert"
    )
    p.add_argument("rewards", nargs="+", help="reward files")
    p.add_argument("--task", required=True, help="a task with a shipped expert")
    p.add_argument("--episodes", type=int, default=2, help="episodes per rung (2)")
    outputs(p)
    p.set_defaults(func=ladder)

    p = asub.add_parser(
        "ant-reward", help="probe: what Ant rewards pay for standing, flailing and walking"
    )
    p.add_argument("rewards", nargs="+", help="reward files")
    p.add_argument(
        "--task", nargs="+", default=None, help="Ant tasks probed (default: the sources)"
    )
    outputs(p)
    p.set_defaults(func=ant_reward)

    p = asub.add_parser(
        "assistive-reward", help="probe: where assistive rewards send the tool in a target"
    )
    p.add_argument("rewards", nargs="+", help="reward files")
    p.add_argument(
        "--source",
        default="TraIRLFeeding-Static-v0",
        help="the source whose expert's tool position is compared (%(default)s)",
    )
    p.add_argument(
        "--target", default="TraIRLScratchItch-Static-v0", help="the task probed (%(default)s)"
    )
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="also roll out this policy file in the target (a transfer's policy.safetensors)",
    )
    outputs(p, seed=False)
    p.set_defaults(func=assistive_reward)

    p = asub.add_parser("flip", help="probe: how HalfCheetah rewards rate an upside-down cheetah")
    p.add_argument("rewards", nargs="+", help="reward files")
    p.add_argument(
        "--task", nargs="+", default=None, help="HalfCheetah tasks (default: the sources)"
    )
    p.add_argument("--episodes", type=int, default=3, help="random actions' episodes (3)")
    outputs(p)
    p.set_defaults(func=flip)

    p = asub.add_parser("episode-ends", help="probe: how an Ant policy's episodes end")
    p.add_argument("env_id", help="a TraIRLAnt-* task ID")
    p.add_argument(
        "--policy", default=None, help="an expert file or run folder (default: the shipped one)"
    )
    p.add_argument("--episodes", type=int, default=25, help="episodes (25)")
    outputs(p)
    p.set_defaults(func=episode_ends)
