"""The import rules that keep the architecture: ``planners`` never imports ``rover_env`` (nor
``evaluation``); ``rover_env`` never imports ``planners`` or ``evaluation``; the evaluation core
never imports a report, a study or the CLI (it does not film: the CLI passes the video recorder
as an observer); and no module imports itself round a circle. Every import counts, also one
inside a function (a lazy import is still an arrow); one under ``if TYPE_CHECKING`` does not."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RULES = (  # (the package, or module prefix, that imports; what it may never import)
    ("planners", ("rover_env", "evaluation")),
    ("rover_env", ("planners", "evaluation")),
    ("evaluation.core", ("evaluation.reports", "evaluation.studies", "evaluation.cli")),
)


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> set[str]:
    """Every module ``source`` (the text of ``module``) imports, relative imports resolved,
    ``from X import Y`` counted as ``X.Y`` too (Y may be a module)."""
    package = module if is_package else module.rpartition(".")[0]
    out = set()
    tree = ast.parse(source)
    for node in ast.walk(tree):  # what only a type checker reads is no arrow
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            node.body = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            out.add(name)
            out.update(f"{name}.{alias.name}" for alias in node.names)
    return out


def violations(module: str, imports: set[str]) -> list[str]:
    """``"A imports B"`` for each import of ``module`` that a rule forbids (``from X import Y``
    named once, as ``X`` when ``X`` itself is forbidden)."""
    out = []
    for owner, forbidden in RULES:
        if module == owner or module.startswith(owner + "."):
            bad = {name for name in imports if any(name == f or name.startswith(f + ".") for f in forbidden)}
            out += [f"{module} imports {name}" for name in sorted(bad) if name.rpartition(".")[0] not in bad]
    return out


def package_modules() -> list[Path]:
    return sorted(p for top in ("planners", "rover_env", "evaluation") for p in (ROOT / top).rglob("*.py"))


def test_the_wings_exist_and_every_module_keeps_the_import_rules():
    for wing in ("core", "runs", "reports", "studies"):
        assert (ROOT / "evaluation" / wing / "__init__.py").is_file(), f"evaluation/{wing} is missing"
    found = []
    for path in package_modules():
        module = module_name(path)
        found += violations(module, imported_modules(path.read_text(), module, path.name == "__init__.py"))
    assert not found, "\n".join(found)


@pytest.mark.parametrize("module, source, expected", [
    ("planners.gp", "def f():\n    from rover_env.fields import default_field\n", ["planners.gp imports rover_env.fields"]),
    ("rover_env.rover", "from planners import fit_gp\n", ["rover_env.rover imports planners"]),
    ("evaluation.core.mission", "from ..studies import horizons\n",
     ["evaluation.core.mission imports evaluation.studies"]),
    ("evaluation.core.config", "from .. import cli\n", ["evaluation.core.config imports evaluation.cli"]),
    ("evaluation.studies.horizons", "from ..core.mission import run_episode\nfrom ..cli import main\n", []),
    ("evaluation.core.mission", "def film():\n    from ..reports.video import EpisodeVideo\n",
     ["evaluation.core.mission imports evaluation.reports.video"]),
    ("evaluation.reports.video", "from ..core.planning import planned_path\nimport numpy\n", []),
])
def test_the_rules_catch_an_arrow_the_wrong_way(module, source, expected):
    assert violations(module, imported_modules(source, module)) == expected


def import_graph(root: Path, packages=("planners", "rover_env", "evaluation")) -> dict[str, set[str]]:
    """module -> the project's modules it imports (any import, lazy ones too), the modules of
    ``packages`` under ``root``; ``from X import Y`` is an arrow to the module ``Y`` if it is one,
    else to ``X``."""
    paths = {}
    for top in packages:
        for path in sorted((root / top).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            paths[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for module, path in paths.items():
        arrows = set()
        for name in imported_modules(path.read_text(), module, path.name == "__init__.py"):
            while name and name not in paths:
                name = name.rpartition(".")[0]
            if name and name != module:
                arrows.add(name)
        graph[module] = arrows
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm), each
    sorted: every module of one imports, at some remove, every other."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for other in sorted(graph.get(module, ())):
            if other not in index:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in on_stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            component = []
            while True:
                other = stack.pop()
                on_stack.discard(other)
                component.append(other)
                if other == module:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return sorted(circles)


def test_no_module_imports_itself_round_a_circle():
    circles = import_circles(import_graph(ROOT))
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_circle_check_catches_a_circle_planted_through_a_lazy_import(tmp_path):
    package = tmp_path / "planners"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from .b import helper\n")
    (package / "b.py").write_text("def helper():\n    from . import c\n")
    (package / "c.py").write_text("import planners.a\n")
    (package / "d.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import x\n")
    (package / "e.py").write_text("from .d import y\n")
    graph = import_graph(tmp_path, ("planners",))
    assert graph["planners.b"] == {"planners", "planners.c"} and graph["planners.d"] == set()
    assert import_circles(graph) == [["planners.a", "planners.b", "planners.c"]]


def test_the_world_factorys_keywords_are_the_loops_and_the_settings_declared_for_worlds():
    from evaluation.core.settings import world_setting_names
    from rover_env.contract import ENERGY_KEYWORDS, WORLD_FACTORY_KEYWORDS

    assert set(WORLD_FACTORY_KEYWORDS) == {"field", "seed", "starts", "budget", *world_setting_names(), *ENERGY_KEYWORDS}

