"""The experiment package's import graph: no cycles; the registry imports no task kind."""

from __future__ import annotations

import ast
from pathlib import Path

import geovo.experiment

PKG = Path(geovo.experiment.__file__).parent
PREFIX = "geovo.experiment."


def _imports(path: Path) -> set[str]:
    """geovo.experiment modules imported anywhere in the file (also inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    mods = {p.stem for p in PKG.glob("*.py")}
    return {m[len(PREFIX):].split(".")[0] for m in found if m.startswith(PREFIX)} & mods


def graph() -> dict[str, set[str]]:
    return {p.stem: _imports(p) - {p.stem} for p in PKG.glob("*.py") if p.stem != "__init__"}


def test_no_import_cycles_in_experiment_package():
    g = graph()
    state: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> None:
        state[n] = 1
        for m in g.get(n, ()):
            assert state.get(m) != 1, f"import cycle: {' -> '.join([*path, m])}"
            if m not in state:
                visit(m, [*path, m])
        state[n] = 2

    for n in g:
        if n not in state:
            visit(n, [n])


def test_registry_depends_on_no_task_kind():
    g = graph()
    kinds = {n for n, deps in g.items() if "registry" in deps} - {"kinds", "tasks"}
    assert {"vo_task", "toy_task"} <= kinds  # the modules that register
    assert g["registry"] <= {"grid", "spec"}, g["registry"]
    assert not (g["tasks"] & kinds), "execution imports a task kind directly"


def test_graph_sees_a_cycle_when_there_is_one(tmp_path, monkeypatch):
    """The checker itself: a module pair importing each other is reported."""
    (tmp_path / "a.py").write_text("from geovo.experiment.b import x\n")
    (tmp_path / "b.py").write_text("def f():\n    import geovo.experiment.a\n")
    monkeypatch.setattr(__import__(__name__), "PKG", tmp_path)
    g = graph()
    assert g["a"] == {"b"} and g["b"] == {"a"}
