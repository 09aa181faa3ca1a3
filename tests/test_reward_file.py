"""The reward file: numpy forward equals torch, round trips, metadata, and strict loading."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file

import gym_trairl
import gym_trairl.rewards.model
from gym_trairl.irl.networks import to_reward_model
from gym_trairl.rewards import REWARD_FORMAT_VERSION, RewardModel
from tests.conftest import make_reward_model

KERNEL_BUILT = gym_trairl.rewards.model._reward_kernel is not None


@pytest.fixture(params=["c", "numpy"])
def backend(request, monkeypatch):
    """Each test using it runs twice: with the compiled kernel and with numpy (for models
    built inside the test)."""
    if request.param == "c" and not KERNEL_BUILT:
        pytest.skip("the compiled reward kernel is not built (no C compiler at install)")
    monkeypatch.setenv("GYM_TRAIRL_REWARD_BACKEND", request.param)
    return request.param


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler on this machine")
def test_the_compiled_kernel_is_built_where_a_compiler_is():
    model, _, _ = make_reward_model()
    assert KERNEL_BUILT and model.backend == "c"


@pytest.mark.parametrize("output", ["tanh", "clip", "identity"])
def test_numpy_forward_equals_the_torch_modules(output, backend):
    model, encoder, reward = make_reward_model(output=output)
    assert model.backend == backend
    obs = np.random.default_rng(1).normal(scale=3.0, size=(256, 17))
    with torch.no_grad():
        mean, std = model.tensors["obs_norm.mean"], model.tensors["obs_norm.std"]
        z, _ = encoder(torch.as_tensor((obs - mean) / std, dtype=torch.float32))
        expected = reward(z).numpy()
    np.testing.assert_allclose(model(obs), expected, atol=1e-5)
    np.testing.assert_allclose([model(o) for o in obs[:20]], expected[:20], atol=1e-5)
    np.testing.assert_allclose(model.abstract_state(obs), z.numpy(), atol=1e-5)


@pytest.mark.parametrize("output", ["tanh", "clip"])
def test_ground_state_reward_equals_the_torch_module(output, backend):
    from gym_trairl.irl.networks import RewardNet

    torch.manual_seed(3)
    reward = RewardNet(17, output=output, clip=0.3)
    mean, std = np.linspace(-1, 1, 17), np.linspace(0.5, 2, 17)
    model = to_reward_model(None, reward, mean, std, observation_size=17)
    assert model.backend == backend
    assert not model.has_encoder and model.latent_size == 17
    obs = np.random.default_rng(2).normal(size=(64, 17))
    with torch.no_grad():
        expected = reward(torch.as_tensor((obs - mean) / std, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(model(obs), expected, atol=1e-5)
    assert model(obs[0]) == pytest.approx(float(expected[0]), abs=1e-5)
    np.testing.assert_allclose(model.abstract_state(obs), (obs - mean) / std, atol=1e-6)


def test_single_observation_returns_a_float_and_batch_an_array(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    obs = np.zeros((3, 17))
    assert isinstance(model(obs[0]), float)
    assert model(obs).shape == (3,)
    assert model(obs.astype(np.float32)).dtype == np.float64


def test_saved_file_loads_back_identically(tmp_path):
    model, _, _ = make_reward_model()
    path = model.save(tmp_path / "r.safetensors")
    loaded = RewardModel.load(path)
    obs = np.random.default_rng(0).normal(size=(10, 17))
    np.testing.assert_allclose(loaded(obs), model(obs), atol=1e-6)
    assert loaded.config == model.config


def test_a_model_pickles_and_copies_with_its_own_kernel(cheetah_reward_file):
    import copy
    import pickle

    model = RewardModel.load(cheetah_reward_file)
    obs = np.random.default_rng(1).normal(size=(4, 17))
    for other in (pickle.loads(pickle.dumps(model)), copy.deepcopy(model)):
        assert other.backend == model.backend and other.config == model.config
        np.testing.assert_array_equal(other(obs), model(obs))
        assert other(obs[0]) == model(obs[0])


def test_metadata_describes_the_reward(cheetah_reward_file):
    from safetensors import safe_open

    with safe_open(str(cheetah_reward_file), "np") as f:
        meta = f.metadata()
        names = set(f.keys())
    assert meta["format"] == "gym_trairl.reward"
    assert meta["format_version"] == str(REWARD_FORMAT_VERSION)
    config = json.loads(meta["config"])
    assert config["observation_size"] == 17 and config["latent_size"] == 10
    assert config["scored_observation"] == "next"
    assert config["encoder"] == {"glu_size": 17, "hidden_sizes": [32, 32, 32], "activation": "tanh"}
    assert config["reward"]["hidden_sizes"] == [16, 16]
    assert config["reward"]["output"] == "tanh"
    assert config["observation_normalization"]["formula"] == "(s - mean) / std"
    assert config["source_env_ids"][0] == "TraIRLHalfCheetah-RearDisabled-v0"
    assert config["training"] == {"preset": "test"}
    assert config["package_version"] == gym_trairl.__version__
    assert all(n.split(".")[0] in ("encoder", "reward", "obs_norm") for n in names)


def test_save_is_atomic_when_interrupted(tmp_path, monkeypatch):
    model, _, _ = make_reward_model()
    path = model.save(tmp_path / "r.safetensors")
    before = path.read_bytes()
    other, _, _ = make_reward_model(seed=5)

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        other.save(path)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["r.safetensors"]


# -- strictness: each malformed file raises one clear error ------------------------------------


def _rewrite(src, dst, tensors=None, metadata=None):
    from safetensors import safe_open

    with safe_open(str(src), "np") as f:
        meta = dict(f.metadata())
    data = load_file(str(src))
    if tensors is not None:
        data = tensors(data)
    if metadata is not None:
        meta = metadata(meta)
    save_file(data, str(dst), metadata=meta)
    return dst


def test_missing_file_is_a_file_not_found_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        RewardModel.load(tmp_path / "nope.safetensors")


def test_a_file_that_is_not_safetensors_is_rejected(tmp_path):
    path = tmp_path / "r.safetensors"
    path.write_bytes(b"this is a pickle, honestly" * 10)
    with pytest.raises(ValueError, match="is not a gym_trairl reward file"):
        RewardModel.load(path)


def test_a_truncated_file_is_rejected(tmp_path, cheetah_reward_file):
    path = tmp_path / "r.safetensors"
    path.write_bytes(cheetah_reward_file.read_bytes()[:-100])
    with pytest.raises(ValueError, match="truncated"):
        RewardModel.load(path)


def _drop_reward_bias(t):
    del t["reward.out.bias"]


def _add_tensor(t):
    t["encoder.backdoor"] = np.zeros(3, dtype=np.float32)


def _reshape_hidden(t):
    t["encoder.hidden.1.weight"] = np.zeros((32, 31), dtype=np.float32)


def _int_bias(t):
    t["reward.out.bias"] = np.zeros(1, dtype=np.int32)


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (_drop_reward_bias, r"missing \['reward.out.bias'\]"),
        (_add_tensor, r"extra \['encoder.backdoor'\]"),
        (_reshape_hidden, r"should have shape \(32, 32\), found \(32, 31\)"),
        (_int_bias, "should be float32 or float64, found int32"),
    ],
)
def test_tensors_that_do_not_match_the_config_are_named(
    tmp_path, cheetah_reward_file, corrupt, message
):
    def rewrite(t):
        corrupt(t)
        return t

    path = _rewrite(cheetah_reward_file, tmp_path / "r.safetensors", tensors=rewrite)
    with pytest.raises(ValueError, match=message):
        RewardModel.load(path)


def test_non_finite_weights_are_rejected(tmp_path, cheetah_reward_file):
    def poison(t):
        t["encoder.mean.weight"][0, 0] = np.nan
        return t

    path = _rewrite(cheetah_reward_file, tmp_path / "r.safetensors", tensors=poison)
    with pytest.raises(ValueError, match="'encoder.mean.weight' holds non-finite"):
        RewardModel.load(path)


def test_a_newer_format_version_is_rejected(tmp_path, cheetah_reward_file):
    def newer(m):
        m["format_version"] = str(REWARD_FORMAT_VERSION + 1)
        return m

    path = _rewrite(cheetah_reward_file, tmp_path / "r.safetensors", metadata=newer)
    with pytest.raises(ValueError, match="newer than this package reads"):
        RewardModel.load(path)


def test_a_safetensors_file_of_another_kind_is_rejected(tmp_path):
    path = tmp_path / "model.safetensors"
    save_file({"w": np.zeros(3, dtype=np.float32)}, str(path))
    with pytest.raises(ValueError, match="metadata 'format' should be 'gym_trairl.reward'"):
        RewardModel.load(path)


def test_observations_of_the_wrong_size_are_rejected(cheetah_reward_file):
    model = RewardModel.load(cheetah_reward_file)
    with pytest.raises(ValueError, match=r"expected observations of shape \(17,\)"):
        model(np.zeros(27))


def test_non_finite_observations_are_rejected(cheetah_reward_file, backend):
    model = RewardModel.load(cheetah_reward_file)
    obs = np.zeros((4, 17))
    obs[2, 5] = np.inf
    with pytest.raises(
        ValueError, match=r"non-finite values \(first at \[batch, feature\] = \[2, 5\]"
    ):
        model(obs)
    with pytest.raises(ValueError, match="non-finite"):
        model(obs[2])
    obs[2, 5] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        model(obs[2])


def test_the_kernel_equals_numpy_on_any_input_layout(cheetah_reward_file, monkeypatch):
    """The kernel computes in float32 (as the torch modules did), numpy in float64."""
    if not KERNEL_BUILT:
        pytest.skip("the compiled reward kernel is not built")
    compiled = RewardModel.load(cheetah_reward_file)
    monkeypatch.setenv("GYM_TRAIRL_REWARD_BACKEND", "numpy")
    reference = RewardModel.load(cheetah_reward_file)
    assert (compiled.backend, reference.backend) == ("c", "numpy")
    obs = np.random.default_rng(4).normal(scale=5.0, size=(64, 17))
    expected = reference(obs)
    np.testing.assert_allclose(compiled(obs), expected, atol=1e-6)
    np.testing.assert_allclose(
        compiled(obs.astype(np.float32)), reference(obs.astype(np.float32)), atol=1e-6
    )
    np.testing.assert_allclose(compiled(np.asfortranarray(obs)), expected, atol=1e-6)
    strided = np.repeat(obs, 2, axis=1)[:, ::2]
    np.testing.assert_allclose([compiled(o) for o in strided], expected, atol=1e-6)
    assert isinstance(compiled(obs[0]), float)
    assert compiled(np.empty((0, 17))).shape == (0,)


def test_the_kernel_batches_of_every_size_match_numpy(cheetah_reward_file, monkeypatch):
    """The kernel scores batches in tiles of 16 (a partial tile of 8+ is padded): every size
    up to three tiles, and a non-finite row in any position of a tile, give numpy's result."""
    if not KERNEL_BUILT:
        pytest.skip("the compiled reward kernel is not built")
    compiled = RewardModel.load(cheetah_reward_file)
    monkeypatch.setenv("GYM_TRAIRL_REWARD_BACKEND", "numpy")
    reference = RewardModel.load(cheetah_reward_file)
    obs = np.random.default_rng(5).normal(scale=3.0, size=(48, 17))
    single = np.array([compiled(o) for o in obs])
    for n in range(1, 49):
        np.testing.assert_allclose(compiled(obs[:n]), reference(obs[:n]), atol=1e-6)
        np.testing.assert_allclose(compiled(obs[:n]), single[:n], atol=1e-6)
    for row in (0, 5, 16, 29, 40, 47):
        bad = obs.copy()
        bad[row, 3] = np.inf
        with pytest.raises(ValueError, match=rf"\[batch, feature\] = \[{row}, 3\]"):
            compiled(bad)


