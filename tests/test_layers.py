"""The layers import downwards only: plant_model, controller <- fmu <- cosim core <- cosim.apps (and the two
lowest know nothing of each other)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# package -> the top-level names it must never import
FORBIDDEN = {"plant_model": ("fmu", "cosim", "controller"), "controller": ("fmu", "cosim", "plant_model"),
             "fmu": ("cosim",)}  # fmu packages what the two lowest layers define: it may import both


def imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's package
                parts = path.relative_to(root).with_suffix("").parts[:-node.level]
                names.add(".".join(parts + ((node.module,) if node.module else ())))
            else:
                names.add(node.module)
    return names


def upward_imports(package: str, root: Path = ROOT) -> list[str]:
    return [f"{path.relative_to(root)} imports {name}" for path in sorted((root / package).rglob("*.py"))
            for name in sorted(imported_modules(path, root)) if name.split(".")[0] in FORBIDDEN[package]]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_layers_never_import_higher_ones(package):
    assert upward_imports(package) == []


def test_the_cosim_core_never_imports_its_applications():
    for path in (ROOT / "cosim").glob("*.py"):
        if path.name == "cli.py":  # the command line is the one place that dispatches to the applications
            continue
        for name in imported_modules(path):
            assert not name.startswith("cosim.apps"), f"{path.relative_to(ROOT)} imports {name}"


def test_the_checker_sees_a_violation(tmp_path):
    """Not vacuous: upward imports, absolute and relative, are found."""
    (tmp_path / "fmu").mkdir()
    (tmp_path / "fmu" / "a.py").write_text("from cosim import master\n")
    (tmp_path / "fmu" / "b.py").write_text("from ..cosim.master import run\nimport numpy\n")
    assert upward_imports("fmu", tmp_path) == ["fmu/a.py imports cosim", "fmu/b.py imports cosim.master"]
