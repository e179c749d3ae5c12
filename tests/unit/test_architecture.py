"""Architecture targets of issue 11 that a linter does not check: small use-case modules, typed ports.

(The import cycles are checked in ``test_import_cycles.py``, the layer contracts by ``lint-imports``.)
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path

from app.services import context, ports

SERVICES = Path(__file__).resolve().parents[2] / "app" / "services"
MAX_LINES = 300


REPO = SERVICES.parents[1]
MAX_MODULE_LINES = 500  # issue 21: no module in app/ or benchmarks/ over 500 lines
LONG_ON_PURPOSE = "spec-defined table"  # the marker a longer generated or spec-defined module carries
KERNEL = {"__init__.py", "context.py", "ports.py", "process_ports.py", "errors.py", "conversions.py"}
KERNEL |= {"airspace_view.py", "view_reads.py"}  # the process's view of the airspace, and its reads


def test_no_module_in_app_services_is_over_300_lines():
    sizes = {str(p.relative_to(SERVICES)): len(p.read_text().splitlines()) for p in SERVICES.rglob("*.py")}
    assert len(sizes) > 30, "no modules found"
    assert {name: n for name, n in sizes.items() if n > MAX_LINES} == {}


def test_only_the_shared_kernel_lies_directly_under_app_services():
    """The use cases live in capability packages (operations, flight, airspace, uss, flight_planning)."""
    direct = {p.name for p in SERVICES.glob("*.py")}
    assert direct <= KERNEL and len(direct - {"__init__.py"}) <= 7
    packages = {p.parent.name for p in SERVICES.glob("*/__init__.py")}
    assert packages >= {"operations", "flight", "airspace", "uss", "flight_planning", "records"}


def oversized(root: Path) -> dict[str, int]:
    """Modules under ``root`` over the line limit that do not say they are a generated or spec table."""
    out = {}
    for p in root.rglob("*.py"):
        text = p.read_text()
        n = len(text.splitlines())
        if n > MAX_MODULE_LINES and LONG_ON_PURPOSE not in text[:2000]:
            out[str(p.relative_to(REPO))] = n
    return out


def test_no_module_in_app_or_benchmarks_is_over_500_lines():
    assert oversized(REPO / "app") == {} and oversized(REPO / "benchmarks") == {}


def test_the_size_check_can_fail(tmp_path: Path):
    (tmp_path / "big.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    (tmp_path / "table.py").write_text(f'"""A {LONG_ON_PURPOSE}."""\n' + "x = 1\n" * (MAX_MODULE_LINES + 1))
    global REPO
    saved, REPO = REPO, tmp_path
    try:
        assert oversized(tmp_path) == {"big.py": MAX_MODULE_LINES + 1}
    finally:
        REPO = saved


def _mentions_bare_any(hint: object) -> bool:
    """True when ``hint`` is ``Any`` or contains it other than as the value type of a JSON dict."""
    if hint is typing.Any:
        return True
    args = typing.get_args(hint)
    if typing.get_origin(hint) is dict and args[:1] == (str,) and args[1:] == (typing.Any,):
        return False  # dict[str, Any]: a JSON object
    return any(_mentions_bare_any(a) for a in args)


def _protocols() -> list[type]:
    return [
        obj
        for _, obj in inspect.getmembers(ports, inspect.isclass)
        if obj.__module__ == ports.__name__ and getattr(obj, "_is_protocol", False)
    ]


def test_the_ports_are_protocols_without_any():
    protocols = _protocols()
    assert {p.__name__ for p in protocols} >= {"UnitOfWork", "OperationRepository", "VolumeRepository"}
    untyped = []
    for proto in protocols:
        hints = typing.get_type_hints(proto)
        untyped += [f"{proto.__name__}.{k}" for k, h in hints.items() if _mentions_bare_any(h)]
        for name, fn in inspect.getmembers(proto, inspect.isfunction):
            if name.startswith("_") and name != "__call__":
                continue
            for k, h in typing.get_type_hints(fn).items():
                if _mentions_bare_any(h):
                    untyped.append(f"{proto.__name__}.{name}({k})")
    assert untyped == []


def test_the_service_context_is_typed_by_the_ports():
    hints = typing.get_type_hints(context.ServiceContext)
    fields = {f.name for f in dataclasses.fields(context.ServiceContext)}
    assert fields == set(hints) and not any(_mentions_bare_any(h) for h in hints.values())
    assert hints["uow"] == ports.UnitOfWorkFactory


def test_the_bare_any_check_can_fail():
    assert _mentions_bare_any(typing.Any) and _mentions_bare_any(list[typing.Any])
    assert not _mentions_bare_any(dict[str, typing.Any]) and not _mentions_bare_any(int | None)


def _public_methods(cls: type) -> dict[str, inspect.Signature]:
    return {
        name: inspect.signature(fn)
        for name, fn in inspect.getmembers(cls, inspect.isfunction)
        if not name.startswith("_") or name in ("__enter__", "__exit__")
    }


def test_the_database_adapters_implement_the_ports():
    """Each repository of the unit of work has every method of its port, with the same parameters."""
    from app.adapters.db import repositories as r
    from app.adapters.db import telemetry_repository as f
    from app.adapters.db import uss_repositories as u
    from app.adapters.db.uow import UnitOfWork

    implementations = {
        ports.UnitOfWork: UnitOfWork,
        ports.StateRepository: r.StateRepository,
        ports.AirspaceRepository: r.AirspaceRepository,
        ports.ConstraintRepository: r.ConstraintRepository,
        ports.OperationRepository: r.OperationRepository,
        ports.VolumeRepository: r.VolumeRepository,
        ports.JobRepository: r.JobRepository,
        ports.ForeignIntentRepository: u.ForeignIntentRepository,
        ports.SubscriptionRepository: u.SubscriptionRepository,
        ports.OutboxWriter: u.OutboxWriter,
        ports.TelemetryRepository: f.TelemetryRepository,
        ports.OperatorEventRepository: f.OperatorEventRepository,
        ports.FlightStatusRepository: f.FlightStatusRepository,
    }
    mismatches = []
    for port, impl in implementations.items():
        have = _public_methods(impl)
        for name, sig in _public_methods(port).items():
            if name not in have:
                mismatches.append(f"{impl.__name__}.{name} missing")
            elif list(have[name].parameters) != list(sig.parameters):
                mismatches.append(f"{impl.__name__}.{name}{have[name]} != {port.__name__}.{name}{sig}")
    assert mismatches == []
    attributes = set(typing.get_type_hints(ports.UnitOfWork))
    assert attributes <= set(UnitOfWork.__init__.__code__.co_names) | set(
        UnitOfWork.__enter__.__code__.co_names
    )


SEAM_PARAMETERS = {"ctx": "ServiceContext", "uow": "UnitOfWork"}


def _seam_annotations(source: str) -> list[tuple[str, str, str]]:
    """(function, parameter, annotation) of every ``ctx`` / ``uow`` parameter in ``source``."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for a in node.args.posonlyargs + node.args.args + node.args.kwonlyargs:
                if a.arg in SEAM_PARAMETERS:
                    found.append(
                        (node.name, a.arg, "" if a.annotation is None else ast.unparse(a.annotation))
                    )
    return found


def test_the_use_cases_take_a_typed_context_and_unit_of_work():
    """mypy checks the calls; this keeps the seams from going back to ``Any`` (or no annotation)."""
    wrong = [
        f"{path.name}:{fn}({arg}: {ann or '?'})"
        for path in sorted(SERVICES.glob("*.py"))
        for fn, arg, ann in _seam_annotations(path.read_text())
        if ann != SEAM_PARAMETERS[arg]
    ]
    assert wrong == []


def test_the_seam_check_can_fail():
    bad = "def f(ctx: Any, uow) -> None: ...\ndef g(ctx: ServiceContext, uow: UnitOfWork) -> None: ..."
    assert _seam_annotations(bad) == [
        ("f", "ctx", "Any"),
        ("f", "uow", ""),
        ("g", "ctx", "ServiceContext"),
        ("g", "uow", "UnitOfWork"),
    ]
