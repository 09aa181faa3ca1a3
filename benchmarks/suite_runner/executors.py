"""Running stages: a :class:`Stage` and its committed record, worker processes pinned to
cores, Ray tasks, and the claim files that let two invocations share a results folder."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import socket
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np
from common import machine, one_core

from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic

# -- the driver ---------------------------------------------------------------------------


class Stage:
    def __init__(
        self, name: str, folder: Path, fn, args: tuple, needs=(), budget: str = "", present=None
    ):
        self.name, self.folder, self.fn, self.args = name, folder, fn, args
        self.needs, self.budget = tuple(needs), budget
        #: Cores the stage holds while it runs: a training's learner workers
        #: (``--learner-workers``), 1 for any other stage.
        self.cores = 1
        # ``present()``: whether what the stage left in the work dir (not committed, e.g.
        # the demonstration datasets) is still there; a stage whose record exists but whose
        # work-dir output is gone (a fresh machine) runs again.
        self.present = present

    @property
    def path(self) -> Path:
        return self.folder / f"{self.name}.json"

    def done(self) -> bool:
        return self.path.exists() and (self.present is None or self.present())

    def load(self) -> dict:
        return json.loads(self.path.read_text())

    # -- claims: one invocation runs a stage, another one beside it waits ----------------
    @property
    def claim_path(self) -> Path:
        return self.folder / f"{self.name}.claim"

    def claim(self) -> bool:
        """Claim the stage for this invocation (its host and process id, written
        atomically); False where a live invocation holds it. A claim of a process that no
        longer runs on this host is taken over; one of another host is taken as live."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.claim_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if self.claim_owner_alive():
                    return False
                # Stale: move it aside first, so that of two invocations taking it over at
                # once only one succeeds (the other's rename finds nothing).
                aside = self.claim_path.with_name(f"{self.claim_path.name}.stale-{os.getpid()}")
                try:
                    os.rename(self.claim_path, aside)
                except FileNotFoundError:
                    return False
                aside.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                json.dump({"host": socket.gethostname(), "pid": os.getpid()}, f)
            return True
        return False

    def claim_owner(self) -> dict | None:
        """The claim's ``{"host", "pid"}``; None where there is none (or it is being
        written: an empty file reads as held by an unknown owner, ``{}``)."""
        try:
            text = self.claim_path.read_text()
        except FileNotFoundError:
            return None
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return {}

    @staticmethod
    def _this_process(owner: dict) -> bool:
        return owner.get("host") == socket.gethostname() and owner.get("pid") == os.getpid()

    def claim_owner_alive(self) -> bool:
        owner = self.claim_owner()
        if owner is None:
            return False
        if not owner or owner.get("host") != socket.gethostname():
            return True
        if self._this_process(owner):
            return False  # this very invocation, interrupted before: its claim is stale
        try:
            os.kill(int(owner["pid"]), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def release(self) -> None:
        """Remove this invocation's claim (never another's)."""
        owner = self.claim_owner()
        if owner and self._this_process(owner):
            self.claim_path.unlink(missing_ok=True)

    def save(self, output: dict, elapsed: float, meta: dict) -> None:
        """Write the stage's files and record; the record's machine fields are those the
        stage ran at (``output["ran_at"]``) where known, else ``meta`` (the invocation's:
        a Ray node outside the repository knows no commit)."""
        ran_at = {k: v for k, v in output.get("ran_at", {}).items() if v}
        for fname, data in output.get("files", {}).items():
            write_bytes_atomic(self.folder / f"{self.name}.{fname}", data)
        # A stage resumed from a checkpoint ran partly in an earlier process: its own
        # cumulative wall time (trainings and transfers record it) counts that part too.
        elapsed = max(elapsed, float(output["result"].get("wall_time_s") or 0.0))
        record = {
            "stage": self.name,
            "result": output["result"],
            "wall_clock_s": round(elapsed, 1),
            "files": sorted(f"{self.name}.{f}" for f in output.get("files", {})),
            **meta,
            **ran_at,
        }
        write_json_atomic(self.path, record)


def _timed(fn, *args):
    """Run a stage in the worker, timed; its output's ``"ran_at"`` is :func:`machine` in the
    worker's process at the stage's start: the commit and date of the code the stage ran,
    not those of the invocation that planned it."""
    ran_at = machine()
    started = time.monotonic()
    output = fn(*args)
    return {**output, "ran_at": ran_at}, time.monotonic() - started


def _on_cores(slot: int, cores: list[int], fn, *args):
    """A local stage in its own process: pinned to ``cores`` (modulo the cores there are)
    with a torch thread per core, its progress bar on line ``slot`` (refreshed at most twice a
    minute), timed. A training runs its learners in one worker process per core
    (``TRAIRL_LEARNER_WORKERS``), each pinned to one of them."""
    if hasattr(os, "sched_setaffinity"):
        usable = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {usable[c % len(usable)] for c in cores})
    one_core(None)
    if len(cores) > 1:  # the reward side's updates use the cores the learners wait on
        import torch

        torch.set_num_threads(len(cores))
    os.environ["TRAIRL_LEARNER_WORKERS"] = str(len(cores))
    os.environ.setdefault("TQDM_POSITION", str(slot))
    os.environ.setdefault("TQDM_MININTERVAL", "30")
    return _timed(fn, *args)


