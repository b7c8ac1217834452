"""Benchmark results are data: ``benchmarks/record.py`` writes where a result came from beside
its tables, ``benchmarks/render_results.py`` lays them out, and the tables committed in
benchmarks/README.md and docs/performance_results.md are the committed results' (a number
edited by hand fails here). No benchmark is run."""

import datetime as dt
import importlib.util
import json
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"


def _module(name):
    spec = importlib.util.spec_from_file_location(f"_benchmarks_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


record = _module("record")
render_results = _module("render_results")


def _saved(folder: Path) -> Path:
    table = record.table("Tiny", ["case", "seconds"], [["a|b", 1.25], ["c", "2.50"]], note="n")
    return record.save(folder / "tiny.json", "tiny", {"seconds": [1.25, 2.5]}, [table], ["--quick"])


def test_record_save_writes_provenance_tables_and_the_payload(tmp_path):
    saved = json.loads(_saved(tmp_path).read_text())
    assert saved["benchmark"] == "tiny"
    assert saved["command"] == "python benchmarks/tiny.py --quick"
    if (ROOT / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{7,40}(-dirty)?", saved["commit"])
    assert dt.datetime.fromisoformat(saved["date_utc"]).tzinfo is not None
    assert isinstance(saved["machine"]["cpu_model"], str) and saved["machine"]["cpu_model"]
    assert "jax" in saved["machine"]["versions"]
    assert saved["tables"] == [
        {
            "title": "Tiny",
            "columns": ["case", "seconds"],
            "rows": [["a|b", "1.25"], ["c", "2.50"]],
            "note": "n",
        }
    ]
    assert saved["seconds"] == [1.25, 2.5]  # the script's own fields, as they were


def test_a_table_refuses_a_row_of_the_wrong_length():
    with pytest.raises(ValueError, match="every row needs 2 cells"):
        record.table("T", ["a", "b"], [["1"]])


def test_render_results_lays_a_result_out_as_a_markdown_table(tmp_path):
    _saved(tmp_path)
    (tmp_path / "old.json").write_text(json.dumps({"rows": []}))  # no tables: left out
    records = render_results.load(tmp_path)
    assert [r["benchmark"] for r in records] == ["tiny"]
    text = render_results.render(records)
    assert "### `tiny.py`" in text
    assert "`python benchmarks/tiny.py --quick`" in text
    assert "| case | seconds |" in text
    assert "| a\\|b | 1.25 |" in text  # a cell's pipe escaped, its formatting kept
    assert records[0]["machine"]["cpu_model"] in text
    assert render_results.render([]).startswith("No result has been recorded yet")


def test_check_fails_on_a_number_edited_by_hand(tmp_path, monkeypatch):
    readme, page = tmp_path / "README.md", tmp_path / "docs" / "performance_results.md"
    page.parent.mkdir()
    shutil.copy(render_results.README, readme)
    monkeypatch.setattr(render_results, "README", readme)
    monkeypatch.setattr(render_results, "DOCS_PAGE", page)
    results = tmp_path / "results"
    _saved(results)
    assert render_results.main(["--results", str(results)]) == 0  # writes both
    assert render_results.main(["--check", "--results", str(results)]) == 0
    assert "| c | 2.50 |" in page.read_text()
    readme.write_text(readme.read_text().replace("| c | 2.50 |", "| c | 1.50 |"))
    assert render_results.main(["--check", "--results", str(results)]) == 1


def test_the_committed_tables_are_the_committed_results():
    assert render_results.main(["--check"]) == 0, (
        "benchmarks/README.md or docs/performance_results.md is not what benchmarks/results/ "
        "renders to: run python benchmarks/render_results.py"
    )
