"""Where a training's source learners run: in its own process, in worker processes (each
pinned to a core), or as Ray actors.

The learners take most of a training's wall time (76-88 % on HalfCheetah and Ant, the
``learner_time_s`` of the training logs), and each source's learner only needs the reward
of the iteration, so :class:`~gym_trairl.irl.loop.IRLLoop` runs them side by side while the
reward update (the encoder, critic and reward) stays in the training's process. Each
iteration the loop sends every learner the reward's parameters (a pickled
:class:`~gym_trairl.rewards.RewardModel`) and receives the rollouts it collected.

* :class:`InProcessLearners` (``workers=1``): every learner in the training's process;
* :class:`ProcessLearners` (``workers=N``): learner ``i`` in worker process ``i % N``, each
  worker pinned to a core of the training's (``os.sched_getaffinity``) with one torch
  thread;
* :class:`RayLearners` (``ray_address``): the workers as Ray actors of one CPU each, on a
  local Ray instance or an existing cluster (the ``distributed`` extra).

A worker process imports the script that started it (multiprocessing's ``forkserver`` or
``spawn``), so a script that starts workers must guard its code with
``if __name__ == "__main__":`` (``trairl train`` does).

**The same seed gives the same reward file** whichever is used: each learner draws from
random number generators of its own (Python's, numpy's global and torch's, seeded from its
seed when it is built and swapped in around each of its calls, :class:`LearnerHost`) and
runs on one torch thread, in a worker as in the training's process; the results come back
in source order.

**A worker that dies** (killed, out of memory) stops the training with
:class:`LearnerWorkerDied`, naming the source; the run resumes from its last checkpoint
(written after every iteration), losing at most the iteration in progress.
"""

from __future__ import annotations

import os
import pickle
import random
import signal
import tempfile
import traceback
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class LearnerSpec:
    """What builds one source's learner, in whichever process it runs (picklable).

    Attributes:
        source: the source's env ID (for messages).
        env: the task (an env ID, or a picklable callable returning a new env).
        config: the training's configuration.
        seed: the learner's seed.
        reward_fn: the reward it starts on.
        log_dir: where its SB3 logs and Monitor file go (on the machine that runs it).
        reset_states: expert states for ``learner_demo_reset`` (else ``None``).
        clone: ``(states, actions, steps)`` of ``learner_bc_steps`` (else ``None``).
        label: how messages name it (default: ``source i (its env ID)``).
    """

    source: str
    env: Any
    config: Any
    seed: int
    reward_fn: Any
    log_dir: Path | None = None
    reset_states: np.ndarray | None = None
    clone: tuple[np.ndarray, np.ndarray, int] | None = None
    label: str | None = None


def build_learner(spec: LearnerSpec):
    """The :class:`~gym_trairl.learners.learner.Learner` of ``spec``, with Python's, numpy's
    and torch's global generators seeded from its seed first (so that it draws the same
    numbers in any process)."""
    import torch

    from gym_trairl.learners.learner import Learner

    random.seed(spec.seed)
    np.random.seed(spec.seed % 2**32)
    torch.manual_seed(spec.seed)
    learner = Learner(
        spec.env,
        spec.config,
        seed=spec.seed,
        reward_fn=spec.reward_fn,
        log_dir=spec.log_dir,
        reset_states=spec.reset_states,
    )
    if spec.clone is not None:
        states, actions, steps = spec.clone
        learner.clone_behaviour(states, actions, steps=steps)
    return learner


def _global_rng_state() -> tuple:
    import torch

    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def _set_global_rng_state(state: tuple) -> None:
    import torch

    random.setstate(state[0])
    np.random.set_state(state[1])
    torch.set_rng_state(state[2])


