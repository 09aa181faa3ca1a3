"""Expert training, the safetensors expert format, shipping, and Minari demonstrations."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import gym_trairl
from gym_trairl.cli import main as cli
from gym_trairl.experts import ExpertPolicy, load_expert, ship_expert
from gym_trairl.experts.demonstrations import (
    collect_demonstrations,
    demonstration_states,
    load_demonstrations,
)
from gym_trairl.experts.train import train_expert

CHEETAH = "TraIRLHalfCheetah-NoDisability-v0"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A 1,024-step PPO expert (the cpu preset's settings, a tiny budget)."""
    run_dir = tmp_path_factory.mktemp("expert") / "run"
    policy, evaluation, state = train_expert(
        CHEETAH, "cpu", total_timesteps=1024, run_dir=run_dir, checkpoint_every=512, progress=False
    )
    return run_dir, policy, evaluation, state


def test_training_writes_a_resumable_run(tiny_run):
    run_dir, _, evaluation, state = tiny_run
    assert state.timesteps_done == 1024 and state.completed
    for name in ("state.json", "expert.safetensors", "evaluation.json", "checkpoint/model.zip"):
        assert (run_dir / name).exists(), name
    assert len(evaluation.returns) == 25
    assert (run_dir / "logs" / "segment1" / "progress.csv").exists()


def test_an_existing_run_is_not_overwritten_without_resume(tiny_run):
    run_dir = tiny_run[0]
    with pytest.raises(FileExistsError, match="--resume"):
        train_expert(CHEETAH, "cpu", total_timesteps=1024, run_dir=run_dir, progress=False)


def test_resume_continues_from_the_checkpoint(tiny_run, tmp_path):
    import shutil

    run_dir = tmp_path / "run"
    shutil.copytree(tiny_run[0], run_dir)
    _, _, state = train_expert(
        CHEETAH, "cpu", total_timesteps=2048, run_dir=run_dir, resume=True, progress=False
    )
    assert state.timesteps_done == 2048 and state.segments == 2 and state.completed
    assert (run_dir / "logs" / "segment2" / "progress.csv").exists()


def test_exported_policy_acts_like_the_sb3_model(tiny_run):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    run_dir, policy, _, _ = tiny_run
    model = PPO.load(run_dir / "checkpoint" / "model.zip", device="cpu")
    norm = VecNormalize.load(
        str(run_dir / "checkpoint" / "vecnormalize.pkl"), DummyVecEnv([lambda: gym.make(CHEETAH)])
    )
    obs = np.random.default_rng(0).normal(scale=2.0, size=(32, 17))
    expected, _ = model.predict(norm.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)


def test_expert_file_round_trips_without_sb3(tiny_run, tmp_path):
    _, policy, _, _ = tiny_run
    loaded = ExpertPolicy.load(policy.save(tmp_path / "e.safetensors"))
    obs = np.zeros(17)
    np.testing.assert_array_equal(loaded(obs), policy(obs))
    assert loaded.metadata["env_id"] == CHEETAH and loaded.metadata["algorithm"] == "PPO"


def test_sac_experts_export_with_a_tanh_squash(tmp_path):
    from stable_baselines3 import SAC

    from gym_trairl.experts.policy import export_sb3_policy

    model = SAC("MlpPolicy", gym.make(CHEETAH), learning_starts=10, seed=0, device="cpu")
    model.learn(40)
    policy = export_sb3_policy(model)
    obs = np.random.default_rng(1).normal(size=(16, 17))
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)


def test_shipping_refuses_an_expert_below_its_bar(tiny_run, tmp_path):
    with pytest.raises(ValueError, match="misses its quality bar .mean return .* at least 80%"):
        ship_expert(tiny_run[0], data_dir=tmp_path)
    assert not list(tmp_path.iterdir())  # refused before anything was copied
    with pytest.raises(FileNotFoundError, match="not a finished expert run: expected state.json"):
        ship_expert(tmp_path, data_dir=tmp_path)


