"""The reference table of the shipped experts, from the package's manifest.

``trairl expert table [--domain HalfCheetah|Ant|Assistive]`` prints it;
docs/locomotion_experts.md and docs/assistive_experts.md include its output.
"""

from __future__ import annotations

from gym_trairl.experts import load_manifest
from gym_trairl.experts.presets import domain_of


def train_command(env_id: str, entry: dict) -> str:
    """The ``trairl expert train`` command that trains a manifest entry's expert again."""
    parts = [f"trairl expert train {env_id} --preset {entry['preset']}"]
    if entry.get("seed"):
        parts.append(f"--seed {entry['seed']}")
    overrides = entry.get("hyperparameter_overrides") or {}
    if overrides:
        parts.append("--hyperparams " + " ".join(f"{k}={v}" for k, v in overrides.items()))
    chosen = entry.get("selected_on_validation")
    if chosen:
        parts.append(
            f"--timesteps {chosen['run_env_steps']} --validation-episodes {chosen['episodes']}"
        )
    else:
        parts.append(f"--timesteps {entry['env_steps']}")
    return " ".join(parts)


def expert_table(domain: str | None = None) -> list[str]:
    """The Markdown rows of the shipped experts' reference table (``trairl expert table``):
    one per expert in the manifest (of ``domain`` only, if given), with its algorithm,
    preset, overrides, steps, seed, return, the bar and whether it is met, and the command
    that trains it again."""
    manifest = load_manifest()
    header = "| task | algorithm, preset | overrides | steps | seed | return (25 episodes) | bar |"
    lines = [header + " meets | command |", "|---|---|---|---:|---:|---:|---:|---|---|"]
    for env_id, e in sorted(manifest.items()):
        if domain is not None and domain_of(env_id) != domain:
            continue
        overrides = ", ".join(
            f"`{k}={v}`" for k, v in (e.get("hyperparameter_overrides") or {}).items()
        )
        steps = f"{e['env_steps']:,}"
        chosen = e.get("selected_on_validation")
        if chosen:
            steps += (
                f" (best of {chosen['checkpoints_compared']} checkpoints of "
                f"{chosen['run_env_steps']:,} on {chosen['episodes']} validation episodes)"
            )
        ret = f"{e['return_mean']:,.1f} ± {e['return_std']:,.1f}"
        if e.get("goal_share") is not None:
            ret += f", goal {100 * e['goal_share']:.0f}%"
            bar = "goal 80%"
        else:
            bar = f"{0.8 * e['paper_return']:,.0f}"
        meets = "yes" if e["meets_quality_bar"] else "no"
        lines.append(
            f"| `{env_id}` | {e['algorithm']} `{e['preset']}` | {overrides} | {steps} | "
            f"{e.get('seed', 0)} | {ret} | {bar} | {meets} | `{train_command(env_id, e)}` |"
        )
    return lines