class LearnerHost:
    """Some of a training's learners, by source index, each run with its own global random
    generators and one torch thread (what makes a learner's numbers independent of where
    it runs and of the other learners). The training's process holds one
    (:class:`InProcessLearners`); so does each worker."""

    def __init__(self):
        self.learners: dict[int, Any] = {}
        self._rng: dict[int, tuple] = {}

    def _isolated(self, i: int, fn, *args, **kwargs):
        import torch

        outside, threads = _global_rng_state(), torch.get_num_threads()
        if i in self._rng:
            _set_global_rng_state(self._rng[i])
        torch.set_num_threads(1)
        try:
            return fn(*args, **kwargs)
        finally:
            self._rng[i] = _global_rng_state()
            _set_global_rng_state(outside)
            torch.set_num_threads(threads)

    def build(self, i: int, spec: LearnerSpec) -> int:
        """Build (or replace) learner ``i``; its rollouts per iteration."""
        if i in self.learners:
            self.learners.pop(i).close()
        self._rng.pop(i, None)
        self.learners[i] = self._isolated(i, build_learner, spec)
        return self.learners[i].rollouts_per_iteration

    def run(self, name: str, calls: list[tuple[int, tuple, dict]]) -> list:
        """``getattr(learner i, name)(*args, **kwargs)`` for each ``(i, args, kwargs)``, in
        order; an attribute that is not a method is read instead."""
        results = []
        for i, args, kwargs in calls:
            value = getattr(self.learners[i], name)
            results.append(self._isolated(i, value, *args, **kwargs) if callable(value) else value)
        return results

    def save_bytes(self, i: int) -> dict[str, bytes]:
        """Learner ``i``'s :meth:`~Learner.save` files as ``{suffix: bytes}`` (what a worker
        on another machine sends back to the training's checkpoint)."""
        with tempfile.TemporaryDirectory() as tmp:
            self._isolated(i, self.learners[i].save, Path(tmp) / "learner")
            return {p.name.removeprefix("learner"): p.read_bytes() for p in Path(tmp).iterdir()}

    def load_bytes(self, i: int, files: dict[str, bytes]) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            for suffix, data in files.items():
                (Path(tmp) / f"learner{suffix}").write_bytes(data)
            self._isolated(i, self.learners[i].load, Path(tmp) / "learner")

    def close(self) -> None:
        for learner in self.learners.values():
            learner.close()
        self.learners.clear()


def _dispatch(host: LearnerHost, message: tuple):
    kind, payload = message
    if kind == "build":
        return [host.build(i, spec) for i, spec in payload]
    if kind == "run":
        return host.run(*payload)
    if kind == "save":
        return [host.save_bytes(i) for i in payload]
    if kind == "load":
        return [host.load_bytes(i, files) for i, files in payload]
    raise ValueError(f"unknown learner worker message {kind!r}")


#: The public methods of a Learner: what a :class:`RemoteLearner` forwards as calls (any
#: other attribute is read in the worker).
def _learner_methods() -> frozenset[str]:
    from gym_trairl.learners.learner import Learner

    return frozenset(
        n for n in dir(Learner) if not n.startswith("_") and callable(getattr(Learner, n))
    )


class LearnerWorkerDied(RuntimeError):
    """A learner's worker process or actor stopped (killed, out of memory) mid-training."""