def test_shipping_can_reevaluate_on_the_current_env(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(tiny_run[0], run)
    (run / "evaluation.json").write_text(json.dumps({"mean": 1.0, "std": 0.0, "episodes": 25}))
    entry = ship_expert(run, data_dir=tmp_path / "data", allow_below_bar=True, reevaluate=True)
    assert entry["return_mean"] != 1.0 and entry["evaluation"].startswith("re-evaluated")
    rewritten = json.loads((run / "evaluation.json").read_text())
    assert round(rewritten["mean"], 2) == entry["return_mean"] and rewritten["episodes"] == 25


def test_shipping_records_the_expert_in_the_manifest(tiny_run, tmp_path):
    entry = ship_expert(tiny_run[0], data_dir=tmp_path, allow_below_bar=True)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest[CHEETAH] == entry
    assert entry["algorithm"] == "PPO" and entry["env_steps"] == 1024
    assert {"return_mean", "return_std", "wall_clock_s", "seed", "preset"} <= set(entry)
    assert entry["meets_quality_bar"] is False  # 1,024 steps are far from 80% of 6,420
    assert ExpertPolicy.load(tmp_path / f"{CHEETAH}.safetensors").observation_size == 17


def test_an_unshipped_expert_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="trairl expert train TraIRLAnt-Leg0Disabled-v0"):
        load_expert("TraIRLAnt-Leg0Disabled-v0")


def test_demonstrations_are_a_deterministic_minari_dataset(tiny_run, tmp_path, monkeypatch):
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    expert = tiny_run[0] / "expert.safetensors"
    first = collect_demonstrations(CHEETAH, episodes=2, seed=7, expert=expert)
    states = demonstration_states(first)
    again = collect_demonstrations(CHEETAH, episodes=2, seed=7, expert=expert, overwrite=True)
    for a, b in zip(states, demonstration_states(again), strict=True):
        np.testing.assert_array_equal(a, b)
    dataset = minari.load_dataset("trairl/halfcheetah-nodisability-expert-v0")
    episode = next(dataset.iterate_episodes())
    assert episode.observations.shape == (1001, 17)  # the first observation included
    assert episode.actions.shape == (1000, 6)
    assert episode.truncations[-1] and not episode.terminations.any()
    assert load_demonstrations(CHEETAH).total_episodes == 2
    with pytest.raises(FileExistsError, match="overwrite"):
        collect_demonstrations(CHEETAH, episodes=1, expert=expert)


def test_two_versions_of_a_task_keep_their_demonstrations_apart(tmp_path, monkeypatch):
    from gym_trairl.experts.demonstrations import dataset_id_for

    assert dataset_id_for("TraIRLFeeding-Static-v0") == "trairl/feeding-static-expert-v0"
    assert dataset_id_for("TraIRLFeeding-Static-v2") == "trairl/feeding-static-v2-expert-v0"
    # A dataset recorded in one task but stored under another's ID is refused by name.
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    other = "TraIRLHalfCheetah-FrontDisabled-v0"
    collect_demonstrations(
        CHEETAH, episodes=1, expert=lambda o: np.zeros(6), dataset_id=dataset_id_for(other)
    )
    with pytest.raises(ValueError, match=f"recorded in {CHEETAH}, not in {other}"):
        load_demonstrations(other)
    collect_demonstrations(CHEETAH, episodes=1, expert=lambda o: np.zeros(6))
    assert load_demonstrations(CHEETAH).total_episodes == 1


def test_missing_demonstrations_are_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="trairl expert collect"):
        load_demonstrations("TraIRLAnt-Legs12Disabled-v0")


def test_cli_evaluates_an_expert_file(tiny_run, capsys):
    assert (
        cli(
            [
                "expert",
                "eval",
                CHEETAH,
                "--expert",
                str(tiny_run[0] / "expert.safetensors"),
                "--episodes",
                "2",
            ]
        )
        == 0
    )
    assert "true return" in capsys.readouterr().out


