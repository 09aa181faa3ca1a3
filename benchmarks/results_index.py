"""An index of ``benchmarks/results/``: every result page, what it is, its command, its commit.

    python benchmarks/results_index.py            # writes benchmarks/results/README.md
    python benchmarks/results_index.py --check    # exits 1 if that file is not up to date

The benchmarks that write tables (``transfer.py``, and every script through
``common.write_results``) rewrite the index after each table, so it stays current.

Each Markdown page under ``benchmarks/results/`` (stage folders excepted) becomes one row:
its title, the command that wrote it (the page's first line in backquotes) and the commit it
names. Transfer tables are grouped by the ``role`` and ``overrides`` of the JSON beside them:
the paper's tables (a test suite, the preset as it is), recipes tried on a suite (``--set``),
and validation splits. Nothing is measured here; the index only points at the pages.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from gym_trairl.atomic_files import write_bytes_atomic

RESULTS = Path(__file__).resolve().parent / "results"

GROUPS = (
    ("tables", "Transfer tables of the paper's suites (the preset as it is)"),
    ("recipes", "Recipes tried on a test suite (`--set ... --tag ...`)"),
    ("validation", "Validation splits (no test target; where recipes are chosen)"),
    ("analyses", "Analyses of learned rewards (`trairl analyze`, `scripts/*_probe.py`)"),
    ("other", "Other benchmarks and runs"),
)

_COMMAND = re.compile(r"^`([^`]+)`", re.MULTILINE)
_COMMIT = re.compile(r"\bcommit (?:\(s\) )?([0-9a-f]{7,40}(?:\+uncommitted changes)?)", re.I)


def describe(page: Path, root: Path = RESULTS) -> dict:
    """Title, command, commit and group of one result page under ``root``.

    A transfer table's title is shortened to its suite, seeds and rows (from its JSON).
    """
    text = page.read_text(encoding="utf-8")
    title = next((line[2:].strip() for line in text.splitlines() if line.startswith("# ")), "")
    if not title:
        raise ValueError(f"{page}: expected a '# ' title line, found none")
    command = _COMMAND.search(text)
    commits = sorted(set(_COMMIT.findall(text)))
    rel = page.relative_to(root)
    group = "other"
    meta = page.with_suffix(".json")
    if rel.parts[0] == "analysis":
        group = "analyses"
    elif meta.exists() and "_transfer" in page.stem:
        data = json.loads(meta.read_text(encoding="utf-8"))
        if data.get("role") == "validation":
            group = "validation"
        elif data.get("overrides"):
            group = "recipes"
        else:
            group = "tables"
        seeds = len(data.get("seeds", []))
        title = f"`{data['suite']}`, {seeds} seed{'s' if seeds != 1 else ''}, rows " + ", ".join(
            data.get("methods", [])
        )
    return {
        "path": rel.as_posix(),
        "title": title,
        "command": command.group(1) if command else "",
        "commits": commits,
        "group": group,
    }


def render(pages: list[dict]) -> str:
    """The index page, one table per group, rows in path order."""
    out = [
        "# Benchmark results",
        "",
        "Every page in this folder, written by `python benchmarks/results_index.py` from the pages",
        "themselves: each names the command that wrote it, the machine and the commit it was",
        "measured at. Stage files (`*/stages/`), the transfer tables' inputs, are left out.",
        "",
    ]
    for key, heading in GROUPS:
        rows = [p for p in pages if p["group"] == key]
        if not rows:
            continue
        out += [f"## {heading}", "", "| page | what | command | commit |", "|---|---|---|---|"]
        for p in rows:
            what = p["title"].replace("|", "\\|")
            cmd = f"`{p['command']}`".replace("|", "\\|") if p["command"] else ""
            out.append(
                f"| [{p['path']}]({p['path']}) | {what} | {cmd} | {', '.join(p['commits'])} |"
            )
        out.append("")
    return "\n".join(out)


def result_pages(root: Path = RESULTS) -> list[Path]:
    """The Markdown pages under ``root``, without stage folders and without the index itself."""
    return sorted(
        p
        for p in root.rglob("*.md")
        if "stages" not in p.relative_to(root).parts and p != root / "README.md"
    )


def index_text(root: Path = RESULTS) -> str:
    """The index of the pages under ``root``, as ``root/README.md`` should read."""
    return render([describe(p, root) for p in result_pages(root)])


def write_index(root: Path = RESULTS, text: str | None = None) -> Path:
    """Write ``root/README.md`` (``text``, default :func:`index_text`); returns its path."""
    index = root / "README.md"
    write_bytes_atomic(index, (index_text(root) if text is None else text).encode("utf-8"))
    return index


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check the index is current")
    parser.add_argument("--results", type=Path, default=RESULTS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.results.is_dir():
        raise SystemExit(f"expected a results folder, found no folder at {args.results}")
    text = index_text(args.results)
    index = args.results / "README.md"
    if args.check:
        current = index.read_text(encoding="utf-8") if index.exists() else ""
        if current != text:
            print(
                f"{index} is out of date: run python benchmarks/results_index.py", file=sys.stderr
            )
            return 1
        return 0
    write_index(args.results, text)
    print(f"wrote {index} ({text.count(chr(10) + '| [')} pages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
