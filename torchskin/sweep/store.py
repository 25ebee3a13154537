"""Where a sweep keeps its results: one atomically written JSON per finished trial, and the tables."""
from __future__ import annotations

import json
import math
from pathlib import Path

from ..io import markdown_table, write_csv, write_text
from .grid import Trial

RESULT = "result.json"


def result_path(out: Path, trial: Trial) -> Path:
    return Path(out) / "trials" / trial.id / RESULT


def is_done(out: Path, trial: Trial) -> bool:
    """Whether ``trial`` has a result stored under ``out`` for exactly its config (else it is run again)."""
    path = result_path(out, trial)
    if not path.is_file():
        return False
    stored = json.loads(path.read_text()).get("config")
    return stored == json.loads(json.dumps(trial.config, default=str))


def save_result(out: Path, trial: Trial, metrics: dict, seconds: float) -> Path:
    """Write a finished trial (overrides, full config, metrics) in one atomic rename."""
    record = {"id": trial.id, "overrides": trial.overrides, "config": trial.config, "metrics": metrics,
              "seconds": round(seconds, 3)}
    return write_text(result_path(out, trial), json.dumps(record, indent=1, sort_keys=True, default=float) + "\n")


def load_result(out: Path, trial: Trial) -> dict:
    return json.loads(result_path(out, trial).read_text())


def _cell(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def write_tables(out: Path, records: list[dict]) -> tuple[Path, Path]:
    """``results.csv`` (every override and metric) and ``results.md`` (the same as a Markdown table)."""
    keys = list(dict.fromkeys(k for r in records for k in r["overrides"]))
    metrics = list(dict.fromkeys(k for r in records for k in r["metrics"]))
    header = ["trial"] + keys + metrics + ["seconds"]
    rows = [[r["id"]] + [r["overrides"].get(k, "") for k in keys] + [r["metrics"].get(m, "") for m in metrics]
            + [r["seconds"]] for r in records]
    # cells by position: an override and a metric may share a name
    csv_path = write_csv(Path(out) / "results.csv", [dict(enumerate(row)) for row in rows], range(len(header)),
                         line_end="\r\n", header=header)
    md = markdown_table(header[1:], [row[1:] for row in rows], cell=_cell)
    md_path = write_text(Path(out) / "results.md", md + "\n")
    return csv_path, md_path
