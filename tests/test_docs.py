"""The product describes what it is: no words about how or in what order it was made, and the report is
what its CSVs give."""

import ast
import re
import subprocess
import sys
from pathlib import Path

from package_modules import package_modules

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


# ---------------------------------------------------------------------------- docstring references
_PACKAGE = ROOT / "dsvb_pyro"
#: A backticked dotted name (``loop.fit``, `runs.folder.check`, `training/loop.planned_epochs`).
_REF = re.compile(r"``?([A-Za-z_][\w/]*(?:\.[A-Za-z_]\w*)+)``?")
#: A last part that makes the reference a file name (``model.pt``, `config.json`), not an attribute.
_FILE_SUFFIXES = {"pt", "json", "py", "toml", "csv", "parquet", "md", "pkl", "png", "nc", "onnx", "txt", "h5"}
_FILE_SUFFIXES |= {"mat", "yaml", "ipynb", "svg", "pdf", "tex", "log", "cpp", "npz", "db3", "mcap", "bag", "hdf5"}


def _package_modules(package: Path) -> dict[tuple, Path]:
    return {tuple(name.split(".")): p for name, p in package_modules(package).items() if name}


def _top_level_names(path: Path) -> dict[str, set]:
    """A module's names (functions, classes, assignments, imports) -> the attributes of a class."""
    names = {}
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            names[node.name] = set()
        elif isinstance(node, ast.ClassDef):
            attrs = set()
            for n in ast.walk(node):
                if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    attrs.add(n.name)
                elif isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name):
                    attrs.add(n.target.id)
                elif isinstance(n, ast.Assign):
                    attrs |= {t.id for t in n.targets if isinstance(t, ast.Name)}
                elif isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "self":
                    attrs.add(n.attr)
            names[node.name] = attrs
        elif isinstance(node, ast.Assign):
            names.update({t.id: set() for t in node.targets if isinstance(t, ast.Name)})
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names[node.target.id] = set()
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update({(a.asname or a.name).split(".")[0]: set() for a in node.names})
    return names


def _unresolved(ref: str, mods: dict, names: dict, local: set) -> bool:
    """Whether `ref` names a module of the package and then something that module does not define. A name
    that starts with a parameter of the documented function (``windows.start``) is that object's."""
    parts = re.split(r"[/.]", ref.removeprefix("dsvb_pyro."))
    if parts[-1] in _FILE_SUFFIXES or parts[0] in local:
        return False
    best = None  # the longest module path the reference starts with (a module by its last parts: `loop`)
    for key in mods:
        for m in range(len(key), 0, -1):
            if tuple(parts[:m]) == key[len(key) - m :]:
                if best is None or m > best[1]:
                    best = (key, m)
                break
    if best is None:
        return "/" in ref  # a path names a module; a dotted name that starts with none is some object's
    key, m = best
    rest = parts[m:]
    if not rest:
        return False
    defined = names[key]
    if rest[0] not in defined:
        return True
    return len(rest) > 1 and bool(defined[rest[0]]) and rest[1] not in defined[rest[0]]


def _unresolved_references(package: Path) -> list[str]:
    mods = _package_modules(package)
    names = {k: _top_level_names(p) for k, p in mods.items()}
    found = []
    for path in mods.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                continue
            doc = ast.get_docstring(node) or ""
            local = {a.arg for a in ast.walk(node.args) if isinstance(a, ast.arg)} if hasattr(node, "args") else set()
            for ref in _REF.findall(doc):
                if _unresolved(ref, mods, names, local):
                    found.append(f"{path.relative_to(package)}: {ref}")
    return sorted(set(found))


def test_every_docstring_reference_to_a_module_of_the_package_resolves():
    assert _unresolved_references(_PACKAGE) == []


def test_the_reference_check_finds_a_name_that_points_nowhere(tmp_path):
    pkg = tmp_path / "dsvb_pyro"
    (pkg / "training").mkdir(parents=True)
    (pkg / "training" / "loop.py").write_text("def fit():\n    pass\n")
    (pkg / "estimator.py").write_text(
        '"""Trains with ``loop.fit`` and `loop.planned_epochs`, then `training/plans.make_plan` and\n'
        '`model.pt`; `pred.loc` is an object\'s."""\n'
        'def f(windows):\n    """Needs ``windows.start``."""\n'
    )
    assert _unresolved_references(pkg) == [
        "estimator.py: loop.planned_epochs",
        "estimator.py: training/plans.make_plan",
    ]


# ---------------------------------------------------------------------------- the README's numbers
#: A paired ratio with its interval as the package prints it (``experiments.intervals.Ratio.text``).
_RATIO = re.compile(r"\d+\.\d+x \[\d+\.\d+, \d+\.\d+\]")
#: The benchmarks' CSVs of paired runs: a method and the GRU, paired by seed within the rows that agree on
#: every setting but these.
_PAIRED_CSVS = ("stability_runs.csv", "small_gap_runs.csv", "hsa_runs.csv")
_PER_RUN = {"method", "seed", "source", "target", "unit", "wall", "steps", "threads", "date", "epochs", "domain_gap"}


def _recomputed_ratios() -> set[str]:
    """Every method/GRU ratio of the benchmarks' CSVs, source and target, recomputed from their rows."""
    import csv

    from dsvb_pyro.experiments.intervals import paired_ratio

    out = set()
    for name in _PAIRED_CSVS:
        with open(ROOT / "docs" / "results" / name, newline="") as f:
            rows = list(csv.DictReader(f))
        groups: dict = {}
        for r in rows:
            key = tuple((k, v) for k, v in r.items() if k not in _PER_RUN)
            groups.setdefault(key, {}).setdefault(r["method"], {})[int(r["seed"])] = r
        for by in groups.values():
            gru = by.get("gru", {})
            for method, runs in by.items():
                for domain in ("source", "target"):
                    if method != "gru" and gru:
                        ratio = paired_ratio(
                            {s: float(v[domain]) for s, v in runs.items()},
                            {s: float(v[domain]) for s, v in gru.items()},
                        )
                        out.add(ratio.text())
    return out


def test_every_ratio_the_readme_quotes_is_recomputed_from_the_committed_runs():
    """Each ``R x [lo, hi]`` of the README is one that the report computes from the grid's CSVs (docs/results.md,
    held to them by ``report --check``) or that the benchmarks' CSVs give again here."""
    quoted = set(_RATIO.findall((ROOT / "README.md").read_text()))
    known = set(_RATIO.findall((ROOT / "docs" / "results.md").read_text())) | _recomputed_ratios()
    assert len(quoted) >= 10, quoted
    assert quoted <= known, sorted(quoted - known)
    assert "9.99x [9.98, 9.99]" not in known  # a number typed by hand would fail


def test_the_readmes_table_cells_are_short():
    text = (ROOT / "README.md").read_text()
    table = text[text.index("| you have | run |") :].split("\n\n", 1)[0]
    for line in table.splitlines()[2:]:
        for cell in line.strip().strip("|").split("|"):
            assert len(cell.split()) <= 40, cell
