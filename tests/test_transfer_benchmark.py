"""The suite runner (benchmarks/transfer.py, the package benchmarks/suite_runner) on its
`smoke` suite."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import gymnasium as gym
import pytest

from gym_trairl.rewards import RewardModel
from tests.conftest import load_benchmark


def load_runner():
    """The suite runner's package, importable by its worker processes too."""
    return load_benchmark("suite_runner")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    runner = load_runner()
    root = tmp_path_factory.mktemp("bench")
    argv = ["smoke", "--seeds", "1", "--workers", "2", "--learner-workers", "1"]
    argv += ["--work-dir", str(root / "work"), "--results-dir", str(root / "results")]
    data = runner.main(argv)
    return runner, root, argv, data


def test_the_smoke_suite_writes_its_table_and_every_stage(smoke_run):
    _, root, _, data = smoke_run
    results = root / "results"
    assert (results / "smoke_transfer_smoke.md").read_text().startswith("# Transfer: `smoke`")
    assert (results / "smoke_transfer_smoke.png").stat().st_size > 0
    assert (
        "[smoke_transfer_smoke.md](smoke_transfer_smoke.md)" in (results / "README.md").read_text()
    )
    saved = json.loads((results / "smoke_transfer_smoke.json").read_text())
    assert set(saved["rows"]) == {
        "TraIRL",
        "f-IRL (ground)",
        "AIRL-ME",
        "RIME",
        "I2L",
        "Oracle",
        "Random",
        "Expert (shipped)",
    }
    stages = sorted(p.name for p in (results / "smoke-smoke" / "stages").iterdir())
    assert "train-trairl-seed0.reward.safetensors" in stages
    assert "transfer-oracle-halfcheetah-nodisability-seed0.json" in stages
    target = saved["targets"][0]
    assert len(saved["rows"]["TraIRL"]["targets"][target]["flipped_per_seed"]) == 1
    assert saved["selection"]["TraIRL"]["chosen_seed"] == 0
    transfer = json.loads(
        (
            results
            / "smoke-smoke"
            / "stages"
            / "transfer-trairl-halfcheetah-nodisability-seed0.json"
        ).read_text()
    )["result"]
    pearson = transfer["pearson"]
    assert set(pearson) == {"episodes", "transferred", "expert", "both"}
    assert -1.0 <= pearson["both"]["r"] <= 1.0 and pearson["expert"]["n"] == 2 * 1000
    # Every row's reward, on every source and target, on the same expert and random states.
    for method in ("TraIRL", "f-IRL (ground)", "AIRL-ME", "RIME", "I2L"):
        cells = saved["rows"][method]["pearson_expert_random"]
        assert set(cells) == set(saved["sources"]) | {target}
        assert all(c["states"] == "expert+random" for c in cells.values())
        assert all(-1.0 <= r <= 1.0 for c in cells.values() for r in c["per_seed"])
        verdict = saved["verdicts"][f"{method} -> HalfCheetah-NoDisability"]
        assert verdict["pearson_expert_random_per_seed"] == cells[target]["per_seed"]
        ratios = verdict["per_seed_over_oracle_mean"]
        if None not in ratios:  # the IQM and its CI over seeds, of the same ratios
            cell = verdict["iqm_over_oracle_mean"]
            assert cell["seeds"] == 1 and cell["iqm"] == pytest.approx(ratios[0])
            assert cell["ci_low"] <= cell["iqm"] <= cell["ci_high"]
    table = (results / "smoke_transfer_smoke.md").read_text()
    assert "- AIRL-ME: HalfCheetah-RearDisabled " in table
    assert "IQM [95 % CI] over each row's seeds" in table and "| TraIRL | " in table


def test_a_rerun_skips_every_finished_stage(smoke_run, capsys):
    runner, root, argv, data = smoke_run
    stage = root / "results" / "smoke-smoke" / "stages" / "train-trairl-seed0.json"
    before = stage.stat().st_mtime_ns
    again = runner.main(argv)
    assert "stages to run" not in capsys.readouterr().out
    assert stage.stat().st_mtime_ns == before
    assert again["rows"] == data["rows"]


def test_a_validation_suite_transfers_the_rewards_of_the_suite_it_names(smoke_run, capsys):
    runner, root, argv, _ = smoke_run
    trained = root / "results" / "smoke-smoke" / "stages" / "train-trairl-seed0.json"
    before = trained.stat().st_mtime_ns
    capsys.readouterr()
    data = runner.main(["smoke-weakened", *argv[1:]])
    out = capsys.readouterr().out
    assert "[stage] train-trairl" not in out and "[stage] demonstrations" not in out  # reused
    assert trained.stat().st_mtime_ns == before
    own = root / "results" / "smoke-weakened-smoke" / "stages"
    assert (own / "transfer-trairl-halfcheetah-weakened-seed0.json").exists()
    assert not (own / "train-trairl-seed0.json").exists()
    assert data["role"] == "validation"
    assert data["rows"]["Expert (shipped)"]["targets"] == {}  # no expert for a validation task
    assert data["rows"]["TraIRL"]["sources"] == runner.main(argv)["rows"]["TraIRL"]["sources"]


def test_a_recipe_change_needs_a_tag(smoke_run):
    runner, _, argv, _ = smoke_run
    with pytest.raises(SystemExit):
        runner.main([*argv, "--set", "background_share=0.1"])


def test_an_oracle_trained_with_other_learner_settings_is_not_reused(smoke_run, tmp_path):
    import shutil

    runner, root, argv, _ = smoke_run
    results = tmp_path / "results"
    shutil.copytree(root / "results", results)
    oracle = next((results / "smoke-smoke" / "stages").glob("transfer-oracle-*.json"))
    saved = json.loads(oracle.read_text())
    saved["result"]["learner_settings"]["transfer_steps"] += 1  # as if the preset had changed
    oracle.write_text(json.dumps(saved))
    with pytest.raises(SystemExit, match="other learner settings"):
        runner.main([*argv[:-1], str(results)])


def test_a_recipe_that_changes_the_learner_gets_oracle_stages_of_its_own(smoke_run):
    runner, root, argv, _ = smoke_run
    assert runner.changes_oracle(
        "smoke", {"transfer_steps": 1024}, runner.SUITES["smoke"].targets[0]
    )
    assert not runner.changes_oracle(
        "smoke", {"background_share": 0.1}, "TraIRLHalfCheetah-NoDisability-v0"
    )
    assert not runner.changes_oracle(
        "smoke", {"learner_termination": "penalty"}, "TraIRLHalfCheetah-NoDisability-v0"
    )
    untagged = sorted((root / "results" / "smoke-smoke" / "stages").glob("transfer-oracle-*.json"))
    before = [p.read_bytes() for p in untagged]
    runner.main([*argv, "--methods", "TraIRL", "--set", "transfer_steps=1024", "--tag", "longer"])
    tagged = sorted((root / "results" / "smoke-smoke-longer" / "stages").glob("transfer-oracle-*"))
    assert [p.name for p in tagged if p.suffix == ".json"] == [p.name for p in untagged]
    settings = json.loads(tagged[0].read_text())["result"]["learner_settings"]
    assert settings["transfer_steps"] == 1024
    assert [p.read_bytes() for p in untagged] == before  # the preset's own oracle is untouched


def test_a_preset_transfer_learner_keeps_the_recipes_learner_to_the_sources(tmp_path):
    runner = load_runner()
    recipe = {
        "learner": "SAC",
        "learner_normalize_observations": True,
        "learner_kwargs": {"learning_starts": 10},
        "iterations": 3,
        "transfer_steps": 4096,
    }
    work, results = tmp_path / "w", tmp_path / "r"
    _, _, stages = runner.plan(
        "smoke", "smoke", 1, ("TraIRL",), recipe, "sac", work, results, transfer_learner="preset"
    )
    by = {s.name: s for s in stages}
    assert by["train-trairl-seed0"].args[4]["learner"] == "SAC"  # the sources: the recipe's
    transfer = next(s for n, s in by.items() if n.startswith("transfer-trairl"))
    oracle = next(s for n, s in by.items() if n.startswith("transfer-oracle"))
    # The transfers and the oracle: the preset's learner, the recipe's budget.
    for stage in (transfer, oracle):
        assert stage.args[5] == {"iterations": 3, "transfer_steps": 4096}
    assert transfer.folder == results / "smoke-smoke-sac" / "stages"
    # transfer_steps still changes the oracle: it gets stages of its own; without it the
    # preset's untagged oracle serves.
    assert oracle.folder == results / "smoke-smoke-sac" / "stages"
    del recipe["transfer_steps"]
    _, _, stages = runner.plan(
        "smoke", "smoke", 1, ("TraIRL",), recipe, "sac", work, results, transfer_learner="preset"
    )
    oracle = next(s for s in stages if s.name.startswith("transfer-oracle"))
    assert oracle.folder == results / "smoke-smoke" / "stages"
    _, _, stages = runner.plan("smoke", "smoke", 1, ("TraIRL",), recipe, "sac", work, results)
    oracle = next(s for s in stages if s.name.startswith("transfer-oracle"))
    assert oracle.folder == results / "smoke-smoke-sac" / "stages"  # the recipe's learner
    with pytest.raises(ValueError, match="transfer_learner must be 'recipe' or 'preset'"):
        runner.transfer_overrides({}, "target")