class LearnerGroup:
    """The learners of a training, one per source: ``group[i]`` is source ``i``'s learner
    (a :class:`~gym_trairl.learners.learner.Learner`, or a :class:`RemoteLearner` that
    forwards to it), and :meth:`call` runs one method on every learner at once."""

    def __init__(self, specs: list[LearnerSpec]):
        self.sources = [s.source for s in specs]
        self.labels = [s.label or f"source {i} ({s.source})" for i, s in enumerate(specs)]

    def __len__(self) -> int:
        return len(self.sources)

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __getitem__(self, i: int):
        raise NotImplementedError

    def call(self, name: str, args: list[tuple] | None = None) -> list:
        """``learner.name(*args[i])`` on learner ``i`` for each of ``args``: the first
        ``len(args)`` learners (a training's source learners come before any fresh ones);
        every learner with no arguments when ``args`` is None. Side by side where the
        learners run apart; the results in learner order."""
        raise NotImplementedError

    def replace(self, i: int, spec: LearnerSpec) -> None:
        """Give source ``i`` a new learner built from ``spec`` (re-initialisation)."""
        raise NotImplementedError

    def save(self, prefixes: list[Path]) -> None:
        """Each learner's :meth:`~Learner.save` files at its prefix (a checkpoint)."""
        raise NotImplementedError

    def load(self, prefixes: list[Path]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Close the learners' envs and stop their workers."""


class InProcessLearners(LearnerGroup):
    """Every learner in the training's process, one after another."""

    def __init__(self, specs: list[LearnerSpec]):
        super().__init__(specs)
        self.host = LearnerHost()
        for i, spec in enumerate(specs):
            self.host.build(i, spec)

    def __getitem__(self, i: int):
        return self.host.learners[range(len(self))[i]]

    def call(self, name: str, args: list[tuple] | None = None) -> list:
        args = args if args is not None else [()] * len(self)
        return self.host.run(name, [(i, a, {}) for i, a in enumerate(args)])

    def replace(self, i: int, spec: LearnerSpec) -> None:
        self.host.build(i, spec)

    def save(self, prefixes: list[Path]) -> None:
        self.call("save", [(p,) for p in prefixes])

    def load(self, prefixes: list[Path]) -> None:
        self.call("load", [(p,) for p in prefixes])

    def close(self) -> None:
        self.host.close()


def _write_files(prefix: Path, files: dict[str, bytes]) -> None:
    for suffix, data in files.items():
        Path(f"{prefix}{suffix}").write_bytes(data)


def _read_files(prefix: Path) -> dict[str, bytes]:
    prefix = Path(prefix)
    found = {
        p.name.removeprefix(prefix.name): p.read_bytes()
        for p in prefix.parent.glob(f"{prefix.name}.*")
    }
    if not found:
        raise FileNotFoundError(f"no learner checkpoint files at {prefix}.*")
    return found


class RemoteLearner:
    """Source ``i``'s learner in a worker, seen from the training's process: a method call
    (``log_prob(states, actions)``) or an attribute read (``env_steps``) is answered by the
    worker, one message each way."""

    def __init__(self, group: _WorkerGroup, i: int):
        self._group, self._i = group, i

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self._group.methods:
            return lambda *args, **kwargs: self._group._run_one(self._i, name, args, kwargs)
        return self._group._run_one(self._i, name, (), {})

    def __repr__(self) -> str:
        return f"RemoteLearner({self._group.sources[self._i]!r})"


class _WorkerGroup(LearnerGroup):
    """Learners spread over ``workers`` hosts that answer messages: learner ``i`` on host
    ``i % workers``. A subclass starts the hosts and sends and receives their messages."""

    def __init__(self, specs: list[LearnerSpec], workers: int):
        super().__init__(specs)
        if workers < 1:
            raise ValueError(f"workers must be >= 1, found {workers}")
        self.workers = min(workers, len(specs))
        self.methods = _learner_methods()
        self._started = False  # until every learner is built
        self._start(self.workers)
        self._exchange("build", [[spec] for spec in specs])
        self._started = True

    # -- what a subclass defines
    def _start(self, n: int) -> None:
        raise NotImplementedError

    def _send(self, host: int, message: tuple) -> Any:
        raise NotImplementedError

    def _receive(self, host: int, ticket: Any) -> list:
        raise NotImplementedError

    # -- the exchange
    def _host_of(self, i: int) -> int:
        return i % self.workers

    def _exchange(self, kind: str, per_learner: list) -> list:
        """Send each host the items of its learners (``per_learner[i]``: a list of items
        of learner i), all at once, then gather the answers back into source order."""
        batches: dict[int, list] = {}
        for i, items in enumerate(per_learner):
            if items:
                batches.setdefault(self._host_of(i), []).extend((i, item) for item in items)
        tickets = {
            h: self._send(h, (kind, self._payload(kind, batch))) for h, batch in batches.items()
        }
        out: dict[int, Any] = {}
        failed = None  # a learner's error, raised once every host has answered
        for h, batch in batches.items():
            try:
                results = self._receive(h, tickets[h])
            except LearnerWorkerDied:
                raise
            except Exception as error:
                failed = failed or error
                continue
            for (i, _), result in zip(batch, results, strict=True):
                out[i] = result
        if failed is not None:
            raise failed
        return [out[i] for i in sorted(out)]

    @staticmethod
    def _payload(kind: str, batch: list) -> Any:
        """A host's message body: ``(name, [(i, args, kwargs)])`` to run a method,
        ``[i]`` to save, ``[(i, spec or files)]`` to build or load."""
        if kind == "run":
            return batch[0][1][0], [(i, args, kwargs) for i, (_, args, kwargs) in batch]
        if kind == "save":
            return [i for i, _ in batch]
        return batch

    def _run_one(self, i: int, name: str, args: tuple, kwargs: dict):
        per = [[] for _ in range(len(self))]
        per[i] = [(name, args, kwargs)]
        return self._exchange("run", per)[0]

    def __getitem__(self, i: int):
        return RemoteLearner(self, range(len(self))[i])

    def call(self, name: str, args: list[tuple] | None = None) -> list:
        args = args if args is not None else [()] * len(self)
        return self._exchange("run", [[(name, tuple(a), {})] for a in args])

    def replace(self, i: int, spec: LearnerSpec) -> None:
        per = [[] for _ in range(len(self))]
        per[i] = [spec]
        self._exchange("build", per)

    def save(self, prefixes: list[Path]) -> None:
        files = self._exchange("save", [[None] for _ in prefixes])
        for prefix, data in zip(prefixes, files, strict=True):
            _write_files(prefix, data)

    def load(self, prefixes: list[Path]) -> None:
        self._exchange("load", [[_read_files(p)] for p in prefixes])

    def _died(self, host: int, how: str) -> LearnerWorkerDied:
        mine = [label for i, label in enumerate(self.labels) if self._host_of(i) == host]
        self.close()
        hint = ""
        if not self._started:
            hint = (
                " A script that starts workers must guard its code with "
                '`if __name__ == "__main__":` (the workers are spawned and import it).'
            )
        return LearnerWorkerDied(
            f"the learner of {', '.join(mine)} stopped: its worker {how}. The run's last "
            f"checkpoint is intact: resume it (resume=True, trairl train --resume).{hint}"
        )


def _serve(connection, core: int | None) -> None:
    """A worker process: pinned to ``core``, one torch thread, answering messages."""
    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)  # numpy's BLAS and OpenMP: one thread on the one core
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the training's process stops its workers
    host = LearnerHost()
    while True:
        try:
            message = pickle.loads(connection.recv_bytes())
        except (EOFError, OSError):
            break
        if message is None:
            break
        try:
            reply = ("ok", _dispatch(host, message))
        except Exception as error:  # sent back: the training raises it, naming the source
            reply = ("error", error, traceback.format_exc())
        try:
            data = pickle.dumps(reply)
        except Exception as error:
            data = pickle.dumps(("error", RuntimeError(repr(error)), traceback.format_exc()))
        connection.send_bytes(data)
    host.close()