def test_the_support_penalty_subtracts_the_distance_outside_the_experts_box(tmp_path, backend):
    import torch

    from gym_trairl.irl.abstraction import Encoder
    from gym_trairl.irl.networks import RewardNet

    torch.manual_seed(0)
    encoder, reward = Encoder(17, 10), RewardNet(10)
    plain = to_reward_model(encoder, reward, np.zeros(17), np.ones(17))
    low, high, scale = -np.ones(17), np.ones(17), np.full(17, 0.5)
    support = {"low": low, "high": high, "scale": scale, "weight": 2.0}
    penalized = to_reward_model(encoder, reward, np.zeros(17), np.ones(17), support=support)
    penalized.save(tmp_path / "r.safetensors")
    loaded = RewardModel.load(tmp_path / "r.safetensors")
    assert loaded.has_support_penalty and not plain.has_support_penalty
    inside = np.linspace(-0.9, 0.9, 17)
    outside = inside.copy()
    outside[[1, 5]] = [np.pi, -3.0]  # 2.14 and 2.0 beyond the box, in units of 0.5
    expected = 2.0 * ((np.pi - 1.0) + (3.0 - 1.0)) / 0.5
    assert loaded.support_penalty(inside) == 0.0
    assert loaded.support_penalty(outside) == pytest.approx(expected)
    for obs in (inside, outside):
        want = plain(obs) - loaded.support_penalty(obs)
        assert loaded(obs) == pytest.approx(want, abs=1e-6)
        assert loaded.score_one(obs) == pytest.approx(want, abs=1e-6)
    batch = np.stack([inside, outside, outside * 0.5])
    np.testing.assert_allclose(
        loaded(batch), plain(batch) - loaded.support_penalty(batch), atol=1e-6
    )
    with pytest.raises(ValueError, match="support.scale must be positive"):
        to_reward_model(
            encoder, reward, np.zeros(17), np.ones(17), support={**support, "scale": 0 * scale}
        )
    with pytest.raises(ValueError, match="positive 'weight'"):
        to_reward_model(
            encoder, reward, np.zeros(17), np.ones(17), support={**support, "weight": 0}
        )