def test_a_checkpoint_exports_and_evaluates_without_touching_the_run(tiny_run, capsys):
    from gym_trairl.experts.train import export_checkpoint

    run_dir, policy, _, _ = tiny_run
    before = sorted((p.name, p.stat().st_mtime_ns) for p in run_dir.rglob("*"))
    exported = export_checkpoint(run_dir)
    obs = np.random.default_rng(1).normal(size=(8, 17))
    np.testing.assert_allclose(exported(obs), policy(obs), atol=1e-6)  # finished: the same
    assert exported.metadata["env_steps"] == "1024"
    assert cli(["expert", "eval", CHEETAH, "--expert", str(run_dir), "--episodes", "1"]) == 0
    assert "checkpoint at 1,024 steps" in capsys.readouterr().out
    assert sorted((p.name, p.stat().st_mtime_ns) for p in run_dir.rglob("*")) == before
    assert cli(["expert", "eval", "TraIRLAnt-NoDisability-v0", "--expert", str(run_dir)]) == 2
    assert "is a run of " + CHEETAH in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="expected state.json and checkpoint/model.zip"):
        export_checkpoint(run_dir / "logs")


def test_cli_reports_bad_input_in_one_line(capsys):
    assert cli(["expert", "eval", "TraIRLAnt-Leg0Disabled-v0", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trairl: error: no shipped expert") and "Traceback" not in err


def test_cli_prints_its_version(capsys):

    with pytest.raises(SystemExit) as stop:
        cli(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"trairl {gym_trairl.__version__}"


def test_a_relative_datasets_path_works(tiny_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", "relative/datasets")
    collect_demonstrations(CHEETAH, episodes=1, expert=tiny_run[0] / "expert.safetensors")
    assert load_demonstrations(CHEETAH).total_episodes == 1
    assert (tmp_path / "relative" / "datasets").is_dir()


def test_hyperparameter_overrides_are_parsed_and_checked():
    from gym_trairl.experts.presets import get_preset, parse_overrides, with_overrides

    assert parse_overrides(["learning_rate=1e-4", "n_epochs=10", "ent_coef=auto"]) == {
        "learning_rate": 1e-4,
        "n_epochs": 10,
        "ent_coef": "auto",
    }
    with pytest.raises(ValueError, match="KEY=VALUE .* got 'learning_rate'"):
        parse_overrides(["learning_rate"])
    cpu = get_preset("cpu")
    changed = with_overrides(cpu, {"learning_rate": 1e-4})
    assert changed.hyperparameters["learning_rate"] == 1e-4
    assert changed.hyperparameters["n_steps"] == cpu.hyperparameters["n_steps"]
    assert cpu.hyperparameters["learning_rate"] != 1e-4  # the preset itself is unchanged
    with pytest.raises(ValueError, match=r"cannot override \['buffer_size'\]; expected .*PPO"):
        with_overrides(cpu, {"buffer_size": 10})  # a SAC argument, not PPO's
    with pytest.raises(ValueError, match=r"cannot override \['seed'\]"):
        with_overrides(cpu, {"seed": 3})
    sac = with_overrides(get_preset("cpu-sac"), {"normalize_observations": True, "n_envs": 2})
    assert sac.normalize_observations and sac.n_envs == 2 and "n_envs" not in sac.hyperparameters
    assert with_overrides(cpu, {"net_arch": [64, 64]}).net_arch == (64, 64)
    with pytest.raises(ValueError, match="override n_envs: expected an int >= 1, got 0"):
        with_overrides(cpu, {"n_envs": 0})
    with pytest.raises(ValueError, match="override normalize_observations: expected True or F"):
        with_overrides(cpu, {"normalize_observations": "yes"})


def test_a_run_with_overrides_records_them_everywhere(tmp_path):
    from stable_baselines3 import PPO

    from gym_trairl.experts.train import default_run_dir

    assert default_run_dir(CHEETAH, "cpu", 1, {"learning_rate": 1e-4}).name == (
        "cpu+learning_rate=0.0001-seed1"
    )
    run_dir = tmp_path / "run"
    overrides = {"learning_rate": 1e-4, "n_steps": 256, "net_arch": [64, 64]}  # a field too
    _, _, state = train_expert(
        CHEETAH, "cpu", total_timesteps=512, run_dir=run_dir, progress=False,
        hyperparameters=overrides,
    )  # fmt: skip
    assert state.hyperparameter_overrides == overrides
    assert json.loads((run_dir / "state.json").read_text())["hyperparameter_overrides"] == overrides
    model = PPO.load(run_dir / "checkpoint" / "model.zip")
    assert model.learning_rate == 1e-4 and model.n_steps == 256
    assert model.policy_kwargs["net_arch"] == {"pi": [64, 64], "vf": [64, 64]}
    meta = ExpertPolicy.load(run_dir / "expert.safetensors").metadata
    assert json.loads(meta["hyperparameter_overrides"]) == overrides
    entry = ship_expert(run_dir, data_dir=tmp_path / "data", allow_below_bar=True)
    assert entry["hyperparameter_overrides"] == overrides
    with pytest.raises(ValueError, match="started with hyperparameter overrides"):
        train_expert(
            CHEETAH, "cpu", total_timesteps=1024, run_dir=run_dir, resume=True, progress=False,
            hyperparameters={"learning_rate": 3e-4},
        )  # fmt: skip
    _, _, state = train_expert(
        CHEETAH, "cpu", total_timesteps=768, run_dir=run_dir, resume=True, progress=False,
        hyperparameters={**overrides, "net_arch": (64, 64)},  # the same, as the CLI parses it
    )  # fmt: skip
    assert state.timesteps_done >= 768 and state.hyperparameter_overrides == overrides


def test_shipping_refuses_a_run_resumed_but_not_finished(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(tiny_run[0], run)
    state = json.loads((run / "state.json").read_text())
    # A checkpoint past the exported expert, of a run resumed toward 2,048 steps.
    state.update(timesteps_done=1536, total_timesteps=2048, completed=False)
    (run / "state.json").write_text(json.dumps(state))
    with pytest.raises(ValueError, match="expert file is from 1,024 steps.* at 1,536 of 2,048"):
        ship_expert(run, data_dir=tmp_path / "data", allow_below_bar=True)
    # Unfinished is refused even when the file's steps match (a run that selects on
    # validation keeps its best, earlier checkpoint while it goes on).
    state.update(timesteps_done=1024)
    (run / "state.json").write_text(json.dumps(state))
    with pytest.raises(ValueError, match="at 1,024 of 2,048 .*--resume"):
        ship_expert(run, data_dir=tmp_path / "data", allow_below_bar=True)
    assert not (tmp_path / "data").exists()


def _fake_log(run_dir, segment, rows):
    folder = run_dir / "logs" / f"segment{segment}"
    folder.mkdir(parents=True)
    lines = ["rollout/ep_rew_mean,time/total_timesteps,time/fps"]
    lines += [f"{ret},{steps},100" for steps, ret in rows]
    (folder / "progress.csv").write_text("\n".join(lines) + "\n")


def test_a_training_curve_joins_the_segments_in_numeric_order(tmp_path):
    from gym_trairl.experts.curves import training_curve

    run = tmp_path / "run"
    _fake_log(run, 1, [(100, ""), (200, 1.0)])  # no finished episode yet at 100 steps
    _fake_log(run, 2, [(300, 2.0)])
    _fake_log(run, 10, [(400, 3.0)])  # after segment 2, though "10" < "2" as text
    steps, returns = training_curve(run)
    np.testing.assert_array_equal(steps, [200, 300, 400])
    np.testing.assert_array_equal(returns, [1.0, 2.0, 3.0])


def test_cli_plots_training_curves(tiny_run, tmp_path, capsys):
    run = tmp_path / "run"
    _fake_log(run, 1, [(1000 * i, 100.0 * i) for i in range(1, 12)])
    out = tmp_path / "plots" / "curves.png"
    args = ["expert", "plot", str(tiny_run[0]), str(run), "--smooth", "3", "--out", str(out)]
    assert cli(args) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["curves.png"]  # no temporary left
    assert cli(["expert", "plot", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trairl: error:") and "no training log" in err


def test_validation_selects_the_best_checkpoint_on_held_out_episodes(tmp_path):
    from gym_trairl.experts.train import validation_evaluation

    run = tmp_path / "run"
    _, _, state = train_expert(
        CHEETAH, "cpu", total_timesteps=1024, run_dir=run, checkpoint_every=512,
        progress=False, validation_episodes=2,
    )  # fmt: skip
    assert [v["env_steps"] for v in state.validation] == [512, 1024]
    best = max(state.validation, key=lambda v: v["mean"])
    assert state.selected_env_steps == best["env_steps"]
    exported = ExpertPolicy.load(run / "expert.safetensors")
    assert int(exported.metadata["env_steps"]) == best["env_steps"]
    assert json.loads(exported.metadata["selected_on_validation"]) == {
        "episodes": 2,
        "of_env_steps": 1024,
    }
    # The validation score is reproducible, from episodes the evaluation never plays.
    assert validation_evaluation(CHEETAH, exported, 2, seed=0).mean == pytest.approx(best["mean"])
    entry = ship_expert(run, data_dir=tmp_path / "data", allow_below_bar=True)
    assert entry["env_steps"] == best["env_steps"]
    assert entry["selected_on_validation"]["checkpoints_compared"] == 2
    assert entry["selected_on_validation"]["run_env_steps"] == 1024
    assert cli(["expert", "plot", str(run), "--out", str(tmp_path / "curves.png")]) == 0
    with pytest.raises(ValueError, match="started with validation_episodes=2, not 3"):
        train_expert(
            CHEETAH, "cpu", total_timesteps=2048, run_dir=run, resume=True, progress=False,
            validation_episodes=3,
        )  # fmt: skip
    with pytest.raises(ValueError, match="validation_episodes: expected an int >= 0"):
        train_expert(CHEETAH, "cpu", run_dir=tmp_path / "other", validation_episodes=-1)


def test_validation_seeds_are_disjoint_from_the_evaluation_seeds():
    from gym_trairl.evaluation import EVAL_EPISODES, EVAL_SEED_OFFSET
    from gym_trairl.experts.train import VALIDATION_SEED_SHIFT

    for seed in (0, 1, 999):
        evaluation = {EVAL_SEED_OFFSET + seed + i for i in range(EVAL_EPISODES)}
        validation = {EVAL_SEED_OFFSET + VALIDATION_SEED_SHIFT + seed + i for i in range(100)}
        assert not evaluation & validation


@pytest.mark.slow
def test_sbx_sac_experts_export_and_resume(tmp_path):
    pytest.importorskip("sbx")
    from sbx import SAC

    from gym_trairl.experts.policy import export_sb3_policy

    # Through the expert pipeline: an override of the cpu-sac preset, checkpointed, resumed.
    run_dir = tmp_path / "run"
    overrides = {"backend": "sbx", "learning_starts": 64, "net_arch": (32, 32)}
    train_expert(
        CHEETAH, "cpu-sac", total_timesteps=128, run_dir=run_dir, checkpoint_every=64,
        progress=False, hyperparameters=overrides,
    )  # fmt: skip
    model = SAC.load(run_dir / "checkpoint" / "model.zip")
    assert type(model).__module__.startswith("sbx")
    policy = export_sb3_policy(model)
    obs = np.random.default_rng(1).normal(size=(16, 17))
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)
    assert policy.metadata["backend"] == "sbx"
    _, _, state = train_expert(
        CHEETAH, "cpu-sac", total_timesteps=192, run_dir=run_dir, resume=True, progress=False
    )
    assert state.timesteps_done >= 192
    assert ExpertPolicy.load(run_dir / "expert.safetensors").metadata["backend"] == "sbx"
    from gym_trairl.experts.presets import get_preset, with_overrides

    with pytest.raises(ValueError, match="SBX trains the SAC experts only"):
        with_overrides(get_preset("cpu"), {"backend": "sbx"})


def test_the_expert_table_has_a_row_and_a_train_command_per_shipped_expert(capsys):
    from gym_trairl.cli import main
    from gym_trairl.experts import load_manifest
    from gym_trairl.experts.presets import domain_of

    assert main(["expert", "table", "--domain", "Ant"]) == 0
    rows = capsys.readouterr().out.strip().splitlines()[2:]
    ants = [e for e in load_manifest() if domain_of(e) == "Ant"]
    assert len(rows) == len(ants) > 0
    for env_id, row in zip(sorted(ants), rows, strict=True):
        assert f"`{env_id}`" in row and f"`trairl expert train {env_id} --preset" in row
