"""The core (vehicle, approximators, control, sim and their helpers) takes plain arguments: it never imports the
experiment layer (the config schema, Hydra, OmegaConf), so data flows one way, config -> objects -> run."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hsuav_torch"
CORE = ["vehicle", "approximators", "control", "sim", "integrators.py", "columns.py", "_lowering.py", "_checks.py",
        "counter_rng.py", "errors.py"]
FORBIDDEN = ("hsuav_torch.experiment", "hydra", "omegaconf")


def _imports(source: str, package: str) -> list[tuple[int, str]]:
    """(line, absolute name) of every import in ``source``, a module of ``package`` (relative imports resolved)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            out += [(node.lineno, f"{module}.{a.name}" if node.level else module) for a in node.names]
    return out


@pytest.mark.parametrize("part", CORE)
def test_the_core_never_imports_the_experiment_layer(part: str) -> None:
    paths = sorted((PACKAGE / part).rglob("*.py")) if (PACKAGE / part).is_dir() else [PACKAGE / part]
    bad = [f"{p.relative_to(PACKAGE.parent)}:{line}: {name}" for p in paths
           for line, name in _imports(p.read_text(), ".".join(p.relative_to(PACKAGE.parent).parts[:-1]))
           if name.startswith(FORBIDDEN) or name.startswith("hsuav_torch.config")]
    assert not bad, "the core imports the experiment layer:\n" + "\n".join(bad)


def test_the_check_resolves_relative_imports() -> None:
    source = "from ..experiment.config import ExperimentConfig\nimport omegaconf\nfrom . import plant\n"
    assert [n for _, n in _imports(source, "hsuav_torch.sim")] == [
        "hsuav_torch.experiment.config.ExperimentConfig", "omegaconf", "hsuav_torch.sim.plant"]


def _module_of(name: str) -> str | None:
    """The package module an imported name lives in (``a.b.c.Name`` -> ``a.b.c`` when a/b/c.py exists)."""
    parts = name.split(".")
    while parts:
        path = PACKAGE.parent.joinpath(*parts)
        if path.with_suffix(".py").exists() or (path / "__init__.py").exists():
            return ".".join(parts)
        parts.pop()
    return None


def _module_level(source: str) -> str:
    """``source`` without its function and class bodies: the imports a module runs when it is imported (those under
    ``if TYPE_CHECKING:`` included), not those a function defers to its call."""
    tree = ast.parse(source)
    tree.body = [n for n in tree.body if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
    return ast.unparse(tree)


def test_no_import_circle_among_the_experiment_modules() -> None:
    """The experiment layer's modules import one another as a tree (schema -> instantiate -> grid -> validation ->
    plan -> simulation -> app), never in a circle, type-checking imports included."""
    graph: dict[str, set[str]] = {}
    for path in sorted((PACKAGE / "experiment").glob("*.py")):
        name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        package = name.rpartition(".")[0]
        graph[name] = {m for _, n in _imports(_module_level(path.read_text()), package)
                       if (m := _module_of(n)) and m.startswith("hsuav_torch.experiment.") and m != name}
    done: set[str] = set()

    def visit(node: str, path: list[str]) -> None:
        if node in path:
            raise AssertionError("import circle: " + " -> ".join(path[path.index(node):] + [node]))
        if node in done:
            return
        for nxt in sorted(graph.get(node, ())):
            visit(nxt, path + [node])
        done.add(node)

    for node in graph:
        visit(node, [])
    assert "hsuav_torch.experiment.config" in graph and not graph["hsuav_torch.experiment.config"]
