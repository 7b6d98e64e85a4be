"""What `report` does: write docs/results.md from the report spec and the committed CSVs, or check it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..experiments import ExperimentError  # noqa: F401  (the command maps it to exit 3)
from ..experiments.report import build_report


@dataclass
class ReportResult:
    out: Path
    lines: int
    changed: bool


def run(args) -> ReportResult:
    text = build_report(Path(args.spec))
    out = Path(args.out)
    old = out.read_text() if out.is_file() else None
    if not args.check:
        from ..files.atomic import atomic_write

        with atomic_write(out) as tmp:
            tmp.write_text(text)
    return ReportResult(out, text.count("\n"), old != text)