def test_a_version_1_file_without_support_still_loads(tmp_path, cheetah_reward_file):
    from safetensors import safe_open

    tensors = load_file(str(cheetah_reward_file))
    with safe_open(str(cheetah_reward_file), "np") as f:
        meta = dict(f.metadata())
    config = json.loads(meta["config"])
    config.pop("support")
    meta.update(format_version="1", config=json.dumps(config))
    save_file(tensors, str(tmp_path / "v1.safetensors"), metadata=meta)
    old = RewardModel.load(tmp_path / "v1.safetensors")
    obs = np.linspace(-1, 1, 17)
    assert old(obs) == pytest.approx(RewardModel.load(cheetah_reward_file)(obs))
    assert not old.has_support_penalty


def test_a_reward_with_several_heads_is_their_minimum_through_the_output(tmp_path):
    from gym_trairl.irl.networks import MinRewardNet

    torch.manual_seed(4)
    net = MinRewardNet(17, 3, (8, 6))
    mean, std = np.linspace(-1, 1, 17), np.full(17, 0.7)
    model = to_reward_model(None, net, mean, std, observation_size=17)
    model.save(tmp_path / "heads.safetensors")
    loaded = RewardModel.load(tmp_path / "heads.safetensors")
    assert loaded.backend == "numpy" and loaded.config["reward"]["hidden_sizes"] == [24, 18]
    obs = np.random.default_rng(5).normal(size=(9, 17))
    with torch.no_grad():
        logits = net.logits(torch.as_tensor((obs - mean) / std, dtype=torch.float32))
    want = torch.nn.functional.softplus(logits.min(1).values).numpy()
    np.testing.assert_allclose(loaded(obs), want, atol=1e-5)
    assert loaded(obs[2]) == pytest.approx(float(want[2]), abs=1e-5)
    np.testing.assert_allclose(loaded.score_batch(obs), want, atol=1e-5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"heads": 0}, "reward.heads should be a positive int"),
        ({"heads": 2, "combine": None}, "needs reward.combine"),
        ({"heads": 2, "combine": "mean"}, "needs reward.combine"),
    ],
)
def test_a_bad_heads_config_is_named(change, message):
    from gym_trairl.irl.networks import MinRewardNet

    model = to_reward_model(None, MinRewardNet(17, 2, (4,)), observation_size=17)
    config = json.loads(json.dumps(model.config))
    config["reward"].update(change)
    with pytest.raises(ValueError, match=message):
        RewardModel(model.tensors, config)


