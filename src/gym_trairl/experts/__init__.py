"""Expert policies: training, the shipped experts, and demonstrations.

The package ships one expert per task in :data:`SHIPPED_EXPERT_IDS`, as numpy-evaluable
safetensors files under ``gym_trairl/data/experts/`` with a ``manifest.json`` recording how
each was trained and how well it does (:mod:`gym_trairl.experts.ship` puts them there).
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

from gym_trairl.experts.policy import ExpertPolicy

__all__ = [
    "SHIPPED_EXPERT_IDS",
    "meets_quality_bar",
    "ExpertPolicy",
    "expert_path",
    "load_expert",
    "load_expert_or_checkpoint",
    "load_manifest",
    "ship_expert",
]

#: The paper's expert returns (Tables 1a and 2, and the appendix's failure case), the
#: reference of the 80% quality bar.
PAPER_EXPERT_RETURNS: dict[str, float] = {
    "TraIRLHalfCheetah-RearDisabled-v0": 5052.25,
    "TraIRLHalfCheetah-FrontDisabled-v0": 5499.07,
    "TraIRLHalfCheetah-NoDisability-v0": 6420.38,
    "TraIRLAnt-Legs12Disabled-v0": 3312.12,
    "TraIRLAnt-Legs03Disabled-v0": 3303.99,
    "TraIRLAnt-Legs13Disabled-v0": 3369.05,
    "TraIRLAnt-Legs02Disabled-v0": 3590.57,
    "TraIRLAnt-NoDisability-v0": 4092.0,
    # The failure case's source and target (appendix "Violation of the structural alignment
    # assumption"): legs 0, 1 from the appendix's extended Ant table (its failure-case table
    # gives 3,391.57 for the same task), legs 1, 2, 3 from both.
    "TraIRLAnt-Legs01Disabled-v0": 3127.77,
    "TraIRLAnt-Legs123Disabled-v0": 1655.42,
}
#: The tasks the paper needs experts for (sources and, for evaluation only, targets): the
#: locomotion tasks of its Tables 1a and 2 and of the failure case, and every assistive task;
#: then the three ``-v1`` assistive tasks of the ``assistive-v1`` transfer suite (the robot
#: placed anew per episode) and the ``-v2`` sources of ``assistive-v2`` (placed anew over
#: twice the range).
SHIPPED_EXPERT_IDS: tuple[str, ...] = (
    *PAPER_EXPERT_RETURNS,
    *(
        f"TraIRL{task}-{variant}-v0"
        for task, disabled in (
            ("Feeding", "Wrist"),
            ("ScratchItch", "Wrist"),
            ("Drinking", "Elbow"),
        )
        for variant in (
            "Static",
            "Tremor",
            f"Static{disabled}Disabled",
            f"Tremor{disabled}Disabled",
        )
    ),
    "TraIRLFeeding-Static-v1",
    "TraIRLFeeding-Tremor-v1",
    "TraIRLScratchItch-Static-v1",
    "TraIRLFeeding-Static-v2",
    "TraIRLFeeding-Tremor-v2",
)
#: A shipped expert must reach this share of the paper's expert return.
QUALITY_BAR = 0.8
#: Assistive experts: share of evaluation episodes that reach the task's goal.
GOAL_BAR = 0.8


def _data_dir() -> Path:
    return Path(str(resources.files("gym_trairl"))) / "data" / "experts"


def _manifest_path() -> Path:
    return _data_dir() / "manifest.json"


def load_manifest() -> dict[str, dict]:
    """The shipped experts' manifest: env ID -> training record and evaluation."""
    path = _manifest_path()
    return json.loads(path.read_text()) if path.exists() else {}


def expert_path(env_id: str) -> Path:
    """Path of the shipped expert for ``env_id``; FileNotFoundError if none is shipped."""
    path = _data_dir() / f"{env_id}.safetensors"
    if not path.exists():
        shipped = sorted(load_manifest())
        raise FileNotFoundError(
            f"no shipped expert for {env_id!r}; shipped experts: {shipped or 'none yet'}. "
            f"Train one with `trairl expert train {env_id}`"
        )
    return path


def load_expert(env_id_or_path: str | os.PathLike) -> ExpertPolicy:
    """Load the shipped expert of an env ID, or an expert file by path."""
    candidate = Path(env_id_or_path)
    if candidate.suffix == ".safetensors" or candidate.exists():
        return ExpertPolicy.load(candidate)
    return ExpertPolicy.load(expert_path(str(env_id_or_path)))


def load_expert_or_checkpoint(env_id: str, expert: str | os.PathLike | None = None) -> ExpertPolicy:
    """The expert to evaluate in ``env_id``: ``expert`` as a run folder (its latest
    checkpoint, exported read-only; the run must be one of ``env_id``), ``expert`` as an
    expert file, or by default the shipped expert of ``env_id``."""
    if expert is not None and Path(expert).is_dir():
        from gym_trairl.experts.train import export_checkpoint

        policy = export_checkpoint(expert)
        if policy.metadata["env_id"] != env_id:
            raise ValueError(f"{expert} is a run of {policy.metadata['env_id']}, not {env_id}")
        return policy
    return load_expert(expert or env_id)


from gym_trairl.experts.ship import meets_quality_bar, ship_expert  # noqa: E402
