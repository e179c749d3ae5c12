"""No import cycles in app/ (issue 11 target), checked on the real import graph (grimp, which
import-linter brings). Lazy imports inside functions count too; imports under ``if TYPE_CHECKING:``
(annotations only, never run) do not, as in the import-linter contracts."""

from __future__ import annotations

import grimp


def cycles_in(package: str) -> list[tuple[str, str]]:
    """Direct imports a -> b (both under ``package``) where b also reaches a: each lies on a cycle."""
    graph = grimp.build_graph(package.split(".")[0], exclude_type_checking_imports=True)
    inside = [m for m in graph.modules if m == package or m.startswith(package + ".")]
    return sorted(
        (a, b)
        for a in inside
        for b in graph.find_modules_directly_imported_by(a)
        if b.startswith(package) and graph.chain_exists(importer=b, imported=a)
    )


def test_app_has_no_import_cycles():
    assert cycles_in("app") == []
