"""Validate JSON bodies against the shared interface YAMLs (OpenAPI 3.0 schemas), read from ../shared.

* :func:`flight_planning_errors` checks a body against a schema of
  ``interfaces/flight_planning/v1/flight_planning.yaml`` (whose ``./uas.yaml#/...`` references to the
  sibling files resolve through a ``referencing`` registry that loads them on demand);
* :func:`f3548_errors` checks against a schema of ``interfaces/astm-f3548/utm.yaml``.

Both return a list of readable error strings (empty: valid), so a test can assert ``== []`` and show
every violation at once. The validator is ``openapi-schema-validator``'s OAS 3.0 one (``nullable``,
boolean ``exclusiveMinimum``) with its format checker (``date-time``, ``uuid`` ...). The spec files are
never copied into the project.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import yaml
from openapi_schema_validator import OAS30Validator, oas30_format_checker
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT4

INTERFACES = Path(__file__).resolve().parents[1] / ".." / "shared" / "interfaces"
FLIGHT_PLANNING = (INTERFACES / "flight_planning" / "v1" / "flight_planning.yaml").resolve()
UTM = (INTERFACES / "astm-f3548" / "utm.yaml").resolve()


@functools.lru_cache(maxsize=32)
def _load(uri: str) -> Resource:
    path = Path(uri.removeprefix("file://"))
    return Resource(contents=yaml.safe_load(path.read_text()), specification=DRAFT4)


def _retrieve(uri: str) -> Resource:
    if not uri.startswith("file://"):
        raise LookupError(f"only local spec files are resolved, not {uri}")
    return _load(uri)


@functools.lru_cache(maxsize=4)
def _registry() -> Registry:
    return Registry(retrieve=_retrieve)  # type: ignore[call-arg]


def schema_errors(spec: Path, schema_name: str, body: Any) -> list[str]:
    """Violations of ``body`` against ``#/components/schemas/<schema_name>`` of the spec file ``spec``."""
    uri = spec.resolve().as_uri()
    doc = _load(uri).contents
    if schema_name not in doc.get("components", {}).get("schemas", {}):
        raise KeyError(f"{spec.name} has no schema {schema_name!r}")
    validator = OAS30Validator(
        {"$ref": f"{uri}#/components/schemas/{schema_name}"},
        registry=_registry(),
        format_checker=oas30_format_checker,
    )
    out = []
    for err in sorted(validator.iter_errors(body), key=lambda e: list(e.absolute_path)):
        where = "/".join(str(p) for p in err.absolute_path) or "<body>"
        out.append(f"{schema_name}: {where}: {err.message}")
    return out


def flight_planning_errors(schema_name: str, body: Any) -> list[str]:
    """Violations against a schema of flight_planning.yaml (e.g. ``UpsertFlightPlanResponse``)."""
    return schema_errors(FLIGHT_PLANNING, schema_name, body)


def f3548_errors(schema_name: str, body: Any) -> list[str]:
    """Violations against a schema of the F3548-21 utm.yaml (e.g. ``GetOperationalIntentDetailsResponse``)."""
    return schema_errors(UTM, schema_name, body)
