"""Record episodes of a policy offscreen, as a GIF or an MP4 (``trairl render``).

MuJoCo renders without a display when ``MUJOCO_GL=egl`` (or ``osmesa``) is set before
``mujoco`` is imported; the ``trairl`` command sets ``egl`` when nothing is set. GIFs are
written with Pillow, MP4s with imageio and its ffmpeg binary (``pip install
'gym_trairl[render]'``). The file is written to a temporary name, then renamed.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

Policy = Callable[[np.ndarray], np.ndarray]


def load_policy(spec: str | os.PathLike | None, env_id: str) -> tuple[Policy | None, str]:
    """A policy and its label from ``spec``: ``None`` or ``"random"`` (random actions),
    ``"expert"`` (the
    shipped expert of ``env_id``), a policy file (``.safetensors``, e.g. a transfer's
    ``policy.safetensors``), or a transfer run folder holding ``policy.safetensors``."""
    from gym_trairl.experts import load_expert

    if spec is None or str(spec) == "random":
        return None, "random"
    if str(spec) == "expert":
        return load_expert(env_id), "expert"
    path = Path(spec)
    if path.is_dir():
        path = path / "policy.safetensors"
    if not path.exists():
        raise FileNotFoundError(
            f"no policy at {path}: expected a policy file or a transfer run folder holding "
            "policy.safetensors"
        )
    return load_expert(path), str(spec)


def record(
    env_id: str,
    policy: Policy | None,
    out: str | os.PathLike,
    episodes: int = 1,
    max_steps: int | None = None,
    seed: int = 0,
    fps: int | None = None,
    width: int = 480,
    height: int = 320,
    every: int = 1,
) -> dict:
    """Roll ``policy`` out for ``episodes`` seeded episodes and write the frames to ``out``.

    Args:
        env_id: the task.
        policy: ``observation -> action``; ``None`` samples random actions.
        out: a ``.gif`` or ``.mp4`` path.
        episodes: episodes recorded one after the other.
        max_steps: steps per episode at most (``None``: the episode's own length).
        seed: episode ``i`` resets with ``seed + i``.
        fps: frames per second of the file (default: the env's, divided by ``every``).
        width, height: frame size in pixels.
        every: keep every ``every``-th frame (smaller files).

    Returns:
        ``{"returns": [...], "lengths": [...], "frames": n, "file": path}``; the returns
        are the env's true reward.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"the output should end in .gif or .mp4, found {out.name!r}")
    if episodes < 1 or every < 1:
        raise ValueError(f"episodes and every must be positive, got {episodes} and {every}")
    env = gym.make(env_id, render_mode="rgb_array", width=width, height=height)
    if _has_camera(env, "track"):  # a locomotion model's camera that follows the body
        env.close()
        env = gym.make(
            env_id, render_mode="rgb_array", width=width, height=height, camera_name="track"
        )
    env.action_space.seed(seed)
    frames, returns, lengths = [], [], []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            frames.append(env.render())
            total, steps, done = 0.0, 0, False
            while not done and (max_steps is None or steps < max_steps):
                action = env.action_space.sample() if policy is None else policy(obs)
                obs, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                steps += 1
                done = terminated or truncated
                if steps % every == 0:
                    frames.append(env.render())
            returns.append(total)
            lengths.append(steps)
        rate = fps or max(1, round(env.metadata.get("render_fps", 30) / every))
    finally:
        env.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{suffix}")
    try:
        _write(tmp, frames, rate)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return {"returns": returns, "lengths": lengths, "frames": len(frames), "file": str(out)}


def _has_camera(env: gym.Env, name: str) -> bool:
    model = getattr(env.unwrapped, "model", None)
    if model is None:
        return False
    import mujoco

    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) >= 0


def _write(path: Path, frames: list[np.ndarray], fps: int) -> None:
    if path.suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
        images[0].save(
            path,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),
            loop=0,
        )
        return
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio needs for MP4)
    except ImportError as error:
        raise ImportError(
            "writing an MP4 needs imageio and imageio-ffmpeg: pip install 'gym_trairl[render]' "
            "(or write a .gif)"
        ) from error
    with imageio.get_writer(path, format="FFMPEG", fps=fps, macro_block_size=1) as writer:
        for frame in frames:
            writer.append_data(np.asarray(frame, dtype=np.uint8))