def test_a_transfer_that_keeps_its_best_policy_reuses_the_trainings_not_the_oracle(tmp_path):
    runner = load_runner()
    work, results = tmp_path / "w", tmp_path / "r"
    recipe = {"transfer_keep_best_every": 25}
    _, _, stages = runner.plan("smoke", "smoke", 1, ("TraIRL",), recipe, "best", work, results)
    by = {s.name: s for s in stages}
    assert by["train-trairl-seed0"].folder == results / "smoke-smoke" / "stages"
    oracle = next(s for n, s in by.items() if n.startswith("transfer-oracle"))
    assert oracle.folder == results / "smoke-smoke-best" / "stages"
    # A stage record without the field kept its final policy, as the preset's transfers do.
    settings = {"learner": "PPO", "transfer_keep_best_every": 0}
    assert runner.oracle_settings({"learner": "PPO"}) == runner.oracle_settings(settings)


def test_an_oracle_serves_every_termination_that_shifts_only_a_learned_reward():
    runner = load_runner()
    base = {"learner": "PPO", "transfer_steps": 10}
    env = runner.oracle_settings({**base, "learner_termination": "env"})
    for shifted in ("offset", "penalty"):
        assert runner.oracle_settings({**base, "learner_termination": shifted}) == env
    assert runner.oracle_settings(base) == env  # a record without the field
    assert runner.oracle_settings({**base, "learner_termination": "ignore"}) != env


def test_ray_runs_the_smoke_suite_to_the_same_table(smoke_run, tmp_path, local_ray):
    import shutil

    runner, root, argv, data = smoke_run
    # The shared stages (demonstrations, oracle, random actions, experts) are the local
    # run's: two methods' trainings and transfers (a TraIRL trainer's and a baseline's) test
    # the executor; the local run covers every method.
    datasets = Path("smoke-smoke") / "datasets"
    shutil.copytree(root / "work" / datasets, tmp_path / "work" / datasets)
    stages = tmp_path / "results" / "smoke-smoke" / "stages"
    stages.mkdir(parents=True)
    for path in (root / "results" / "smoke-smoke" / "stages").iterdir():
        if not path.name.startswith(("train-", "transfer-trairl", "transfer-rime", "retrain")):
            shutil.copy(path, stages / path.name)
    argv = ["smoke", "--seeds", "1", "--workers", "2", "--work-dir", str(tmp_path / "work")]
    argv += ["--results-dir", str(tmp_path / "results"), "--ray-address", "local"]
    argv += ["--learner-workers", "1"]
    on_ray = runner.main([*argv, "--methods", "TraIRL", "RIME"])
    assert set(on_ray["rows"]) == {"TraIRL", "RIME", "Oracle", "Random", "Expert (shipped)"}

    def without_pearson(row: dict) -> tuple[dict, list[float]]:
        # Pearson r is recomputed from rollouts by whichever process ran the stage: equal
        # to rounding, not to the bit.
        row = json.loads(json.dumps(row))
        rs = [
            p["r"] for c in row.get("targets", {}).values() for p in c.pop("pearson_per_seed", [])
        ]
        return row, rs

    for k in on_ray["rows"]:
        (ray_row, ray_r), (local_row, local_r) = map(
            without_pearson, (on_ray["rows"][k], data["rows"][k])
        )
        assert ray_row == local_row
        assert ray_r == pytest.approx(local_r, abs=1e-6)


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc for the worker processes")
def test_a_stopped_runner_stops_its_workers(tmp_path):
    import os
    import signal
    import subprocess
    import time

    script = Path(__file__).parents[1] / "benchmarks" / "transfer.py"
    argv = [sys.executable, str(script), "smoke", "--seeds", "1", "--workers", "1"]
    argv += ["--work-dir", str(tmp_path / "work"), "--results-dir", str(tmp_path / "results")]
    runner = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        for line in runner.stdout:
            if line.startswith("[stage] train-") and "started" in line:  # a stage of ~10 s
                break

        def children_of(pid) -> list[str]:
            return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()

        # The stage's worker is forked by multiprocessing's fork server, a child of the
        # runner beside its resource tracker.
        helpers = children_of(runner.pid)
        workers = [w for h in helpers for w in children_of(h)]
        assert workers, "the runner has no worker process"
        runner.send_signal(signal.SIGTERM)
        assert runner.wait(timeout=60) != 0

        def gone_within(pids: list[str], seconds: float) -> list[str]:
            deadline = time.monotonic() + seconds
            alive = [p for p in pids if Path(f"/proc/{p}").exists()]
            while alive and time.monotonic() < deadline:
                time.sleep(0.2)
                alive = [p for p in alive if Path(f"/proc/{p}").exists()]
            return alive

        alive = gone_within(workers, 3)  # well before the stage would have finished
        assert not alive, f"worker processes {alive} outlived the runner"
        alive = gone_within(helpers, 15)  # the fork server exits with its parent
        assert not alive, f"the runner's helper processes {alive} outlived it"
    finally:
        if runner.poll() is None:
            os.kill(runner.pid, signal.SIGKILL)


def test_the_ant_suite_plans_both_targets_with_the_ant_budget(tmp_path):
    runner = load_runner()
    suite, config, stages = runner.plan(
        "ant", "cpu", 1, ("TraIRL",), {}, None, tmp_path / "work", tmp_path / "results"
    )
    names = {s.name: s for s in stages}
    assert {
        "train-trairl-seed0",
        "transfer-trairl-ant-legs13disabled-seed0",
        "transfer-trairl-ant-legs02disabled-seed0",
        "transfer-oracle-ant-legs13disabled-seed0",
    } <= set(names)
    assert names["train-trairl-seed0"].budget.startswith("250 iterations")
    assert names["transfer-oracle-ant-legs02disabled-seed0"].budget == "2,000,000 steps"
    _, _, val = runner.plan(
        "ant-val", "cpu", 1, ("TraIRL",), {}, None, tmp_path / "work", tmp_path / "results"
    )
    train = next(s for s in val if s.name == "train-trairl-seed0")
    assert train.folder == names["train-trairl-seed0"].folder  # the ant suite's own rewards


def test_a_committed_training_of_another_recipe_is_refused(smoke_run):
    runner, root, _, _ = smoke_run
    work, results = root / "work", root / "results"
    _, _, same = runner.plan("smoke", "smoke", 1, ("TraIRL", "AIRL-ME"), {}, None, work, results)
    runner.check_trainings(same)  # the recipe that trained them
    _, _, other = runner.plan(
        "smoke", "smoke", 1, ("TraIRL",), {"kl_weight": 0.5}, None, work, results
    )
    with pytest.raises(SystemExit, match=r"another recipe \(differs in \['kl_weight'\]"):
        runner.check_trainings(other)
    # A baseline builds no VAE: the VAE's fields do not concern its stage.
    vae = {"shared_decoder": False, "latent_size": 7, "encoder_hidden": (8,)}
    _, _, baseline = runner.plan("smoke", "smoke", 1, ("AIRL-ME",), vae, None, work, results)
    runner.check_trainings(baseline)
    # Nor f-IRL's, whose states are not encoded; its critic's are.
    methods = ("f-IRL (ground)",)
    _, _, ground = runner.plan("smoke", "smoke", 1, methods, vae, None, work, results)
    assert any(s.name == "train-f-irl-ground-seed0" and s.done() for s in ground)
    runner.check_trainings(ground)
    critic = {"critic_hidden": (8,)}
    _, _, ground = runner.plan("smoke", "smoke", 1, methods, critic, None, work, results)
    with pytest.raises(SystemExit, match="critic_hidden"):
        runner.check_trainings(ground)