#: Third-party libraries a stage's process finds imported: they do not change while a
#: benchmark runs, and importing them (torch, SB3, MuJoCo) took ~3.4 s of CPU per stage.
#: Not JAX, which must not be imported before a fork; not gym_trairl or the runner, so
#: that each stage imports the project's code as it is when the stage starts.
PRELOADED = ("numpy", "scipy.stats", "torch", "gymnasium", "mujoco", "stable_baselines3")


def stage_processes(workers: int) -> ProcessPoolExecutor:
    """``workers`` worker processes, a fresh one per stage (``max_tasks_per_child=1``): a
    stage runs the project's code as it is when the stage starts, never a mix of modules
    imported at different times. Where the platform has it, each is forked from a server
    that imported :data:`PRELOADED` once (multiprocessing's ``forkserver``); else spawned."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(list(PRELOADED))
    else:
        context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(workers, mp_context=context, max_tasks_per_child=1)


def _on_one_thread(cores: int, fn, *args):
    """A Ray task of ``cores`` CPUs: one torch thread; a training runs its learners in
    that many worker processes. Ray's CPU accounting keeps the cores apart."""
    one_core(None)
    os.environ["TRAIRL_LEARNER_WORKERS"] = str(cores)
    return fn(*args)


class RayExecutor:
    """Stages as Ray tasks, one CPU each, on the cluster at ``address`` (``"auto"``, or
    ``HOST:PORT``; ``None`` starts a local Ray instance). ``submit`` returns a
    ``concurrent.futures.Future``, so the driver schedules them as it does local workers;
    results come back to the driver, which alone writes the stage files.
    """

    def __init__(self, address: str | None = None, **init_kwargs):
        try:
            import ray
        except ImportError as error:
            raise SystemExit(
                "--ray-address needs Ray: pip install 'gym_trairl[distributed]'"
            ) from error
        self._ray = ray
        if not ray.is_initialized():
            ray.init(address=address, **init_kwargs)
        # The cluster's workers need not have this package on their path: send the stage
        # functions by value, with every module of the package (gym_trairl itself must be
        # installed there).
        for name in (__name__.partition(".")[0], "common"):
            ray.cloudpickle.register_pickle_by_value(sys.modules[name])
        self._remote = ray.remote(num_cpus=1)(_on_one_thread)

    def submit(self, fn, *args, cores: int = 1):
        return self._remote.options(num_cpus=cores).remote(cores, fn, *args).future()

    def shutdown(self, cancel_futures: bool = False) -> None:
        """Leave the cluster running: it is not ours to stop."""


#: Seconds between looks at the stages another invocation runs.
CLAIM_POLL_S = 30.0


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _kind(name: str) -> str:
    return name.rsplit("-seed", 1)[0]


