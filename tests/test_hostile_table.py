"""The hostile-input tables together (tests/test_hostile_*.py, one per command): at least a hundred rows over
every command and the API, each listed in docs/reliability.md."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TABLES = {
    p.stem: importlib.import_module(p.stem)
    for p in sorted(HERE.glob("test_hostile_*.py"))
    if p.stem != Path(__file__).stem
}
ROWS = [r for module in TABLES.values() for r in module.ROWS]


def test_the_table_has_at_least_a_hundred_rows_over_every_command_and_the_api():
    themes = {r.theme for r in ROWS}
    assert len(ROWS) >= 100, len(ROWS)
    assert {"convert", "predict", "export", "stream", "adapt", "API", "report", "simulate", "experiment"} <= themes
    assert {f"test_hostile_{c}" for c in ("fit", "predict", "adapt", "export", "stream", "convert", "api")} <= set(
        TABLES
    )


def test_files_keep_the_users_umask(tmp_path):
    from dsvb_pyro.files.atomic import write_json

    old = os.umask(0o027)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o640


def test_docs_reliability_lists_every_row():
    doc = (ROOT / "docs" / "reliability.md").read_text()
    missing = [r.id for r in ROWS if f"| {r.id} |" not in doc]
    assert not missing, missing