def test_set_parses_booleans_numbers_and_words():
    runner = load_runner()
    items = ["shared_decoder=true", "kl_weight=0.01", "background_anchor=expert"]
    assert runner.parse_set(items) == {
        "shared_decoder": True,
        "kl_weight": 0.01,
        "background_anchor": "expert",
    }
    with pytest.raises(SystemExit, match="did you mean 'background_anchor'"):
        runner.parse_set(["background_ancor=expert"])


def test_a_resumed_stage_records_its_whole_wall_time(tmp_path):
    runner = load_runner()
    stage = runner.Stage("train-x-seed0", tmp_path, None, ())
    stage.save({"result": {"wall_time_s": 300.0}}, elapsed=12.0, meta={})
    assert stage.load()["wall_clock_s"] == 300.0
    stage.save({"result": {}}, elapsed=12.0, meta={})
    assert stage.load()["wall_clock_s"] == 12.0


def test_a_stage_records_the_commit_and_date_it_ran_at(tmp_path, monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    invocation = {"git_commit": "aaaaaaa", "date_utc": "2026-01-01 00:00", "python": "3.x"}
    # In the worker: the commit checked out when the stage started; a Ray node outside the
    # repository knows none, and the invocation's stands.
    at_stage = {"git_commit": "bbbbbbb", "date_utc": "2026-01-01 05:00", "python": ""}
    monkeypatch.setattr(runner.executors, "machine", lambda: at_stage)
    stages = [runner.Stage("train-x-seed0", tmp_path, lambda: {"result": {}}, ())]
    with ThreadPoolExecutor(1) as pool:
        runner.run_stages(stages, workers=1, meta=invocation, executor=pool)
    record = stages[0].load()
    assert (record["git_commit"], record["date_utc"]) == ("bbbbbbb", "2026-01-01 05:00")
    assert record["python"] == "3.x" and "ran_at" not in record
    at_stage["git_commit"] = ""
    stages[0].path.unlink()
    with ThreadPoolExecutor(1) as pool:
        runner.run_stages(stages, workers=1, meta=invocation, executor=pool)
    assert stages[0].load()["git_commit"] == "aaaaaaa"


def _dead_pid() -> int:
    import subprocess

    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def _claimed_by(stage, pid: int) -> None:
    import socket

    stage.claim_path.write_text(json.dumps({"host": socket.gethostname(), "pid": pid}))


def test_a_stage_claim_excludes_a_live_invocation_and_takes_over_a_dead_ones(tmp_path):
    import os

    runner = load_runner()
    stage = runner.Stage("train-x-seed0", tmp_path, lambda: {"result": {}}, ())
    _claimed_by(stage, os.getppid())  # a live process that is not this one
    assert stage.claim_owner_alive() and not stage.claim()
    stage.release()  # not ours: stays
    assert stage.claim_path.exists()
    _claimed_by(stage, _dead_pid())
    assert not stage.claim_owner_alive()
    assert stage.claim() and stage.claim_owner()["pid"] == os.getpid()
    stage.release()
    assert not stage.claim_path.exists()
    stage.claim_path.write_text(json.dumps({"host": "another-host", "pid": 1}))
    assert not stage.claim()  # another machine's invocation is taken as live


def test_two_invocations_beside_each_other_never_run_one_stage_twice(tmp_path, monkeypatch):
    """A stage another invocation holds is left to it; the stage that needs it runs once
    its record is there; no claim is left behind."""
    import os
    import threading
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    monkeypatch.setattr(runner.executors, "CLAIM_POLL_S", 0.05)
    ran = []

    def fn(name):
        ran.append(name)
        return {"result": {"name": name}}

    a = runner.Stage("train-a-seed0", tmp_path, fn, ("a",))
    b = runner.Stage("transfer-b-seed0", tmp_path, fn, ("b",), needs=("train-a-seed0",))
    c = runner.Stage("train-c-seed0", tmp_path, fn, ("c",))
    _claimed_by(a, os.getppid())

    def other_invocation_finishes_a():
        while "c" not in ran:
            threading.Event().wait(0.01)
        a.save({"result": {"name": "a"}}, elapsed=1.0, meta={})
        a.claim_path.unlink()

    helper = threading.Thread(target=other_invocation_finishes_a)
    helper.start()
    with ThreadPoolExecutor(1) as pool:
        runner.run_stages([a, b, c], workers=1, meta={}, executor=pool)
    helper.join()
    assert ran == ["c", "b"] and b.done() and a.done()
    assert not list(tmp_path.glob("*.claim"))


def test_the_stages_that_others_need_start_first(tmp_path):
    """A training planned after a stage nothing needs (an oracle) still starts before it, so
    its transfers are not left waiting at the end; each group keeps its planned order."""
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    ran = []

    def fn(name):
        ran.append(name)
        return {"result": {}}

    oracle = runner.Stage("transfer-oracle-x-seed0", tmp_path, fn, ("oracle",))
    a = runner.Stage("train-a-seed0", tmp_path, fn, ("a",))
    to_a = runner.Stage("transfer-a-x-seed0", tmp_path, fn, ("to a",), needs=(a.name,))
    b = runner.Stage("train-b-seed0", tmp_path, fn, ("b",))
    to_b = runner.Stage("transfer-b-x-seed0", tmp_path, fn, ("to b",), needs=(b.name,))
    with ThreadPoolExecutor(1) as pool:
        runner.run_stages([oracle, a, to_a, b, to_b], workers=1, meta={}, executor=pool)
    assert ran == ["a", "b", "oracle", "to a", "to b"]


def test_a_suites_method_options_reach_its_trainings_and_those_that_reuse_them(tmp_path):
    runner = load_runner()
    for suite in ("smoke", "smoke-weakened"):
        _, _, stages = runner.plan(
            suite, "smoke", 1, ("TraIRL", "I2L"), {}, None, tmp_path / "w", tmp_path / "r"
        )
        by = {s.name: s for s in stages}
        assert by["train-i2l-seed0"].args[4] == {"trainer": "i2l", "i2l_authors_iterations": None}
        assert "i2l_authors_iterations" not in by["train-trairl-seed0"].args[4]
    _, _, stages = runner.plan(
        "halfcheetah", "cpu", 1, ("I2L",), {}, None, tmp_path / "w", tmp_path / "r"
    )
    assert next(s for s in stages if s.name == "train-i2l-seed0").args[4] == {"trainer": "i2l"}


def test_a_training_holds_a_core_per_learner_worker(tmp_path):
    """With 2 cores, a 2-worker training runs alone; two 1-core stages run side by side."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    spans, lock = {}, threading.Lock()

    def fn(name):
        started = time.monotonic()
        time.sleep(0.2)
        with lock:
            spans[name] = (started, time.monotonic())
        return {"result": {}}

    class Executor:  # RayExecutor's interface: submit(fn, *args, cores=...)
        def __init__(self):
            self.pool, self.cores = ThreadPoolExecutor(2), {}

        def submit(self, fn, *args, cores=1):
            self.cores[args[1]] = cores
            return self.pool.submit(fn, *args)

    train = runner.Stage("train-a-seed0", tmp_path, fn, ("train",))
    train.cores = 2
    stages = [train, *(runner.Stage(f"transfer-{x}-seed0", tmp_path, fn, (x,)) for x in "bc")]
    executor = Executor()
    runner.run_stages(stages, workers=2, meta={}, executor=executor)
    executor.pool.shutdown()
    assert executor.cores == {"train": 2, "b": 1, "c": 1}
    t1, (b0, b1), (c0, c1) = spans["train"][1], spans["b"], spans["c"]
    assert t1 <= min(b0, c0)  # nothing beside the training
    assert b0 < c1 and c0 < b1  # the two one-core stages side by side


def test_a_local_stage_is_pinned_to_its_cores_and_runs_that_many_learner_workers():
    runner = load_runner()
    executors = runner.executors
    with executors.stage_processes(1) as pool:
        output, _ = pool.submit(executors._on_cores, 0, [0, 1], _affinity_and_workers).result()
    assert output["result"] == {"cores": min(2, len(os.sched_getaffinity(0))), "workers": "2"}


def _affinity_and_workers():
    cores, workers = len(os.sched_getaffinity(0)), os.environ["TRAIRL_LEARNER_WORKERS"]
    return {"result": {"cores": cores, "workers": workers}}


def test_an_invocation_whose_last_stage_another_one_runs_returns_once_it_is_done(
    tmp_path, monkeypatch
):
    import os
    import threading
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    monkeypatch.setattr(runner.executors, "CLAIM_POLL_S", 0.05)
    a = runner.Stage("transfer-oracle-a-seed1", tmp_path, lambda: {"result": {}}, ())
    _claimed_by(a, os.getppid())
    finish = threading.Timer(0.2, lambda: a.save({"result": {}}, elapsed=1.0, meta={}))
    finish.start()
    with ThreadPoolExecutor(1) as pool:
        runner.run_stages([a], workers=1, meta={}, executor=pool)
    finish.join()
    assert a.done()


def test_a_claim_whose_invocation_stopped_is_run_here_and_a_failed_stage_releases_it(
    tmp_path, monkeypatch
):
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    monkeypatch.setattr(runner.executors, "CLAIM_POLL_S", 0.05)
    a = runner.Stage("train-a-seed0", tmp_path, lambda: {"result": {}}, ())
    _claimed_by(a, _dead_pid())
    with ThreadPoolExecutor(1) as pool:
        runner.run_stages([a], workers=1, meta={}, executor=pool)
    assert a.done() and not a.claim_path.exists()

    def fails():
        raise ValueError("stage failed")

    broken = runner.Stage("train-broken-seed0", tmp_path, fails, ())
    with ThreadPoolExecutor(1) as pool, pytest.raises(ValueError, match="stage failed"):
        runner.run_stages([broken], workers=1, meta={}, executor=pool)
    assert not broken.claim_path.exists()


def test_stages_that_need_each_other_are_refused_not_awaited(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    runner = load_runner()
    a = runner.Stage(
        "train-a-seed0", tmp_path, lambda: {"result": {}}, (), needs=("train-b-seed0",)
    )
    b = runner.Stage(
        "train-b-seed0", tmp_path, lambda: {"result": {}}, (), needs=("train-a-seed0",)
    )
    with ThreadPoolExecutor(1) as pool, pytest.raises(RuntimeError, match="each other"):
        runner.run_stages([a, b], workers=1, meta={}, executor=pool)


def test_the_assistive_suite_plans_its_target_with_the_assistive_values(tmp_path):
    runner = load_runner()
    suite, config, stages = runner.plan(
        "assistive", "cpu", 1, ("TraIRL",), {}, None, tmp_path / "w", tmp_path / "r"
    )
    assert "transfer-trairl-scratchitch-static-seed0" in {s.name for s in stages}
    assert config.for_task(suite.sources[0]).critic_hidden == (16, 16)  # the paper's
    assert config.for_task(suite.targets[0]).transfer_steps == 600_000


def _transfer_record(mean: float, goals: list[bool] | None, r: float) -> dict:
    evaluation = {"mean": mean, "returns": [mean, mean]}
    if goals is not None:
        evaluation["goal_share"] = sum(goals) / len(goals)
    return {"evaluation": evaluation, "pearson": {"transferred": {"r": r, "p": 0.01, "n": 10}}}


def test_a_goal_suite_reports_goal_rates_and_pearson_r_per_seed():
    runner = load_runner()
    cell = runner.summary._target_cell(
        [_transfer_record(-5.0, [True, False], 0.6), _transfer_record(-3.0, [True, True], 0.8)]
    )
    assert cell["goal_per_seed"] == [0.5, 1.0] and cell["goal_share"] == 0.75
    assert [p["r"] for p in cell["pearson_per_seed"]] == [0.6, 0.8]
    target = "TraIRLScratchItch-Static-v0"
    columns = [("targets", target)]
    rows = {"TraIRL": {"targets": {target: cell}}, "Random": {"targets": {target: {"mean": 1}}}}
    suite = runner.SUITES["assistive"]
    lines = runner.report._goal_table(suite, rows, columns, {"targets": " (target)"}, 25)
    assert any(line.startswith("| TraIRL | 0.75 | 0.50, 1.00 |") for line in lines)
    assert any(line.startswith("| Random |  |") for line in lines)
    # Tasks without a goal: no goal table, no goal keys.
    plain = runner.summary._target_cell([_transfer_record(10.0, None, 0.5)])
    assert "goal_share" not in plain
    rows = {"TraIRL": {"targets": {target: plain}}}
    assert runner.report._goal_table(suite, rows, columns, {"targets": ""}, 25) == []


def test_methods_only_and_shared_only_split_a_suite_between_two_invocations(tmp_path):
    runner = load_runner()
    methods = ("TraIRL", "f-IRL (ground)")
    _, _, stages = runner.plan(
        "ant", "cpu", 2, methods, {}, None, tmp_path / "work", tmp_path / "results"
    )
    targets = runner.SUITES["ant"].targets
    own = runner.method_stage_names(stages, methods, targets)
    assert "train-f-irl-ground-seed1" in own and "transfer-trairl-ant-legs02disabled-seed0" in own
    assert not any("oracle" in n or n.startswith("evaluate") or n == "demonstrations" for n in own)
    assert len(own) == 2 * 2 * (1 + 2)  # methods x seeds x (a training and two transfers)
    assert runner.method_stage_names(stages, ("TraIRL",), targets) < own
    with pytest.raises(SystemExit):
        runner.main(["ant", "--shared-only", "--methods-only", "--work-dir", str(tmp_path)])
    # Exactly each method's: TraIRL's stages are not those of a "TraIRL (...)" row.
    swept = ("TraIRL", "TraIRL (lambda_GP 1)")
    _, _, stages = runner.plan(
        "halfcheetah", "cpu", 1, swept, {}, None, tmp_path / "w", tmp_path / "r"
    )
    targets = runner.SUITES["halfcheetah"].targets
    assert runner.method_stage_names(stages, ("TraIRL",), targets) == {
        "train-trairl-seed0",
        "transfer-trairl-halfcheetah-nodisability-seed0",
    }


def test_method_groups_expand_to_the_ablation_and_sweep_rows(tmp_path):
    runner = load_runner()
    rows = runner.expand_methods(["TraIRL", "ablations", "lambda_GP"])
    assert rows[0] == "TraIRL" and "TraIRL (no L_VAE)" in rows and "TraIRL (lambda_GP 100)" in rows
    assert all(m in runner.METHODS for m in rows)
    _, config, stages = runner.plan(
        "halfcheetah", "cpu", 1, tuple(rows), {}, None, tmp_path / "w", tmp_path / "r"
    )
    names = {s.name for s in stages}
    assert {
        "train-trairl-nol_vae-seed0",
        "transfer-trairl-lambda_gp100-halfcheetah-nodisability-seed0",
    } <= names
    train = next(s for s in stages if s.name == "train-trairl-lambda_gp1-seed0")
    assert train.args[4]["gradient_penalty"] == 1.0


def test_a_cross_domain_suite_adapts_the_source_suites_reward_in_one_shot(smoke_run, capsys):
    runner, root, argv, _ = smoke_run
    stages = root / "results" / "smoke-smoke" / "stages"
    assert (stages / "train-trairl-seed0.source_model.safetensors").exists()
    assert not (stages / "train-airl-me-seed0.source_model.safetensors").exists()
    data = runner.main(["smoke-one-shot", *argv[1:]])
    one_shot = root / "results" / "smoke-one-shot-smoke" / "stages"
    record = json.loads((one_shot / "train-one-shot-trairl-seed0.json").read_text())
    assert "TraIRLHalfCheetah-NoDisability-v0" in record["result"]["sources"]
    assert (one_shot / "transfer-one-shot-trairl-halfcheetah-nodisability-seed0.json").exists()
    assert list(data["methods"]) == ["One-shot (TraIRL)", "Zero-shot (TraIRL)"]
    zero = json.loads((one_shot / "train-zero-shot-trairl-seed0.json").read_text())
    assert "TraIRLHalfCheetah-NoDisability-v0" in zero["result"]["sources"]
    with pytest.raises(SystemExit, match="cross-domain suite"):
        runner.plan("smoke", "smoke", 1, ("One-shot (TraIRL)",), {}, None, root, root / "r")


def test_a_one_shot_row_sets_the_adaptations_lambda_wgan(smoke_run, tmp_path, monkeypatch):
    runner, root, _, _ = smoke_run
    row = {"trainer": "one-shot", "adaptation_wgan_weight": 3.0}
    monkeypatch.setitem(runner.METHODS, "One-shot (lambda_WGAN 3)", row)
    _, _, stages = runner.plan(
        "smoke-one-shot",
        "smoke",
        1,
        ("One-shot (lambda_WGAN 3)",),
        {},
        None,
        root / "work",
        root / "results",
    )
    monkeypatch.setenv("MINARI_DATASETS_PATH", "")  # the stages set it; restored after
    demos = next(s for s in stages if s.name == "demonstrations")
    demos.fn(*demos.args)  # the one target trajectory, whichever test ran before
    train = next(s for s in stages if s.name.startswith("train-one-shot-"))
    assert train.args[4]["adaptation_wgan_weight"] == 3.0
    out = train.fn(*train.args)
    path = tmp_path / "reward.safetensors"
    path.write_bytes(out["files"]["reward.safetensors"])
    training = RewardModel.load(path).config["training"]
    assert training["wgan_weight"] == 3.0 and training["cycle_weight"] == 1.0
    # The row chosen on the validation split reaches the trainer the same way.
    row = runner.METHODS["One-shot (250 iterations, lambda_WGAN 10)"]
    assert row["adaptation_wgan_weight"] == 10.0 and "wgan_weight" not in runner.config_fields(row)
    same_length = runner.METHODS["One-shot (250 iterations, no cycle)"]
    assert same_length == {**runner.METHODS["One-shot (250 iterations)"], "cycle_weight": 0.0}
    zero = runner.METHODS["Zero-shot (250 iterations)"]
    assert zero == {**runner.METHODS["Zero-shot (TraIRL)"], "iterations": 250}
    val = runner.SUITES["ant-to-halfcheetah-val"]
    assert "One-shot (250 iterations, lambda_WGAN 10)" in val.methods
    stem = runner.stage_slug("One-shot (250 iterations, lambda_WGAN 10)")
    assert stem == "one-shot-250iterations-lambda_wgan10"
    # --set may name a trainer option: the config reads the rest.
    _, _, stages = runner.plan(
        "smoke-one-shot",
        "smoke",
        1,
        ("One-shot (TraIRL)",),
        {"cycle_weight": 0.5},
        "c05",
        root / "work",
        root / "results",
    )
    train = next(s for s in stages if s.name == "train-one-shot-trairl-seed0")
    assert train.args[4]["cycle_weight"] == 0.5
    # A recipe of the transfer alone adapts the untagged source model; a training recipe,
    # the source suite's training under the same tag.
    for overrides, folder in (
        ({"transfer_center_reward": True}, "smoke-smoke"),
        ({"kl_weight": 0.01}, "smoke-smoke-t"),
    ):
        _, _, stages = runner.plan(
            "smoke-one-shot",
            "smoke",
            1,
            ("One-shot (TraIRL)",),
            overrides,
            "t",
            root / "work",
            root / "results",
        )
        train = next(s for s in stages if s.name == "train-one-shot-trairl-seed0")
        assert Path(train.args[4]["source_model"]).parents[1].name == folder


def test_the_failure_case_and_its_one_shot_suite_plan_their_stages(tmp_path):
    runner = load_runner()
    _, _, fail = runner.plan(
        "ant-failure", "cpu", 1, ("TraIRL",), {}, None, tmp_path / "w", tmp_path / "r"
    )
    assert "transfer-trairl-ant-legs123disabled-seed0" in {s.name for s in fail}
    _, _, adapt = runner.plan(
        "ant-failure-one-shot",
        "cpu",
        1,
        ("One-shot (TraIRL)",),
        {},
        None,
        tmp_path / "w",
        tmp_path / "r",
    )
    train = next(s for s in adapt if s.name == "train-one-shot-trairl-seed0")
    source_model = train.args[4]["source_model"]
    assert source_model.endswith(
        "ant-failure-cpu/stages/train-trairl-seed0.source_model.safetensors"
    )
    # The oracle on legs 1, 2, 3 is trained once, in the failure suite's folder.
    oracle = next(s for s in adapt if s.name == "transfer-oracle-ant-legs123disabled-seed0")
    assert oracle.folder.parent.name == "ant-failure-cpu"


def test_the_one_shot_check_adapts_a_validation_reward_and_reads_its_oracle(tmp_path):
    runner = load_runner()
    work, results = tmp_path / "w", tmp_path / "r"
    suite = runner.SUITES["halfcheetah-val-front-one-shot"]
    assert suite.role == "validation"
    source = runner.SUITES[suite.source_model_suite]
    # The one trajectory and the target are the source suite's validation target, never one
    # of its sources (the one-shot trainer refuses those).
    assert source.role == "validation"
    assert suite.sources == suite.targets == source.targets
    assert not set(suite.targets) & set(source.sources)
    _, _, stages = runner.plan(
        "halfcheetah-val-front-one-shot", "cpu", 1, suite.methods, {}, None, work, results
    )
    by = {s.name: s for s in stages}
    model = by["train-one-shot-nocycle-seed0"].args[4]["source_model"]
    assert model.endswith(
        "halfcheetah-val-front-cpu/stages/train-trairl-seed0.source_model.safetensors"
    )
    assert by["train-one-shot-nocycle-seed0"].args[4]["cycle_weight"] == 0.0
    oracle = by["transfer-oracle-halfcheetah-frontdisabled-seed0"]
    assert oracle.folder == results / "halfcheetah-val-front-cpu" / "stages"


def test_the_cross_domain_validation_split_adapts_the_ant_reward_to_another_cheetah(tmp_path):
    runner = load_runner()
    suite = runner.SUITES["ant-to-halfcheetah-val"]
    test = runner.SUITES["ant-to-halfcheetah"]
    assert suite.role == "validation" and suite.source_model_suite == test.source_model_suite
    assert not set(suite.targets) & set(test.targets)
    _, _, stages = runner.plan(
        "ant-to-halfcheetah-val", "cpu", 1, suite.methods, {}, None, tmp_path / "w", tmp_path / "r"
    )
    by = {s.name: s for s in stages}
    longer = by["train-one-shot-250iterations-seed0"].args[4]
    assert longer["iterations"] == 250 and longer["trainer"] == "one-shot"
    assert longer["source_model"].endswith(
        "ant-cpu/stages/train-trairl-seed0.source_model.safetensors"
    )
    assert "iterations" not in by["train-one-shot-trairl-seed0"].args[4]
    # Each row's stage announces its own budget.
    assert by["train-one-shot-250iterations-seed0"].budget.startswith("250 iterations x 2,048")
    assert by["train-one-shot-trairl-seed0"].budget.startswith("75 iterations x 2,048")
    oracle = by["transfer-oracle-halfcheetah-frontdisabled-seed0"]
    assert oracle.folder == tmp_path / "r" / "halfcheetah-val-front-cpu" / "stages"
    own = tmp_path / "r" / "ant-to-halfcheetah-val-cpu" / "stages"
    assert by["transfer-one-shot-250iterations-halfcheetah-frontdisabled-seed0"].folder == own


def test_a_transfer_only_recipe_reuses_the_untagged_trainings(tmp_path):
    runner = load_runner()
    work, results = tmp_path / "work", tmp_path / "results"

    def folders(overrides, tag):
        _, _, stages = runner.plan(
            "assistive", "cpu", 1, ("TraIRL",), overrides, tag, work, results
        )
        by = {s.name: s.folder for s in stages}
        return by["train-trairl-seed0"], by["transfer-trairl-scratchitch-static-seed0"]

    train, transfer = folders({"goal_bonus": 0.0}, "no-shaping")
    assert train == results / "assistive-cpu" / "stages"
    assert transfer == results / "assistive-cpu-no-shaping" / "stages"
    train, _ = folders({"kl_weight": 0.5}, "kl")
    assert train == results / "assistive-cpu-kl" / "stages"


@pytest.mark.slow
def test_transfer_candidates_run_as_stages_and_the_table_keeps_each_ones_best(tmp_path):
    runner = load_runner()
    argv = ["smoke-weakened", "--seeds", "1", "--workers", "2", "--methods", "TraIRL"]
    argv += ["--work-dir", str(tmp_path / "work"), "--results-dir", str(tmp_path / "results")]
    argv += ["--learner-workers", "1"]
    # 1,024 steps: every candidate finishes a 1,000-step episode to be ranked by.
    argv += ["--set", "transfer_candidates=2", "--set", "transfer_steps=1024", "--tag", "k2"]
    data = runner.main(argv)
    target = data["targets"][0]
    own = tmp_path / "results" / "smoke-weakened-smoke-k2" / "stages"
    assert (own / "transfer-trairl-halfcheetah-weakened-seed0-try1.json").exists()
    # Its transfer budget is not the preset's, so the oracle's stages are its own too.
    assert (own / "transfer-oracle-halfcheetah-weakened-seed0-try1.json").exists()
    shared = tmp_path / "results" / "smoke-weakened-smoke" / "stages"
    assert not list(shared.glob("transfer-oracle-*"))
    # A transfer-only recipe: the trainings are the untagged ones.
    assert (tmp_path / "results" / "smoke-smoke" / "stages" / "train-trairl-seed0.json").exists()
    for row in ("TraIRL", "Oracle"):
        cell = data["rows"][row]["targets"][target]
        candidates, chosen = cell["candidates_per_seed"][0], cell["chosen_candidate_per_seed"][0]
        assert [c["seed"] for c in candidates] == [0, 1000]
        assert chosen == max(range(2), key=lambda k: (candidates[k]["own_reward_return"], -k))
        assert cell["per_seed"][0] == candidates[chosen]["true_return"]
    text = (tmp_path / "results" / "smoke-weakened_transfer-k2_smoke.md").read_text()
    assert "TraIRL -> HalfCheetah-Weakened: 2 candidates per seed" in text


def test_one_table_per_suite_tag_and_preset():
    runner = load_runner()
    assert runner.table_name("halfcheetah", None, "cpu") == "halfcheetah_transfer_cpu"
    assert runner.table_name("halfcheetah", "gp", "cpu") == "halfcheetah_transfer-gp_cpu"


def test_single_source_suites_take_their_oracles_from_the_suites_that_target_each_task(tmp_path):
    runner = load_runner()
    work, results = tmp_path / "work", tmp_path / "results"
    _, _, stages = runner.plan(
        "halfcheetah-single-rear", "cpu", 2, ("TraIRL",), {}, None, work, results
    )
    by = {s.name: s for s in stages}
    assert [s for s in by if s.startswith("train-")] == ["train-trairl-seed0", "train-trairl-seed1"]
    rear = by["transfer-oracle-halfcheetah-reardisabled-seed1"]
    assert rear.folder == results / "halfcheetah-val-rear-cpu" / "stages"
    assert rear.args[0] == str(work / "halfcheetah-val-rear-cpu")
    none = by["transfer-oracle-halfcheetah-nodisability-seed0"]
    assert none.folder == results / "halfcheetah-cpu" / "stages"
    # The reward learned on the one source goes to all three tasks, its own included.
    own = results / "halfcheetah-single-rear-cpu" / "stages"
    assert by["transfer-trairl-halfcheetah-reardisabled-seed0"].folder == own
    assert {s.args[2] for s in stages if s.name.startswith("transfer-trairl")} == set(
        runner.SUITES["halfcheetah-single-rear"].targets
    )


def test_assistive_v2_trains_on_widely_placed_sources_and_reads_the_assistive_oracle(tmp_path):
    runner = load_runner()
    work, results = tmp_path / "w", tmp_path / "r"
    suite, _, stages = runner.plan("assistive-v2", "cpu", 1, ("TraIRL",), {}, None, work, results)
    assert all(gym.spec(e).kwargs["placement_noise"] == (0.2, 0.2, 0.1) for e in suite.sources)
    assert suite.targets == runner.SUITES["assistive"].targets
    by = {s.name: s for s in stages}
    oracle = by["transfer-oracle-scratchitch-static-seed0"]
    assert oracle.folder == results / "assistive-cpu" / "stages"
    own = results / "assistive-v2-cpu" / "stages"
    assert by["train-trairl-seed0"].folder == own
    assert by["transfer-trairl-scratchitch-static-seed0"].folder == own


def test_a_table_holds_every_finished_row_and_seed_whatever_was_asked(tmp_path):
    runner = load_runner()
    work, results = tmp_path / "w", tmp_path / "r"
    _, _, stages = runner.plan(
        "smoke", "smoke", 3, ("TraIRL", "f-IRL (ground)", "RIME"), {}, None, work, results
    )
    # TraIRL: 3 seeds; f-IRL: seed 0 and seed 2 (not 1); RIME: a training alone; oracle: 3.
    unfinished = {"train-f-irl-ground-seed1"} | {
        s.name for s in stages if s.name.startswith("transfer-rime-")
    }
    for s in stages:
        if s.name not in unfinished:
            s.path.write_text("{}")
    # Asked for TraIRL alone, 1 seed: the table still holds f-IRL's and TraIRL's 3 seeds.
    _, _, kept, rows, seeds, left_out = runner.table_scope(
        "smoke", "smoke", ("TraIRL",), 1, {}, None, work, results
    )
    assert rows == ("TraIRL", "f-IRL (ground)") and left_out == ()
    assert seeds == {"TraIRL": 3, "f-IRL (ground)": 1}
    names = {s.name for s in kept}
    assert "train-trairl-seed2" in names and "train-f-irl-ground-seed2" not in names
    assert all(s.path.exists() for s in kept)
    # An asked-for row without one finished seed is named.
    *_, left_out = runner.table_scope("smoke", "smoke", ("RIME",), 1, {}, None, work, results)
    assert left_out == ("RIME",)
    # No row holds more seeds than the oracle has.
    next(
        s for s in stages if s.name == "transfer-oracle-halfcheetah-nodisability-seed1"
    ).path.unlink()
    assert runner.table_scope("smoke", "smoke", ("TraIRL",), 1, {}, None, work, results)[4] == {
        "TraIRL": 1,
        "f-IRL (ground)": 1,
    }
    # A row is read against the oracle: without its first seed there is no table.
    next(
        s for s in stages if s.name == "transfer-oracle-halfcheetah-nodisability-seed0"
    ).path.unlink()
    with pytest.raises(SystemExit, match="shared stages not finished: \\['transfer-oracle-"):
        runner.table_scope("smoke", "smoke", ("TraIRL",), 1, {}, None, work, results)


def test_a_row_with_traIRLs_recipe_under_the_preset_reads_traIRLs_stages(tmp_path):
    runner = load_runner()
    row = "TraIRL (no encoder WGAN)"
    # cpu's encoder_wgan_weight is 0: switching the term off changes nothing there.
    assert runner.same_recipe_as_trairl(row, "cpu", {})
    assert not runner.same_recipe_as_trairl(row, "paper", {})  # the paper's weight is 1
    assert not runner.same_recipe_as_trairl(row, "cpu", {"encoder_wgan_weight": 0.1})
    assert not runner.same_recipe_as_trairl("TraIRL (no L_F)", "cpu", {})
    assert not runner.same_recipe_as_trairl("f-IRL (ground)", "cpu", {})
    suite, _, stages = runner.plan(
        "halfcheetah", "cpu", 2, ("TraIRL", row), {}, None, tmp_path / "w", tmp_path / "r"
    )
    trains = [s.name for s in stages if s.name.startswith("train-")]
    assert trains == ["train-trairl-seed0", "train-trairl-seed1"]  # planned once
    assert runner.method_stage_names(stages, (row,), suite.targets) == (
        runner.method_stage_names(stages, ("TraIRL",), suite.targets)
    )
    assert runner.transfer_stage_name(row, suite.targets[0], 1) == (
        "transfer-trairl-halfcheetah-nodisability-seed1"
    )
    # Alone, the row plans TraIRL's stages too.
    _, _, alone = runner.plan(
        "halfcheetah", "cpu", 1, (row,), {}, None, tmp_path / "w", tmp_path / "r"
    )
    assert "train-trairl-seed0" in {s.name for s in alone}
    # Under the paper preset the row is an ablation of its own.
    _, _, paper = runner.plan(
        "halfcheetah", "paper", 1, ("TraIRL", row), {}, None, tmp_path / "w", tmp_path / "r"
    )
    assert "train-trairl-noencoderwgan-seed0" in {s.name for s in paper}


def load_check_validation():
    return load_benchmark("check_validation")


def test_check_validation_reuses_a_row_only_while_its_reward_and_the_check_code_are_unchanged(
    tmp_path, cheetah_reward_file
):
    import shutil
    import subprocess

    from gym_trairl.rewards import RewardModel

    cv = load_check_validation()
    repo = tmp_path / "repo"
    code = repo / cv.CHECK_CODE[0]
    code.parent.mkdir(parents=True)
    code.write_text("v1\n")
    (repo / "r.safetensors").write_bytes(b"reward")
    shutil.copy(cheetah_reward_file, repo / "shipped.safetensors")
    sources = RewardModel.load(cheetah_reward_file).source_env_ids
    experts = repo / cv.EXPERTS_DIR
    experts.mkdir(parents=True)
    for env_id in sources:
        (experts / f"{env_id}.safetensors").write_text("expert v1")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "v1"], check=True)
    commit = subprocess.run(
        [*git, "rev-parse", "--short", "HEAD"], check=True, capture_output=True, text=True
    ).stdout.strip()
    row = {
        "reward_file": "r.safetensors",
        "target": "T-v0",
        "reward_sha256": "ab",
        "expert_sample": "the reward file's expert sample",
    }
    # A reward file without an expert sample: checked on its sources' shipped experts.
    rolled = {
        **row,
        "reward_file": "shipped.safetensors",
        "expert_sample": "rollouts of the shipped source experts (the file holds no sample)",
    }
    rows = [
        {**row, "measured_at": commit},
        {**row, "target": "U-v0", "measured_at": commit + "+uncommitted changes"},
        {"reward_file": "r.safetensors", "target": "V-v0", "measured_at": commit},  # no hash
        {**rolled, "measured_at": commit},
    ]
    both = [("r.safetensors", "T-v0", "ab"), ("shipped.safetensors", "T-v0", "ab")]
    assert list(cv.reusable_rows(rows, repo)) == both
    (experts / "TraIRLAnt-Legs01Disabled-v0.safetensors").write_text("another task's expert")
    assert list(cv.reusable_rows(rows, repo)) == both  # an expert it did not roll out
    (experts / f"{sources[0]}.safetensors").write_text("expert v2")
    assert list(cv.reusable_rows(rows, repo)) == both[:1]
    code.write_text("v2\n")  # the check's code changed since the row was measured
    assert cv.reusable_rows(rows, repo) == {}


def test_an_interrupted_check_validation_keeps_its_checks_and_the_next_run_goes_on(
    tmp_path, monkeypatch, cheetah_reward_file
):
    import shutil

    import gym_trairl.analysis.check as check

    cv = load_check_validation()
    results = tmp_path / "benchmarks" / "results"
    stages = results / "halfcheetah-cpu" / "stages"
    stages.mkdir(parents=True)
    rows = []
    for seed in range(3):
        reward = stages / f"train-trairl-seed{seed}.reward.safetensors"
        shutil.copy(cheetah_reward_file, reward)
        rows.append(
            {
                "suite": "halfcheetah",
                "role": "test",
                "tag": None,
                "method": "trairl",
                "seed": seed,
                "target": "TraIRLHalfCheetah-NoDisability-v0",
                "reward_file": str(reward.relative_to(tmp_path)),
                "return": 100.0 * seed,
                "oracle_mean": 1000.0,
                "ratio": 0.1 * seed,
            }
        )
    monkeypatch.setattr(cv, "finished_transfers", lambda *a: [dict(r) for r in rows])
    monkeypatch.setattr(check, "shipped_expert_states", lambda env_id: None)
    monkeypatch.setattr(cv, "code_unchanged_since", lambda commit, repo, paths=(): True)
    figures = {
        "w1_ratio_critic": 1.0,
        "reward_gap_ratio": 0.5,
        "verdict": "likely",
        "threshold": 1.5,
        "expert_sample": {"from": "test"},
    }
    calls = []

    def fake_check(model, target, expert_states, explore):
        calls.append(target)
        if len(calls) == 3:
            raise KeyboardInterrupt  # the run is stopped during its third check
        return {**figures, "w1_ratio_exact": 1.0 + len(calls)}

    monkeypatch.setattr(check, "check_transfer", fake_check)
    argv = ["--results-dir", str(results)]
    with pytest.raises(KeyboardInterrupt):
        cv.main(argv)
    saved = json.loads((results / "analysis" / "check.json").read_text())
    assert [r["seed"] for r in saved["transfers"]] == [0, 1]
    assert saved["unchecked"] == 1
    assert (
        "1 finished transfers are not checked yet"
        in (results / "analysis" / "check.md").read_text()
    )

    again = []

    def second_check(model, target, expert_states, explore):
        again.append(target)
        return {**figures, "w1_ratio_exact": 9.0}

    monkeypatch.setattr(check, "check_transfer", second_check)
    data = cv.main(argv)
    assert len(again) == 1  # only the transfer the first run did not finish
    assert [r["w1_ratio"] for r in data["transfers"]] == [2.0, 3.0, 9.0]
    assert data["unchecked"] == 0


def test_check_validation_leaves_a_transfer_without_a_reward_gap_out_of_that_rho():
    cv = load_check_validation()
    rows = [
        {
            "suite": "halfcheetah",
            "ratio": r,
            "w1_ratio": w,
            "w1_ratio_critic": w,
            "reward_gap_ratio": g,
            "verdict": "likely",
        }
        for r, w, g in ((0.1, 1.3, 0.2), (0.5, 1.1, 0.6), (0.9, 0.9, 0.9), (0.3, 1.0, None))
    ]
    rho = cv.summarize(rows)["spearman"]["all transfers"]
    assert rho["w1_ratio (exact)"]["n"] == 4
    assert rho["reward_gap_ratio"] == {"rho": 1.0, "p": pytest.approx(0.0), "n": 3}


def test_check_validation_pairs_two_learners_on_one_reward_and_scores_against_their_mean(
    tmp_path,
):
    cv = load_check_validation()
    results = tmp_path / "results"
    target = "TraIRLHalfCheetah-NoDisability-v0"

    def stage(folder, name, mean, seed):
        path = results / folder / "stages" / f"{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        record = {"target": target, "seed": seed, "evaluation": {"mean": mean}}
        path.write_text(json.dumps({"stage": name, "result": record}))

    for seed, oracle in enumerate((900.0, 1100.0)):  # oracle mean 1000
        stage(
            "halfcheetah-cpu", f"transfer-oracle-halfcheetah-nodisability-seed{seed}", oracle, seed
        )
    stage("halfcheetah-cpu", "transfer-oracle-halfcheetah-nodisability-seed0-try1", 1200.0, 1000)
    rows = []
    for seed, (first, second, gap) in enumerate(
        ((100.0, 300.0, 0.1), (500.0, 700.0, 0.5), (900.0, 800.0, 0.9))
    ):
        reward = (
            results / "halfcheetah-cpu" / "stages" / f"train-trairl-seed{seed}.reward.safetensors"
        )
        reward.write_bytes(f"reward {seed}".encode())
        name = f"transfer-trairl-halfcheetah-nodisability-seed{seed}"
        stage("halfcheetah-cpu-best2", name, first, seed)
        stage("halfcheetah-cpu-best2", name + "-try1", second, seed + 1000)
        rows.append(
            {  # the checked transfer that is the pair's learner 0
                "target": target,
                "method": "trairl",
                "seed": seed,
                "return": first,
                "verdict": "likely",
                "w1_ratio": 1.0,
                "reward_gap_ratio": gap,
            }
        )
    stage("halfcheetah-cpu-best2", "transfer-rime-halfcheetah-nodisability-seed0-try1", 1.0, 0)

    pairs = cv.retest_pairs(results, "cpu")
    # The rime try without its candidate 0 is no pair; the oracle's pair is normalized by
    # the mean of the oracle's candidate-0 seeds, as the learned rewards' are.
    assert [(p["method"], p["seed"]) for p in pairs] == [
        ("oracle", 0),
        ("trairl", 0),
        ("trairl", 1),
        ("trairl", 2),
    ]
    assert pairs[0]["ratios"] == pytest.approx([0.9, 1.2])
    assert pairs[0]["reward_sha256"] is None
    assert pairs[1]["ratios"] == pytest.approx([0.1, 0.3])
    assert pairs[1]["learner_seeds"] == [0, 1000]

    summary = cv.summarize_retest(pairs, rows)
    learned = summary["learned_rewards"]
    assert learned["pairs"] == 3
    assert learned["spearman_between_learners"]["rho"] == pytest.approx(1.0)
    assert learned["mean_abs_difference"] == pytest.approx((0.2 + 0.2 + 0.1) / 3)
    gap = summary["check_against_both_learners"]["reward_gap_ratio"]
    assert gap["mean of both learners"]["rho"] == pytest.approx(1.0)
    assert gap["mean of both learners"]["n"] == 3
    # A constant score has no rank correlation.
    assert (
        summary["check_against_both_learners"]["w1_ratio (exact)"]["learner 0 alone"]["rho"] is None
    )
    assert summary["oracle"]["pairs"] == 1


def test_check_validation_finds_each_transfer_once_with_the_oracle_its_table_uses(tmp_path):
    cv = load_check_validation()
    results = tmp_path / "benchmarks" / "results"
    none = "TraIRLHalfCheetah-NoDisability-v0"

    def stage(folder, name, mean):
        path = results / folder / "stages" / f"{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"result": {"target": none, "evaluation": {"mean": mean}}}))

    def reward(folder, name):
        path = results / folder / "stages" / f"{name}.reward.safetensors"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"r")

    for seed, mean in enumerate((900.0, 1100.0)):
        stage("halfcheetah-cpu", f"transfer-oracle-halfcheetah-nodisability-seed{seed}", mean)
    # A second oracle candidate is not part of the table's oracle mean.
    stage("halfcheetah-cpu", "transfer-oracle-halfcheetah-nodisability-seed0-try1", 9000.0)
    reward("halfcheetah-cpu", "train-trairl-seed0")
    stage("halfcheetah-cpu", "transfer-trairl-halfcheetah-nodisability-seed0", 500.0)
    # transfer_candidates=2 under a tag: candidate 0 is the same transfer (counted once),
    # its reward is the untagged training's.
    stage("halfcheetah-cpu-best2", "transfer-trairl-halfcheetah-nodisability-seed0", 500.0)
    stage("halfcheetah-cpu-best2", "transfer-trairl-halfcheetah-nodisability-seed0-try1", 700.0)
    # A transfer-only tag with a different outcome is a row of its own.
    stage("halfcheetah-cpu-no-shaping", "transfer-trairl-halfcheetah-nodisability-seed0", 300.0)
    # A single-source suite takes its NoDisability oracle from the halfcheetah suite.
    reward("halfcheetah-single-none-cpu", "train-trairl-seed0")
    stage("halfcheetah-single-none-cpu", "transfer-trairl-halfcheetah-nodisability-seed0", 800.0)

    rows = cv.finished_transfers(results, "cpu")
    got = sorted((r["suite"], r["tag"] or "", r["ratio"]) for r in rows)
    assert got == [
        ("halfcheetah", "", pytest.approx(0.5)),
        ("halfcheetah", "no-shaping", pytest.approx(0.3)),
        ("halfcheetah-single-none", "", pytest.approx(0.8)),
    ]
    tagged = next(r for r in rows if r["tag"] == "no-shaping")
    assert tagged["reward_file"].endswith(
        "halfcheetah-cpu/stages/train-trairl-seed0.reward.safetensors"
    )
    pairs = cv.retest_pairs(results, "cpu")
    assert [(p["method"], p["ratios"]) for p in pairs] == [
        ("oracle", [pytest.approx(0.9), pytest.approx(9.0)]),
        ("trairl", [pytest.approx(0.5), pytest.approx(0.7)]),
    ]


def test_the_extended_assistive_suite_is_the_appendix_experiment_with_shipped_experts():
    from gym_trairl.experts import load_manifest

    runner = load_runner()
    suite = runner.SUITES["assistive-extended"]
    assert len(suite.sources) == 8 and len(suite.targets) == 4
    assert not set(suite.sources) & set(suite.targets)
    assert all(t.startswith("TraIRLDrinking-") for t in suite.targets)
    assert set(suite.sources) | set(suite.targets) <= set(load_manifest())
    assert suite.paper["TraIRL"]["TraIRLDrinking-Static-v0"] == 29.8
    assert suite.paper["Expert"]["TraIRLScratchItch-TremorWristDisabled-v0"] == -2.9


def test_ratios_to_a_non_positive_oracle_return_are_not_reported():
    runner = load_runner()
    summary = runner.summary
    assert summary._ratio(-81.0, -14.0) is None and summary._ratio(3.0, 0.0) is None
    assert summary._ratio(2.0, 4.0) == 0.5
    assert summary.format_ratio(None) == "n/a" and summary.format_ratio(0.456) == "0.46"


def test_train_only_reports_the_source_learners_as_the_table_scores_them(smoke_run, capsys):
    runner, _, argv, data = smoke_run
    capsys.readouterr()
    report = runner.main([*argv, "--train-only"])["sources"]
    out = capsys.readouterr().out
    assert "stages to run" not in out and "| TraIRL | 0 |" in out
    seed0 = report["TraIRL"][0]
    for env_id, cell in data["rows"]["TraIRL"]["sources"].items():
        assert seed0["sources"][env_id]["mean"] == pytest.approx(cell["per_seed"][0])
    # The score is the one the table's reward selection ranks seeds by.
    assert seed0["score"] == pytest.approx(data["selection"]["TraIRL"]["scores"][0])
    with pytest.raises(SystemExit):
        runner.main([*argv, "--train-only", "--table-only"])


def test_train_only_plans_the_trainings_and_no_transfer(tmp_path):
    runner = load_runner()
    methods = ("TraIRL", "RIME")
    _, _, stages = runner.plan(
        "ant", "cpu", 2, methods, {}, None, tmp_path / "work", tmp_path / "results"
    )
    assert runner.method_stage_names(stages, methods, ()) == {
        f"train-{m}-seed{s}" for m in ("trairl", "rime") for s in (0, 1)
    }


def test_the_demonstration_resets_of_a_recipe_reach_its_sources_not_its_transfers(tmp_path):
    runner = load_runner()
    over = {"learner_demo_reset": 0.5, "learner_log_std_init": -1.0}
    for mode in ("recipe", "preset"):
        assert "learner_demo_reset" not in runner.transfer_overrides(over, mode)
    assert runner.transfer_overrides(over, "recipe") == {"learner_log_std_init": -1.0}
    _, _, stages = runner.plan(
        "smoke", "smoke", 1, ("TraIRL",), {"learner_demo_reset": 0.5}, "demo", tmp_path, tmp_path
    )
    train = next(s for s in stages if s.name == "train-trairl-seed0")
    assert train.args[4]["learner_demo_reset"] == 0.5
    oracle = next(s for s in stages if s.name.startswith("transfer-oracle"))
    assert "-demo" not in str(oracle.folder)  # the preset's oracle serves


def test_a_tagged_table_reports_its_own_rewards_check_not_the_untagged_one(tmp_path):
    """A stage of the same name in the untagged folder checked another recipe's reward."""
    from types import SimpleNamespace

    runner = load_runner()
    suite = runner.SUITES["smoke"]
    base, own = tmp_path / "base", tmp_path / "own"
    base.mkdir(), own.mkdir()

    def write(folder, method, source, mean):
        record = {"result": {"evaluation": {"mean": mean}}}
        name = runner.retrain_stage_name(method, source, 0)
        (folder / f"{name}.json").write_text(json.dumps(record))

    for source in suite.sources:
        write(base, "TraIRL", source, 10.0)  # the untagged recipe's reward
        write(base, "oracle", source, 100.0)  # the oracle's check serves every tag
    stages = [
        SimpleNamespace(name="transfer-oracle-x-seed0", folder=base),
        SimpleNamespace(name="transfer-trairl-x-seed0", folder=own),
    ]
    assert runner.retrain_results(suite, 1, ("TraIRL",), stages) == {}
    for source in suite.sources:
        write(own, "TraIRL", source, 50.0)
    cells = runner.retrain_results(suite, 1, ("TraIRL",), stages)["TraIRL"]
    assert {c["per_seed"][0] for c in cells.values()} == {50.0}
    assert {c["over_oracle_per_seed"][0] for c in cells.values()} == {0.5}


def test_the_retrain_check_retrains_each_reward_in_its_sources_against_their_oracles(
    smoke_run, tmp_path
):
    import shutil

    runner, root, argv, _ = smoke_run
    shutil.copytree(root, tmp_path / "bench")
    copy = [a.replace(str(root), str(tmp_path / "bench")) for a in argv]
    data = runner.main([*copy, "--methods", "TraIRL", "--retrain-check"])
    stages = tmp_path / "bench" / "results" / "smoke-smoke" / "stages"
    for name in ("trairl", "oracle"):
        for source in ("halfcheetah-reardisabled", "halfcheetah-frontdisabled"):
            assert (stages / f"retrain-{name}-{source}-seed0.json").exists()
    cells = data["rows"]["TraIRL"]["retrain_check"]
    assert set(cells) == set(data["sources"])
    for cell in cells.values():
        assert len(cell["per_seed"]) == len(cell["oracle_per_seed"]) == 1
    assert (
        "Source re-training check"
        in (tmp_path / "bench" / "results" / "smoke_transfer_smoke.md").read_text()
    )
    # A later table without the flag still reports the checks that have finished.
    again = runner.main([*copy, "--methods", "TraIRL", "--table-only"])
    assert again["rows"]["TraIRL"]["retrain_check"] == cells
    with pytest.raises(SystemExit, match="a cross-domain suite's source is its target"):
        runner.plan(
            "smoke-one-shot",
            "smoke",
            1,
            ("One-shot (TraIRL)",),
            {},
            None,
            tmp_path,
            tmp_path,
            retrain_check=True,
        )
