"""The transfer benchmark of every domain: a suite's methods, trained on its sources, moved
to its targets, side by side with the oracle, a random policy and the experts.

    python benchmarks/transfer.py SUITE [--preset cpu] [--seeds 3] [--workers 2]
        [--methods TraIRL ...] [--set FIELD=VALUE ... --tag NAME]

The runner is the package ``benchmarks/suite_runner`` (its docstring tells how stages,
claims and tables work); ``--help`` lists the options.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from suite_runner.cli import main  # noqa: E402

if __name__ == "__main__":
    main()
