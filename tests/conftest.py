"""Shared fixtures: small, deterministic reward files built from torch modules; script loader."""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

# Offscreen rendering (the render tests), set before anything imports mujoco; `make test`
# sets the same.
os.environ.setdefault("MUJOCO_GL", "egl")
# JAX's compilation cache on disk, for every test process and the processes they start: a
# network shape compiled once (seconds) is loaded from it afterwards, here and in the next
# run. Keyed by the program, JAX's version and its flags.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(tempfile.gettempdir(), f"gym_trairl-tests-jax-cache-{os.getuid()}"),
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")


#: Tests that take tens of seconds: they start first under pytest-xdist (``make test``).
SLOW = pytest.mark.slow


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist reads the groups
def pytest_collection_modifyitems(config, items):
    """For ``make test`` (pytest-xdist, ``--dist loadgroup``): the tests that share the
    runner's smoke suite (the ``smoke_run`` fixture, built once per worker) run on one
    worker, and they and the tests marked slow start first, so that the other workers fill
    in around them instead of waiting at the end."""
    for item in items:
        # The Ray tests share one local Ray instance (local_ray), on the smoke run's worker.
        if "smoke_run" in item.fixturenames or "local_ray" in item.fixturenames:
            item.add_marker(pytest.mark.xdist_group("smoke-run"))
    items.sort(
        key=lambda item: (
            0 if "smoke_run" in item.fixturenames or item.get_closest_marker("slow") else 1
        )
    )


@pytest.fixture(scope="session")
def local_ray():
    """A local Ray instance of two CPUs, started once for the tests that need one."""
    ray = pytest.importorskip("ray")
    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def load_script(name: str):
    """Import ``scripts/<name>.py`` (the scripts are not part of the package) as a module."""
    path = Path(__file__).parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_benchmark(name: str):
    """Import ``benchmarks/<name>.py`` as a module, with ``benchmarks/`` on ``sys.path`` as
    the scripts have it (so that they, and the runner's worker processes, import each other)."""
    import importlib
    import sys

    benchmarks = str(Path(__file__).parents[1] / "benchmarks")
    if benchmarks not in sys.path:
        sys.path.insert(0, benchmarks)
    return importlib.import_module(name)


def make_reward_model(obs_size: int = 17, latent: int = 10, output: str = "tanh", seed: int = 0):
    """A paper-sized reward (encoder [32, 32, 32], reward [16, 16]) with random weights."""
    import torch

    from gym_trairl.irl.abstraction import Encoder
    from gym_trairl.irl.networks import RewardNet, to_reward_model

    torch.manual_seed(seed)
    encoder = Encoder(obs_size, latent)
    reward = RewardNet(latent, output=output, clip=0.05)
    rng = np.random.default_rng(seed)
    mean, std = rng.normal(size=obs_size), rng.uniform(0.5, 2.0, size=obs_size)
    model = to_reward_model(
        encoder,
        reward,
        mean,
        std,
        source_env_ids=["TraIRLHalfCheetah-RearDisabled-v0", "TraIRLHalfCheetah-FrontDisabled-v0"],
        training={"preset": "test"},
    )
    return model, encoder, reward


@pytest.fixture(scope="session")
def cheetah_reward_file(tmp_path_factory):
    model, _, _ = make_reward_model()
    path = tmp_path_factory.mktemp("reward") / "cheetah.safetensors"
    model.save(path)
    return path
