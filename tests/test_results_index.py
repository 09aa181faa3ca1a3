"""benchmarks/results_index.py: the index of benchmarks/results/ names every page and is current."""

from __future__ import annotations

import json

import pytest

from tests.conftest import load_benchmark


def _table(root, name, role="test", overrides=None):
    (root / f"{name}.md").write_text(
        f"# Transfer: `{name}`\n\n`python benchmarks/transfer.py {name} --seeds 2`\n\n"
        "Machine: dev VM; commit abc1234; 2026-12-18.\n"
    )
    meta = {"suite": name, "role": role, "overrides": overrides or {}, "seeds": [0, 1]}
    meta["methods"] = ["TraIRL", "RIME"]
    (root / f"{name}.json").write_text(json.dumps(meta))


def test_the_index_groups_pages_and_checks_that_it_is_current(tmp_path):
    module = load_benchmark("results_index")
    _table(tmp_path, "suite_transfer_cpu")
    _table(tmp_path, "suite-val_transfer_cpu", role="validation")
    _table(tmp_path, "suite_transfer-sp_cpu", overrides={"support_penalty": 0.5})
    (tmp_path / "analysis").mkdir()
    (tmp_path / "analysis" / "w1.md").write_text("# W1\n\n`trairl analyze w1 R`\ncommit 1234567\n")
    (tmp_path / "suite-cpu" / "stages").mkdir(parents=True)
    (tmp_path / "suite-cpu" / "stages" / "x.md").write_text("# A stage page\n")

    assert module.main(["--results", str(tmp_path), "--check"]) == 1  # no index yet
    assert module.main(["--results", str(tmp_path)]) == 0
    text = (tmp_path / "README.md").read_text()
    sections = text.split("\n## ")
    assert "suite_transfer_cpu.md" in sections[1] and "`suite_transfer_cpu`, 2 seeds" in text
    assert "suite_transfer-sp_cpu.md" in sections[2] and "suite-val_transfer_cpu" in sections[3]
    assert "analysis/w1.md" in sections[4] and "1234567" in sections[4]
    assert "A stage page" not in text and "abc1234" in sections[1]
    assert module.main(["--results", str(tmp_path), "--check"]) == 0

    (tmp_path / "new.md").write_text("# A new page\n")
    assert module.main(["--results", str(tmp_path), "--check"]) == 1


def test_a_page_without_a_title_is_refused(tmp_path):
    module = load_benchmark("results_index")
    (tmp_path / "x.md").write_text("no title here\n")
    with pytest.raises(ValueError, match="expected a '# ' title line"):
        module.main(["--results", str(tmp_path)])


def test_the_shipped_index_is_current():
    """benchmarks/results/README.md lists every page as it is: rerun the script after a table."""
    assert load_benchmark("results_index").main(["--check"]) == 0