def run_stages(
    stages: list[Stage], workers: int, meta: dict, executor=None, first_core: int = 0
) -> None:
    """Run every stage not yet done, ``workers`` at a time, each after the ones it needs.

    A stage another live invocation has claimed (:meth:`Stage.claim`) is left to it: this
    one runs what does not need it meanwhile and returns once its record is there too (or
    runs it itself if that invocation stops first). The stages that others need (the
    demonstrations, the trainings) start first, each group in planned order: the transfers
    of a method wait for its training, so a slow training started late would hold up the
    whole invocation."""
    needed = {n for s in stages for n in s.needs}
    # sorted() keeps the planned order within each group.
    todo = {s.name: s for s in sorted(stages, key=lambda s: s.name not in needed) if not s.done()}
    if not todo:
        return
    by_name = {s.name: s for s in stages}
    elsewhere: set[str] = set()  # claimed by another invocation, not yet done
    print(f"[benchmark] {len(todo)} stages to run, {workers} at a time", flush=True)
    own = executor is None
    if own:
        executor = stage_processes(workers)
    free_slots = list(range(workers))  # a running local stage holds a slot per core
    slot_of: dict = {}
    running: dict = {}
    if own:
        # Stopped (Ctrl-C, SIGTERM): stop the workers too; their stages resume from their
        # checkpoints on the next invocation.
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    # Wall-clock of finished stages of each kind (the name without its seed): the ETA.
    durations: dict[str, list[float]] = {}
    for stage in stages:
        if stage.done():
            durations.setdefault(_kind(stage.name), []).append(stage.load()["wall_clock_s"])
    try:
        while todo or running or elsewhere:
            for name in list(elsewhere):
                if by_name[name].done():
                    elsewhere.discard(name)
                    print(f"[stage] {name} done by another invocation", flush=True)
                elif not by_name[name].claim_owner_alive():
                    elsewhere.discard(name)  # its owner stopped: this invocation may run it
                    todo[name] = by_name[name]
            for name, stage in list(todo.items()):
                cores = min(stage.cores, workers)
                if sum(min(by_name[n].cores, workers) for n in running.values()) + cores > workers:
                    break  # in planned order: a training waits for its cores to be free
                busy = running.values()
                if all(n not in todo and n not in busy and n not in elsewhere for n in stage.needs):
                    if stage.done():  # finished meanwhile by an invocation beside this one
                        del todo[name]
                        continue
                    if not stage.claim():
                        owner = stage.claim_owner() or {}
                        print(
                            f"[stage] {name} is running in another invocation (host "
                            f"{owner.get('host', '?')}, pid {owner.get('pid', '?')}): left to it",
                            flush=True,
                        )
                        elsewhere.add(name)
                        del todo[name]
                        continue
                    args = tuple(a() if callable(a) else a for a in stage.args)
                    if own:
                        slots = [free_slots.pop(0) for _ in range(cores)]
                        future = executor.submit(
                            _on_cores, slots[0], [first_core + k for k in slots], stage.fn, *args
                        )
                        slot_of[future] = slots
                    else:
                        extra = {"cores": cores} if cores > 1 else {}  # RayExecutor's
                        future = executor.submit(_timed, stage.fn, *args, **extra)
                    running[future] = name
                    del todo[name]
                    seen = durations.get(_kind(name))
                    eta = f", ETA {np.mean(seen) / 60:.0f} min" if seen else ""
                    print(f"[stage] {name} started ({stage.budget}{eta})", flush=True)
            if not running:
                if not todo and not elsewhere:
                    break  # the last stages were another invocation's, and are done
                if not elsewhere:
                    # Nothing runs and nothing is awaited elsewhere, yet no stage could
                    # start: they need each other (a planning error, not a wait).
                    raise RuntimeError(f"stages that need each other: {sorted(todo)}")
                time.sleep(CLAIM_POLL_S)
                continue
            timeout = CLAIM_POLL_S if elsewhere else None
            finished, _ = wait(list(running), timeout=timeout, return_when=FIRST_COMPLETED)
            for future in finished:
                name = running.pop(future)
                if future in slot_of:
                    free_slots += slot_of.pop(future)
                stage = by_name[name]
                try:
                    output, elapsed = future.result()
                    stage.save(output, elapsed, meta)
                finally:
                    stage.release()
                durations.setdefault(_kind(name), []).append(elapsed)
                print(f"[stage] {name} done in {elapsed / 60:.1f} min", flush=True)
    except KeyboardInterrupt:
        if own:
            for process in list(getattr(executor, "_processes", {}).values()):
                process.terminate()
        print("[benchmark] interrupted: the unfinished stages resume next time", flush=True)
        raise
    finally:
        for name in running.values():
            by_name[name].release()
        if own:
            executor.shutdown(cancel_futures=True)
            signal.signal(signal.SIGTERM, previous)