def test_an_expert_sample_stores_abstract_states_and_rewards_and_loads_back(tmp_path):
    model, _, _ = make_reward_model()
    rng = np.random.default_rng(0)
    states = {"A-v0": rng.normal(size=(50, 17)), "B-v0": rng.normal(size=(30, 17))}
    sampled = model.with_expert_sample(states, per_task=40)  # capped at B's 30 states
    assert sampled.config["expert_sample"] == {"tasks": ["A-v0", "B-v0"], "per_task": 30}
    loaded = RewardModel.load(sampled.save(tmp_path / "r.safetensors"))
    sample = loaded.expert_sample
    assert set(sample) == {"A-v0", "B-v0"} and sample["A-v0"]["abstract"].shape == (30, 10)
    # every stored row is the abstract state and reward of one of that task's states
    z_all = model.abstract_state(states["B-v0"])
    rows = [np.argmin(np.linalg.norm(z_all - z, axis=1)) for z in sample["B-v0"]["abstract"]]
    np.testing.assert_allclose(sample["B-v0"]["abstract"], z_all[rows], atol=1e-5)
    np.testing.assert_allclose(sample["B-v0"]["reward"], model(states["B-v0"][rows]), atol=1e-5)
    assert len(set(rows)) == 30  # drawn without replacement
    obs = rng.normal(size=(5, 17))
    np.testing.assert_allclose(loaded(obs), model(obs), atol=1e-6)  # the reward is unchanged
    assert model.expert_sample is None


