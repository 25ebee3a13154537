"""The --write-docs plumbing of experiments/: a region of the results page is replaced, and only it."""
import importlib.util
import sys
from pathlib import Path

import pytest


def _script_module(name: str):
    """An experiments/ script imported from its file, with no folder added to the import path."""
    path = Path(__file__).resolve().parents[1] / "experiments" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_docs = _script_module("results_docs")
RESULTS, region_body, regions, replace_region, run_with_docs, write_region = (
    _docs.RESULTS, _docs.region_body, _docs.regions, _docs.replace_region, _docs.run_with_docs, _docs.write_region)

PAGE = "# Results\n\n<!-- BEGIN a -->\nold a\n<!-- END a -->\n\ntext\n<!-- BEGIN b -->\nold b\n<!-- END b -->\n"


def test_replace_region_touches_only_its_region():
    new = replace_region(PAGE, "a", "new a")
    print(new)
    assert "new a" in new and "old a" not in new and "old b" in new and new.endswith("<!-- END b -->\n")


def test_missing_or_doubled_marker_is_refused():
    with pytest.raises(ValueError, match="'c'"):
        replace_region(PAGE, "c", "x")
    with pytest.raises(ValueError, match="2 times"):
        replace_region(PAGE + PAGE, "a", "x")


def test_run_with_docs_writes_the_printed_tables(tmp_path, monkeypatch):
    page = tmp_path / "results.md"
    page.write_text(PAGE)
    monkeypatch.setattr(sys, "argv", ["experiments/bench_x.py", "--n", "3", "--write-docs"])

    def main():
        assert sys.argv == ["experiments/bench_x.py", "--n", "3"]     # the flag never reaches the script
        print("threads: 1\n| a | b |\n|---|---|\n| 1 | 2 |\ndone")
        return 0

    assert run_with_docs(main, "b", page) == 0
    text = page.read_text()
    print(text)
    assert "old a" in text and "old b" not in text
    assert "| 1 | 2 |" in text and "--n 3 --write-docs`" in text and "threads" in text
    assert regions(page)["b"].endswith("bench_x.py --n 3 --write-docs")


def test_failed_run_leaves_the_page(tmp_path, monkeypatch):
    page = tmp_path / "results.md"
    page.write_text(PAGE)
    monkeypatch.setattr(sys, "argv", ["bench_x.py", "--write-docs"])
    assert run_with_docs(lambda: 1, "a", page) == 1
    assert page.read_text() == PAGE


def test_every_region_of_the_results_page_has_its_command():
    found = regions(RESULTS)
    print(found)
    assert len(found) >= 9
    for name, command in found.items():
        script = command.split()[1]
        assert command.endswith("--write-docs") and Path(RESULTS.parents[1], script).is_file(), (name, command)
        assert f'run_with_docs(main, "{name}")' in Path(RESULTS.parents[1], script).read_text()


def test_region_body_names_machine_threads_date_and_command():
    body = region_body("| x |\n|---|\n| 1 |", "python experiments/b.py --write-docs", 1, "2.13.0")
    print(body)
    assert body.startswith("*Measured 20") and "1 thread(s)" in body and "torch 2.13.0" in body
    assert "CPU cores" in body and "Regenerate: `python experiments/b.py --write-docs`" in body


def test_region_body_keeps_tables_lists_and_captions_but_not_plain_lines():
    output = ("threads: 1\n**Fit quality**\n\n| x |\n|---|\n| 1 |\n- a note\nstage  wall\n- **A finding.** r = 0.3\n"
              "  - a detail\n")
    shown = region_body(output, "python b.py", 1, "2.13.0").split('??? note')[0]
    print(shown)
    assert "**Fit quality**\n\n| x |\n|---|\n| 1 |\n\n- a note\n\n" in shown      # a list after a table is its own block
    assert "- **A finding.** r = 0.3\n  - a detail" in shown
    assert "threads: 1" not in shown and "stage  wall" not in shown
