"""The direction of every reward learner on the point task of
:mod:`gym_trairl.analysis.direction`, and of AIRL-ME and I2L on the preset's learner log std:
``python benchmarks/direction.py`` writes ``benchmarks/results/direction.{json,md}``."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, machine_line, one_core, write_results  # noqa: E402

from gym_trairl.analysis.direction import METHODS, direction, make_trainer  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--core", type=int, default=None, help="pin to this core")
    args = parser.parse_args()
    one_core(args.core)
    from gym_trairl.baselines import AIRLMEConfig, I2LConfig

    runs = [(m, m, {}) for m in METHODS] + [
        ("AIRL-ME, preset log std", "airl-me", {"airl": AIRLMEConfig(learner_log_std_init=None)}),
        (
            "I2L, preset log std",
            "i2l",
            {"i2l": I2LConfig(learner_log_std_init=None, authors_iterations=None)},
        ),
    ]
    rows = []
    for name, method, options in runs:
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            reward = make_trainer(method, f"{tmp}/run", **options).train(progress=False)
        d = direction(reward)
        rows.append(
            {
                "row": name,
                "gap": d.gap,
                "pearson": d.pearson,
                "right_way": d.right_way,
                "seconds": time.perf_counter() - start,
            }
        )
        print(f"{name}: gap {d.gap:.3f}, r {d.pearson:.2f} ({rows[-1]['seconds']:.0f} s)")
    where = machine()
    lines = [
        "# The direction of each reward learner on the point task",
        "",
        "`python benchmarks/direction.py`: the smoke preset, 10 iterations with 20 VAE, "
        "critic and reward updates each, seed 0 (`gym_trairl.analysis.direction`). Gap: mean "
        "reward on the expert's states minus on random actions' states; r: Pearson r with the "
        "true reward on both.",
        "",
        "| reward learner | gap | r | right way |",
        "|---|---:|---:|---|",
        *(
            f"| {r['row']} | {r['gap']:.3f} | {r['pearson']:.2f} | "
            f"{'yes' if r['right_way'] else 'no'} |"
            for r in rows
        ),
        "",
        machine_line(where),
    ]
    write_results("direction", {"machine": where, "rows": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