@pytest.mark.parametrize(
    "sample", [{"tasks": [], "per_task": 3}, {"tasks": ["A-v0"], "per_task": 0}, [1, 2]]
)
def test_a_bad_expert_sample_config_is_named(tmp_path, sample):
    model, _, _ = make_reward_model()
    sampled = model.with_expert_sample({"A-v0": np.zeros((4, 17))})
    config = {**sampled.config, "expert_sample": sample}
    with pytest.raises(ValueError, match="expert_sample should be null or an object"):
        RewardModel(sampled.tensors, config)


def test_trairl_reward_ship_copies_a_checked_file_into_the_package(
    tmp_path, monkeypatch, cheetah_reward_file
):
    import gym_trairl.rewards as rewards
    from gym_trairl.cli import main

    monkeypatch.setattr(rewards, "SHIPPED_REWARDS_DIR", tmp_path / "shipped")
    (tmp_path / "shipped").mkdir()
    assert main(["reward", "ship", str(cheetah_reward_file), "--name", "my-suite"]) == 0
    assert rewards.shipped_reward("my-suite").read_bytes() == cheetah_reward_file.read_bytes()
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a reward")
    assert main(["reward", "ship", str(bad), "--name", "other"]) == 2
    assert main(["reward", "ship", str(cheetah_reward_file), "--name", "../up"]) == 2
    assert sorted(p.name for p in (tmp_path / "shipped").iterdir()) == ["my-suite.safetensors"]
