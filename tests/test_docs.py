"""The product describes what it is: no words about how or in what order it was made, and the report is
what its CSVs give."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Chronology and goal talk: a document says what the product is and what it measured, not its history.
WORDS = (
    "earlier",
    "previously",
    "used to",
    "no longer",
    "renamed from",
    "renamed to",
    "the goal",
    "formerly",
    "anymore",
    "any more",
    "originally",
    "so far",
    "until now",
    "older version",
    "this session",
    "next session",
    "todo",
    "fixme",
    "at first",
    "was changed",
    "has changed",
    "we changed",
    "has been replaced",
)
#: Lines that use a listed word in another sense (at most three).
EXCEPTIONS = {}


def _texts():
    for p in sorted(
        [
            *ROOT.glob("dsvb_pyro/**/*.py"),
            *ROOT.glob("docs/*.md"),
            ROOT / "README.md",
            *ROOT.glob("notebooks/*.ipynb"),
            ROOT / "docs/results/report.toml",
        ]
    ):
        yield p, p.read_text(errors="replace")


def test_no_chronology_or_goal_talk_in_the_product():
    pattern = re.compile(r"\b(" + "|".join(re.escape(w) for w in WORDS) + r")\b", re.IGNORECASE)
    found = []
    for path, text in _texts():
        for i, line in enumerate(text.splitlines(), 1):
            m = pattern.search(line)
            if m and line.strip() not in EXCEPTIONS:
                found.append(f"{path.relative_to(ROOT)}:{i}: {m.group(0)!r}: {line.strip()[:120]}")
    assert not found, "\n".join(found[:40])
    assert len(EXCEPTIONS) <= 3


def test_the_word_list_finds_a_history_sentence(tmp_path):
    pattern = re.compile(r"\b(" + "|".join(re.escape(w) for w in WORDS) + r")\b", re.IGNORECASE)
    assert pattern.search("The loops were previously written in C++.")
    assert not pattern.search("The loops run in C++.")


def test_the_report_is_what_its_csvs_give():
    """docs/results.md is generated from docs/results/report.toml and the CSVs; a stale number fails here."""
    r = subprocess.run(
        [sys.executable, "-m", "dsvb_pyro.report", "--check"], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr + r.stdout
    assert (ROOT / "docs/results.md").read_text().count("\n") <= 700


def test_the_readme_is_a_front_page_and_its_python_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    assert text.count("\n") <= 150
    assert "python -m dsvb_pyro.fit" in text and "python -m pytest -q" in text
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert "import" in code and "dsvb_pyro" in code
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    assert (tmp_path / "runs" / "example" / "dsvb+-gru" / "model.pt").is_file()
