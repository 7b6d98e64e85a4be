"""The layering of docs/architecture.md holds: no import circle, lower layers never import upper ones,
and no module is long without saying why."""

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dsvb_pyro"

# Layers from the bottom; a module may import its own layer and the ones below (docs/architecture.md).
LAYERS = (
    ("foundation", ("atomic", "config", "methods")),
    ("data", ("data",)),
    ("models", ("models",)),
    ("runtime", ("device", "exits")),
    ("evaluation", ("evaluate", "evaluation")),
    ("training", ("train", "pipeline")),
    ("estimator", ("estimator", "streaming")),
    ("plots", ("plots",)),
    ("experiments", ("experiments",)),
    ("cli", ("data_options", "fingerprint", "describe", "simulate", "fit", "experiment", "ppc")),
)
LONG = 400


def _modules() -> dict[str, Path]:
    mods = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(PACKAGE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package modules it imports anywhere in its body (function-level imports too)."""
    edges = {m: set() for m in mods}
    for m, path in mods.items():
        package = m.split(".") if path.name == "__init__.py" else m.split(".")[:-1]
        if m == "":
            package = []
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
                targets = [_member(name, a.name, mods) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("dsvb_pyro"):
                name = node.module.removeprefix("dsvb_pyro").strip(".")
                targets = [_member(name, a.name, mods) for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name.removeprefix("dsvb_pyro").strip(".") for a in node.names if a.name.startswith("dsvb_pyro")]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m and not m.startswith(t + "."):  # a submodule's own package is not an edge
                    edges[m].add(t)
    return edges


def _member(package: str, name: str, mods) -> str:
    """`from package import name`: the submodule `name` if there is one, else the package."""
    sub = f"{package}.{name}".strip(".")
    return sub if sub in mods else package


def _layer(module: str) -> int:
    top = module.split(".")[0]
    for i, (_, members) in enumerate(LAYERS):
        if top in members:
            return i
    raise AssertionError(f"dsvb_pyro.{module}: not in any layer of docs/architecture.md (add it to LAYERS and the doc)")


def test_every_module_has_a_layer_and_imports_only_its_own_or_lower_layers():
    mods = _modules()
    wrong = []
    for m, targets in _imports(mods).items():
        if not m:
            continue
        for t in targets:
            if _layer(t) > _layer(m):
                wrong.append(f"{m} ({LAYERS[_layer(m)][0]}) imports {t} ({LAYERS[_layer(t)][0]})")
    assert not wrong, "\n".join(wrong)


def test_no_import_circle():
    edges = _imports(_modules())
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                raise AssertionError("import circle: " + " -> ".join(path[path.index(t):] + [t]))
            if t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])


def test_a_long_module_says_why():
    for m, path in _modules().items():
        text = path.read_text()
        if text.count("\n") > LONG:
            doc = ast.get_docstring(ast.parse(text)) or ""
            assert "is long because" in doc, f"dsvb_pyro/{path.relative_to(PACKAGE)}: {text.count(chr(10))} lines; split it or say why it is long"


def test_the_layering_finds_a_circle_and_an_upward_import(tmp_path, monkeypatch):
    """The checks above can fail: on a constructed package with a circle and an upward import."""
    pkg = tmp_path / "dsvb_pyro"
    (pkg / "data").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "data" / "__init__.py").write_text("")
    (pkg / "config.py").write_text("from .data import io\n")
    (pkg / "data" / "io.py").write_text("def f():\n    from ..config import X\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    edges = _imports(_modules())
    assert edges["config"] == {"data.io"} and edges["data.io"] == {"config"}
    assert _layer("data.io") > _layer("config")  # the upward import the first test reports
    try:
        test_no_import_circle()
    except AssertionError as exc:
        assert "config -> data.io -> config" in str(exc)
    else:
        raise AssertionError("the circle was not found")
