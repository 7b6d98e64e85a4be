"""What `report` does: write docs/results.md from the report spec and the committed CSVs, or check it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..experiments import ExperimentError  # noqa: F401  (the command maps it to exit 3)
from ..experiments.results_page import build_report, forest_entries


@dataclass
class ReportResult:
    out: Path
    lines: int
    changed: bool


@dataclass
class ReportRequest:
    """Which report to build: the options of `python -m dsvb_pyro.report`, one field each."""

    spec: Path = Path("docs/results/report.toml")
    out: Path = Path("docs/results.md")
    check: bool = False  # compare with `out` instead of writing it


def run(req: ReportRequest) -> ReportResult:
    text = build_report(Path(req.spec))
    out = Path(req.out)
    old = out.read_text() if out.is_file() else None
    if not req.check:
        from ..files.atomic import atomic_write

        with atomic_write(out) as tmp:
            tmp.write_text(text)
        _write_forests(Path(req.spec), out.parent)
    return ReportResult(out, text.count("\n"), old != text)


def _write_forests(spec: Path, folder: Path) -> None:
    """Each table's forest plot (``forest`` in the spec), beside the report."""
    from ..files.atomic import atomic_write
    from ..plots import plot_forest
    from ..plots._pyplot import pyplot

    for rel, entries in forest_entries(spec).items():
        if not entries:
            continue
        fig = plot_forest(entries)
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        pyplot().close(fig)
