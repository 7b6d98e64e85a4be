"""The layering of docs/architecture.md holds: no import circle, lower layers never import upper ones, a
command module reaches nothing below but its workflow (and the command-line helpers), the package top
holds the commands and at most five other modules, and no module is long without saying why."""

import ast
import sys
from pathlib import Path

from package_modules import package_modules

PACKAGE = Path(__file__).resolve().parents[1] / "dsvb_pyro"

# Layers from the bottom; a module may import its own layer and the ones below (docs/architecture.md).
COMMANDS = (
    "fit",
    "predict",
    "adapt",
    "export",
    "stream",
    "convert",
    "describe",
    "simulate",
    "ppc",
    "experiment",
    "report",
)
LAYERS = (
    ("foundation", ("config", "methods", "files")),
    ("data", ("data",)),
    ("models", ("models",)),
    ("evaluation", ("evaluation",)),
    ("training", ("training",)),
    ("runs", ("runs",)),
    ("estimator", ("estimator", "streaming")),
    ("plots", ("plots",)),
    ("experiments", ("experiments",)),
    ("workflows", ("workflows",)),
    ("cli", ("cli",)),
    ("commands", (*COMMANDS, "__main__", "api")),
)
#: What the package top may hold besides the commands, __init__ and __main__ (the public core).
CORE = ("config", "methods", "estimator", "streaming", "api")
LONG = 400


def _modules(package: Path | None = None) -> dict[str, Path]:
    return package_modules(package or PACKAGE)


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
                targets = [
                    a.name.removeprefix("dsvb_pyro").strip(".") for a in node.names if a.name.startswith("dsvb_pyro")
                ]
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


def test_a_command_module_reaches_only_its_workflow_and_the_command_line_helpers():
    """`fit.py` parses, calls workflows.fit and prints: it imports the package's version, cli.*, its own
    workflow and the public core's names for its choices (config, methods), nothing else of the package."""
    edges = _imports(_modules())
    wrong = []
    for cmd in COMMANDS:
        allowed = {f"workflows.{cmd}", "config", "methods"}
        for t in edges.get(cmd, set()):
            if t and not (t in allowed or t == "cli" or t.startswith("cli.")):
                wrong.append(f"{cmd} imports {t}")
    assert not wrong, "\n".join(wrong)
    assert set(COMMANDS) <= set(_modules()), sorted(set(COMMANDS) - set(_modules()))


def test_the_package_top_holds_the_commands_and_at_most_five_other_modules():
    top = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__", "__main__"}
    others = top - set(COMMANDS)
    assert others <= set(CORE) and len(others) <= 5, sorted(others)


def test_the_command_rule_finds_a_command_that_reaches_past_its_workflow(tmp_path, monkeypatch):
    pkg = tmp_path / "dsvb_pyro"
    (pkg / "workflows").mkdir(parents=True)
    (pkg / "training").mkdir()
    for f in ("__init__.py", "workflows/__init__.py", "training/__init__.py", "training/loop.py", "workflows/fit.py"):
        (pkg / f).write_text("")
    (pkg / "fit.py").write_text("from .workflows import fit\nfrom .training.loop import x\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    monkeypatch.setattr(sys.modules[__name__], "COMMANDS", ("fit",))
    try:
        test_a_command_module_reaches_only_its_workflow_and_the_command_line_helpers()
    except AssertionError as exc:
        assert "fit imports training.loop" in str(exc)
    else:
        raise AssertionError("the command reaching past its workflow was not found")


def test_no_import_circle():
    edges = _imports(_modules())
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                raise AssertionError("import circle: " + " -> ".join(path[path.index(t) :] + [t]))
            if t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])


def test_a_long_module_says_why():
    for path in _modules().values():
        text = path.read_text()
        if text.count("\n") > LONG:
            doc = ast.get_docstring(ast.parse(text)) or ""
            assert "is long because" in doc, (
                f"dsvb_pyro/{path.relative_to(PACKAGE)}: {text.count(chr(10))} lines; split it or say why it is long"
            )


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


def _functions_taking_a_namespace(package: Path, below: int) -> list[str]:
    """Functions of modules below layer `below` with a parameter annotated as an argparse namespace, or one
    whose attributes they read as a parsed command line's (``args.method``; a positional `args` tuple
    passed on as ``*args`` is not one)."""
    found = []
    for m, path in _modules(package).items():
        if not m or _layer(m) >= below:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                read = {
                    n.value.id for n in ast.walk(node) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                }
                for arg in [*a.posonlyargs, *a.args, *a.kwonlyargs]:
                    note = ast.unparse(arg.annotation) if arg.annotation is not None else ""
                    if "Namespace" in note or (arg.arg == "args" and "args" in read):
                        found.append(f"{m}.{node.name}({arg.arg})")
    return found


def test_the_command_line_stops_at_cli_no_workflow_or_layer_below_sees_a_namespace():
    """Workflows take typed requests (cli/requests.py fills them): none imports cli/, and no function of a
    workflow or of a layer below takes the parsed command line."""
    edges = _imports(_modules())
    wrong = [
        f"{m} imports {t}" for m, ts in edges.items() if m.startswith("workflows") for t in ts if t.startswith("cli")
    ]
    cli = [i for i, (name, _) in enumerate(LAYERS) if name == "cli"][0]
    wrong += _functions_taking_a_namespace(PACKAGE, cli)
    assert not wrong, "\n".join(wrong)


def test_the_namespace_check_finds_a_function_that_takes_one(tmp_path):
    pkg = tmp_path / "dsvb_pyro"
    (pkg / "workflows").mkdir(parents=True)
    (pkg / "workflows" / "fit.py").write_text("def run(args, say=print):\n    return args.method\n")
    (pkg / "training").mkdir()
    (pkg / "training" / "x.py").write_text("import argparse\ndef f(ns: argparse.Namespace):\n    pass\n")
    cli = [i for i, (name, _) in enumerate(LAYERS) if name == "cli"][0]
    assert sorted(_functions_taking_a_namespace(pkg, cli)) == ["training.x.f(ns)", "workflows.fit.run(args)"]


def test_a_command_name_names_the_command_and_its_workflow_only():
    """`ppc.py` is the command and `workflows/ppc.py` what it does; a library module takes a name of its own
    (`plots/probabilistic.py`, `experiments/results_page.py`), so that a name says which one is meant."""
    shared = [
        m
        for m in _modules()
        if m.split(".")[-1] in COMMANDS and m not in COMMANDS and m != f"workflows.{m.split('.')[-1]}"
    ]
    assert not shared, shared
