"""Five checks of the assistive task design, with the figures quoted in the env's comments.

    python scripts/assistive_diagnostics.py [--seeds 12] [--episodes 25] [--out FILE.json]
        [--checks reach tremor drinking start placement]

1. Reachability with a locked joint: for each task with a disabled joint, and for
   drinking also from the shared start pose (``HOME_QPOS``, elbow -2.356), the smallest
   tool-to-target distance the *other six* joints can reach kinematically (damped least
   squares from several restarts, collisions ignored, the cup kept upright for drinking),
   over seeded starts. A task is solvable only if that distance is well inside the goal
   radius (feeding 0.03 m, scratch itch and drinking 0.04 m).
2. Scratching under tremor: ``scripted_reach_action`` (which pushes straight at the itch)
   in ``TraIRLScratchItch-Tremor-v0``, the share of its steps near the itch (< 0.04 m)
   with the contact force above the 10 N limit, for the tremor noise as it is
   (Ornstein-Uhlenbeck), as white noise (a fresh draw per step)
   and without noise.
3. Drinking by the scripted controller: the share of episodes (seed 0 on) that reach the
   goal, for each drinking task, with ``scripted_reach_action`` aiming 3 cm in front of the
   mouth (as it does) and aiming at the mouth itself.
4. The drinking start: the mouth's position minus the cup rim's (observation 21-23) over
   20 seeded resets of ``TraIRLDrinking-Static-v0``, mean and range per axis (the person
   faces -x; negative z: the rim starts above the mouth).
5. Reaching where ``-v2`` places the robot: for every ``-v2`` task, and for Feeding-Static
   also at 1.5x its width, the share of ``--seeds`` seeded episodes in which
   ``scripted_reach_action`` brings the tool tip within the goal radius of the target
   (``PLACEMENT_NOISE_V2``'s comment).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import gym_trairl
from gym_trairl.envs import assistive
from gym_trairl.envs.assistive import TraIRLAssistiveEnv, dls_joint_step, scripted_reach_action


def _ik_distance(env: TraIRLAssistiveEnv, start: np.ndarray, rng, restarts: int = 6) -> float:
    """Smallest kinematic tool-to-target distance with ``env``'s disabled joints held at
    their values in ``start`` (drinking: among poses with the cup within 0.2 rad of upright)."""
    m, d = env.model, env.data
    lo, hi = env._default_range[:, 0], env._default_range[:, 1]
    target = d.site_xpos[env._target_site].copy()
    locked = list(env.disabled_joints)
    best = np.inf
    for restart in range(restarts):
        q = start.copy() if restart == 0 else np.clip(start + rng.uniform(-0.4, 0.4, 7), lo, hi)
        q[locked] = start[locked]
        for _ in range(150):
            d.qpos[env._qpos_idx] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            dq = dls_joint_step(env, target - d.site_xpos[env._tip], damping=0.1)
            q = np.clip(q + 0.5 * dq, lo, hi)
        if env.task != "drinking" or env._tilt() < 0.2:
            best = min(best, float(np.linalg.norm(target - d.site_xpos[env._tip])))
    return best


def reachability(seeds: int) -> list[dict]:
    cases = [
        ("TraIRLFeeding-StaticWristDisabled-v0", None),
        ("TraIRLScratchItch-StaticWristDisabled-v0", None),
        ("TraIRLDrinking-StaticElbowDisabled-v0", None),
        ("TraIRLDrinking-StaticElbowDisabled-v0", "HOME_QPOS (one start pose for all tasks)"),
    ]
    rows = []
    for env_id, old_home in cases:
        saved = assistive.TASK_HOME_QPOS.copy()
        if old_home:
            assistive.TASK_HOME_QPOS.pop("drinking")
        try:
            env = gym.make(env_id).unwrapped
            rng = np.random.default_rng(0)
            dists = []
            for seed in range(seeds):
                env.reset(seed=seed)
                start = env.data.qpos[env._qpos_idx].copy()
                dists.append(_ik_distance(env, start, rng))
            env.close()
        finally:
            assistive.TASK_HOME_QPOS.clear()
            assistive.TASK_HOME_QPOS.update(saved)
        rows.append(
            {
                "env_id": env_id,
                "start": old_home or "current",
                "median_m": float(np.median(dists)),
                "worst_m": float(np.max(dists)),
            }
        )
    return rows


def tremor_forces(seeds: int) -> list[dict]:
    rows = []
    for noise in ("ornstein-uhlenbeck", "white", "none"):
        env = gym.make("TraIRLScratchItch-Tremor-v0")
        base = env.unwrapped
        if noise == "white":
            base._advance_noise = lambda b=base: setattr(
                b, "_noise", b.np_random.normal(0.0, assistive.TREMOR_NOISE, 3)
            )
        elif noise == "none":
            base._advance_noise = lambda b=base: setattr(b, "_noise", np.zeros(3))
        near = over = 0
        for seed in range(seeds):
            obs, _ = env.reset(seed=100 + seed)
            if noise == "none":
                base._noise = np.zeros(3)
            for _ in range(200):
                obs, _, _, _, info = env.step(scripted_reach_action(base, obs))
                if info["distance"] < assistive.ITCH_RADIUS:
                    near += 1
                    over += info["force"] > assistive.SCRATCH_FORCE_RANGE[1]
        env.close()
        rows.append(
            {"noise": noise, "steps_near_itch": near, "share_above_10N": over / max(near, 1)}
        )
    return rows


def scripted_drinking(episodes: int) -> list[dict]:
    from gym_trairl.evaluation import evaluate

    rows, saved = [], assistive.DRINK_APPROACH
    for env_id in [i for i in gym_trairl.ENV_IDS if i.startswith("TraIRLDrinking-")]:
        row = {"env_id": env_id}
        for name, approach in (("in_front", saved), ("at_mouth", np.zeros(3))):
            assistive.DRINK_APPROACH = approach
            try:
                env = gym.make(env_id)
                result = evaluate(
                    env, lambda obs, e=env: scripted_reach_action(e.unwrapped, obs), episodes
                )
                env.close()
            finally:
                assistive.DRINK_APPROACH = saved
            row[name] = result.goal_share
        rows.append(row)
    return rows


def drinking_start(starts: int = 20) -> dict:
    env = gym.make("TraIRLDrinking-Static-v0")
    rel = np.array([env.reset(seed=seed)[0][21:24] for seed in range(starts)])
    env.close()
    return {"starts": starts, "mean_m": rel.mean(0).tolist(), "min_m": rel.min(0).tolist(),
            "max_m": rel.max(0).tolist()}  # fmt: skip


#: The goal radius of each task's distance condition (the class docstring's rewards).
GOAL_RADIUS = {"feeding": assistive.MOUTH_RADIUS, "scratch_itch": assistive.ITCH_RADIUS}


def placed_reach(seeds: int) -> list[dict]:
    widths = [(i, None) for i in gym_trairl.ENV_IDS if i.endswith("-v2")]
    wider = tuple(1.5 * w for w in assistive.PLACEMENT_NOISE_V2["feeding"])
    widths.append(("TraIRLFeeding-Static-v2", wider))
    rows = []
    for env_id, width in widths:
        env = gym.make(env_id) if width is None else gym.make(env_id, placement_noise=width)
        radius = GOAL_RADIUS[env.unwrapped.task]
        reached = 0
        for seed in range(seeds):
            obs, _ = env.reset(seed=seed)
            closest = np.inf
            for _ in range(assistive.EPISODE_STEPS):
                obs, _, _, _, info = env.step(scripted_reach_action(env.unwrapped, obs))
                closest = min(closest, info["distance"])
            reached += closest < radius
        width = env.unwrapped.placement_noise.tolist()
        env.close()
        rows.append({"env_id": env_id, "width_m": width, "reached": reached, "seeds": seeds})
    return rows


CHECKS = ("reach", "tremor", "drinking", "start", "placement")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--episodes", type=int, default=25, help="per scripted drinking task")
    parser.add_argument("--out", type=Path, default=None, help="also write the results as JSON")
    parser.add_argument("--checks", nargs="+", choices=CHECKS, default=CHECKS)
    args = parser.parse_args()
    results = {}
    if "reach" in args.checks:
        results["reachability"] = reach = reachability(args.seeds)
        print("| task | start | median distance (m) | worst (m) |\n|---|---|---:|---:|")
        for r in reach:
            print(f"| {r['env_id']} | {r['start']} | {r['median_m']:.3f} | {r['worst_m']:.3f} |")
    if "tremor" in args.checks:
        results["tremor_forces"] = forces = tremor_forces(args.seeds)
        print("\n| tremor noise | steps near the itch | share above 10 N |\n|---|---:|---:|")
        for r in forces:
            print(f"| {r['noise']} | {r['steps_near_itch']} | {r['share_above_10N']:.1%} |")
    if "drinking" in args.checks:
        results["scripted_drinking"] = drinking = scripted_drinking(args.episodes)
        print(
            f"\n| drinking task | goal share, aimed in front ({args.episodes} episodes) | aimed "
            "at the mouth |\n|---|---:|---:|"
        )
        for r in drinking:
            print(f"| {r['env_id']} | {r['in_front']:.0%} | {r['at_mouth']:.0%} |")
    if "start" in args.checks:
        results["drinking_start"] = start = drinking_start()
        print(f"\nDrinking start, mouth minus cup rim over {start['starts']} seeded resets (m):")
        for key in ("mean_m", "min_m", "max_m"):
            print(f"  {key[:-2]:>4}: " + " ".join(f"{v:+.3f}" for v in start[key]))
    if "placement" in args.checks:
        results["placed_reach"] = placed = placed_reach(args.seeds)
        print("\n| task | placement width (m) | scripted reach within the goal radius |")
        print("|---|---|---:|")
        for r in placed:
            width = ", ".join(f"{w:.2f}" for w in r["width_m"])
            print(f"| {r['env_id']} | {width} | {r['reached']} of {r['seeds']} |")
    if args.out:
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(json.dumps(results, indent=2))
        tmp.replace(args.out)


if __name__ == "__main__":
    main()
