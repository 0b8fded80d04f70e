"""The import rules that keep the architecture: ``planners`` never imports ``rover_env`` (nor
``evaluation``); ``rover_env`` never imports ``planners`` or ``evaluation``; the evaluation core
never imports a study or the CLI. Every import counts, also one inside a function (a lazy
import is still an arrow)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RULES = (  # (the package, or module prefix, that imports; what it may never import)
    ("planners", ("rover_env", "evaluation")),
    ("rover_env", ("planners", "evaluation")),
    ("evaluation.core", ("evaluation.studies", "evaluation.cli")),
)


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> set[str]:
    """Every module ``source`` (the text of ``module``) imports, relative imports resolved,
    ``from X import Y`` counted as ``X.Y`` too (Y may be a module)."""
    package = module if is_package else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(source)):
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
    ("evaluation.core.mission", "from ..reports.video import EpisodeVideo\nimport numpy\n", []),
])
def test_the_rules_catch_an_arrow_the_wrong_way(module, source, expected):
    assert violations(module, imported_modules(source, module)) == expected