#: What the server that forks the worker processes imports once (multiprocessing's
#: ``forkserver``): each worker then starts in a fraction of a second instead of importing
#: them (~2.5 s of CPU). Not JAX, which must not be imported before a fork.
PRELOADED = ("numpy", "torch", "gymnasium", "mujoco", "stable_baselines3")


def _context():
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOADED))
    return context


#: Seconds between looks at whether a silent worker is still alive.
_POLL_S = 0.5


class ProcessLearners(_WorkerGroup):
    """The learners in ``workers`` worker processes (forked from a server that imported
    :data:`PRELOADED`, or spawned where there is none), worker ``k`` pinned to the ``k``-th
    core the training may use (modulo their number)."""

    def __init__(self, specs: list[LearnerSpec], workers: int):
        self._processes: list = []
        self._connections: list = []
        super().__init__(specs, workers)

    def _start(self, n: int) -> None:
        context = _context()
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        for k in range(n):
            ours, theirs = context.Pipe()
            core = cores[k % len(cores)] if cores else None
            process = context.Process(
                target=_serve, args=(theirs, core), daemon=True, name=f"learners-{k}"
            )
            process.start()
            theirs.close()
            self._processes.append(process)
            self._connections.append(ours)

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids (worker ``k`` holds learners ``k, k + workers, ...``)."""
        return [p.pid for p in self._processes]

    def _send(self, host: int, message: tuple) -> None:
        if not self._connections:
            raise RuntimeError("the learner workers were stopped (close())")
        try:
            self._connections[host].send_bytes(pickle.dumps(message))
        except (BrokenPipeError, ConnectionResetError, OSError) as error:
            raise self._died(host, self._how(host)) from error

    def _how(self, host: int) -> str:
        process = self._processes[host]
        process.join(timeout=1.0)
        code = process.exitcode
        if code is None:
            return "stopped answering"
        if code < 0:
            return f"process died (killed by {signal.Signals(-code).name})"
        return f"process died (exit code {code})"

    def _receive(self, host: int, ticket: None) -> list:
        connection, process = self._connections[host], self._processes[host]
        while not connection.poll(_POLL_S):
            if not process.is_alive() and not connection.poll(0):
                raise self._died(host, self._how(host))
        try:
            status, *rest = pickle.loads(connection.recv_bytes())
        except (EOFError, ConnectionResetError, OSError) as error:
            raise self._died(host, self._how(host)) from error
        if status == "error":
            error, remote = rest
            error.add_note(f"in the learner worker {host}:\n{remote}")
            raise error
        return rest[0]

    def close(self) -> None:
        for connection in self._connections:
            with suppress(OSError):
                connection.send_bytes(pickle.dumps(None))
        for process in self._processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=5)
        for connection in self._connections:
            connection.close()
        self._connections, self._processes = [], []

    def __del__(self):
        if getattr(self, "_processes", None):
            self.close()


class _LearnerActor:
    """A Ray actor hosting learners (one CPU, one torch thread)."""

    def __init__(self):
        import torch

        torch.set_num_threads(1)
        self.host = LearnerHost()

    def handle(self, message: tuple):
        return _dispatch(self.host, message)


class RayLearners(_WorkerGroup):
    """The learners in ``workers`` Ray actors of one CPU each, on the Ray instance this
    process is connected to (or one ``ray.init(address=ray_address)`` connects to, or a
    new local one when the address is ``None``). Needs ``gym_trairl[distributed]``, and
    gym_trairl installed on the cluster's nodes; each actor writes its learners' SB3 logs
    on the node that runs it."""

    def __init__(self, specs: list[LearnerSpec], workers: int, address: str | None = None):
        try:
            import ray
        except ImportError as error:
            raise ImportError(
                "learners as Ray actors need Ray: pip install 'gym_trairl[distributed]'"
            ) from error
        self._ray = ray
        if not ray.is_initialized():
            ray.init(address=address)
        self._actors: list = []
        super().__init__(specs, workers)

    def _start(self, n: int) -> None:
        actor = self._ray.remote(num_cpus=1)(_LearnerActor)
        self._actors = [actor.remote() for _ in range(n)]

    def _send(self, host: int, message: tuple):
        if not self._actors:
            raise RuntimeError("the learner actors were stopped (close())")
        return self._actors[host].handle.remote(message)

    def _receive(self, host: int, ticket) -> list:
        from ray.exceptions import RayActorError

        try:
            return self._ray.get(ticket)
        except RayActorError as error:
            raise self._died(host, "Ray actor died") from error

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []


def check_workers(workers) -> None:
    """Refuse a ``workers`` that is neither None nor an int >= 1."""
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers should be an int >= 1 or None, found {workers!r}")


def default_workers(sources: int) -> int:
    """The cores this process may use, capped at the number of sources."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(cores or 1, sources))


def learner_group(
    specs: list[LearnerSpec], workers: int | None = 1, ray_address: str | None = None
) -> LearnerGroup:
    """The learners of ``specs``: in this process (``workers=1``), in ``workers`` worker
    processes, or as that many Ray actors when ``ray_address`` is given (``"local"``: a new
    local Ray instance; ``"auto"`` or ``HOST:PORT``: an existing cluster). ``None``
    workers: :func:`default_workers`."""
    check_workers(workers)
    if workers is None:
        workers = default_workers(len(specs))
    if ray_address is not None:
        return RayLearners(specs, workers, None if ray_address == "local" else ray_address)
    if workers == 1:
        return InProcessLearners(specs)
    return ProcessLearners(specs, workers)
