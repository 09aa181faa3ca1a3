"""What every benchmark records besides its numbers: the machine, and atomic result files."""

from __future__ import annotations

import json
import os
from pathlib import Path

from gym_trairl.atomic_files import write_bytes_atomic, write_json_atomic
from gym_trairl.provenance import machine, machine_line

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def one_core(core: int | None) -> None:
    """Run this process on one core, with one torch thread.

    JAX's CPU backend sizes its thread pool by the cores a process may use and ignores
    ``XLA_FLAGS`` thread settings, so a run that shares the machine is pinned (before JAX or
    torch start any thread) to ``core`` (modulo the cores there are); ``None`` pins nothing.
    """
    if core is not None and hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[core % len(cores)]})
    import torch

    torch.set_num_threads(1)


class CoreQueue:
    """Hands each worker process of a pool its own core (``initializer=CoreQueue.take``)."""

    def __init__(self, context, workers: int):
        self.queue = context.Queue()
        for i in range(workers):
            self.queue.put(i)

    @staticmethod
    def take(queue) -> None:
        one_core(queue.get())


def write_results(name: str, data: dict, markdown: str) -> tuple[Path, Path]:
    """Write ``results/<name>.json`` and ``results/<name>.md`` atomically."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    json_path, md_path = RESULTS_DIR / f"{name}.json", RESULTS_DIR / f"{name}.md"
    write_json_atomic(json_path, data)
    write_bytes_atomic(md_path, markdown.encode())
    from results_index import write_index  # benchmarks/ is on sys.path, as for this module

    write_index(RESULTS_DIR)
    return json_path, md_path


__all__ = [
    "RESULTS_DIR",
    "CoreQueue",
    "json",
    "machine",
    "machine_line",
    "one_core",
    "write_results",
]
