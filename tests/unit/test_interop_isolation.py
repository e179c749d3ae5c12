"""InterUSS's ``interuss-monitoring`` is a test dependency only: nothing in ``app/`` imports it, and the
service's package does not depend on it (it lives in the interop venv, ``scripts/interop_venv.sh``)."""

from __future__ import annotations

import ast
import tomllib

from tests.conftest import REPO


def imported_roots(path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_app_never_imports_interuss_monitoring():
    offenders = [
        p.relative_to(REPO) for p in (REPO / "app").rglob("*.py") if "monitoring" in imported_roots(p)
    ]
    assert offenders == []


def test_the_package_does_not_depend_on_it_and_the_interop_venv_pins_it():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"] + [
        d for ds in project.get("optional-dependencies", {}).values() for d in ds
    ]
    assert not [d for d in deps if d.lower().startswith("interuss")]
    pins = [
        line.strip()
        for line in (REPO / "tests" / "interop" / "requirements.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert pins and all("==" in p for p in pins), pins
    assert any(p.startswith("interuss-monitoring==") for p in pins)
