"""What the interop driver needs around InterUSS's client: our dev-token auth adapter, their schema
validation of every body against the shared YAMLs, and a small F3548 USS that receives our
notifications (checked with their token validation and their types).

Runs in the interop venv (Python 3.13, ``interuss-monitoring``), never in the service's Python.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import re
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import flask
import jwt
import yaml
from implicitdict import ImplicitDict
from monitoring.monitorlib import auth_validation, schema_validation
from monitoring.monitorlib.fetch import Query
from monitoring.monitorlib.infrastructure import AuthAdapter
from uas_standards.astm.f3548.v21 import api as f3548
from werkzeug.serving import make_server

SCOPE_SC = "utm.strategic_coordination"
_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


# -------------------------------------------------------------------- auth


class DevTokenAdapter(AuthAdapter):
    """Their ``AuthAdapter``, minting each token it is asked for as ``python -m app token`` does
    (:func:`app.adapters.tokens.mint_dev_token`): RS256, signed by the service's dev key pair in
    ``key_dir`` (``AUTH_DEV_KEY_DIR``; the service makes it at start-up in ``AUTH_MODE=dev``), ``kid``
    ``dev-`` + the first 16 hex digits of the public PEM's SHA-256, claims ``sub``, ``aud``, space-separated
    ``scope``, ``iat``/``nbf``/``exp``, ``jti`` and ``iss`` when the service has one.

    ``intended_audience`` (their convention: the host name of the server called) is not used: the
    service checks its own ``AUTH_AUDIENCE``. Signing here rather than spawning the CLI per scope set
    saves seconds per token on a loaded machine (the service's package is not in this venv anyway).
    """

    def __init__(
        self, key_dir: Path, subject: str, audience: str, issuer: str | None = None, ttl_s: int = 3600
    ) -> None:
        super().__init__()
        self.key_dir = Path(key_dir)
        self.subject = subject
        self.audience = audience
        self.issuer = issuer
        self.ttl_s = ttl_s
        self.minted: list[tuple[str, ...]] = []

    def issue_token(self, intended_audience: str, scopes: list[str]) -> str:
        private = (self.key_dir / "dev-private.pem").read_bytes()
        public = (self.key_dir / "dev-public.pem").read_bytes()
        now = int(time.time())
        claims: dict[str, Any] = {
            "sub": self.subject,
            "aud": self.audience,
            "scope": " ".join(scopes),
            "iat": now,
            "nbf": now,
            "exp": now + self.ttl_s,
            "jti": uuid.uuid4().hex,
        }
        if self.issuer:
            claims["iss"] = self.issuer
        kid = "dev-" + hashlib.sha256(public).hexdigest()[:16]
        self.minted.append(tuple(scopes))
        return jwt.encode(claims, private, algorithm="RS256", headers={"kid": kid})


# -------------------------------------------------------------------- schema validation


@functools.cache
def _spec(path: Path) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())


_EXTERNAL_REF = re.compile(r"^(?:\./)?([\w.-]+\.yaml)#(/components/schemas/[\w.-]+)$")


def _local_refs(node: Any, found: set[str]) -> Any:
    """``node`` with each ``other.yaml#/components/schemas/X`` $ref made ``#/components/schemas/X``."""
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            m = _EXTERNAL_REF.match(v) if k == "$ref" and isinstance(v, str) else None
            if m:
                found.add(m.group(1))
                out[k] = "#" + m.group(2)
            else:
                out[k] = _local_refs(v, found)
        return out
    if isinstance(node, list):
        return [_local_refs(v, found) for v in node]
    return node


@functools.cache
def bundled(spec: Path) -> Path:
    """``spec`` as one document: the schemas of the sibling YAMLs it refers to merged into its own
    ``components.schemas`` (no name is defined twice there), every $ref local. Their validator resolves
    $refs as JSON documents, so it cannot follow flight_planning.yaml's references to sibling YAML files;
    the content is unchanged. A spec without external references is returned as it is."""
    seen: set[str] = set()
    doc = _local_refs(_spec(spec), seen)
    if not seen:
        return spec
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    todo, done = sorted(seen), {spec.name}
    while todo:
        name = todo.pop()
        if name in done:
            continue
        done.add(name)
        more: set[str] = set()
        theirs = _local_refs(_spec(spec.parent / name), more).get("components", {}).get("schemas", {})
        for key, value in theirs.items():
            if key in schemas and schemas[key] != value:
                raise ValueError(f"{key} is defined differently in {name} and elsewhere")
            schemas[key] = value
        todo += sorted(more - done)
    out = Path(tempfile.mkdtemp(prefix="interop-spec-")) / spec.name
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def _template_regex(template: str) -> re.Pattern[str]:
    return re.compile("^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template)) + "$")


def _schema_name(node: dict[str, Any] | None) -> str | None:
    ref = ((node or {}).get("content") or {}).get("application/json", {}).get("schema", {}).get("$ref")
    if ref and ref.startswith("#/components/schemas/"):
        return ref.rsplit("/", 1)[1]
    return None


@dataclass
class SchemaChecker:
    """Validates request and response bodies with their ``schema_validation.validate`` against the
    shared YAMLs: ``/flight_planning/v1/...`` against flight_planning.yaml (whose paths start after
    that prefix), the rest against the F3548 utm.yaml. Operations not in the YAMLs are listed apart."""

    interfaces: Path
    validated: int = 0
    errors: list[str] = field(default_factory=list)
    not_in_yamls: list[str] = field(default_factory=list)

    def _specs(self) -> list[tuple[str, Path]]:
        return [
            ("/flight_planning/v1", self.interfaces / "flight_planning" / "v1" / "flight_planning.yaml"),
            ("", self.interfaces / "astm-f3548" / "utm.yaml"),
        ]

    def operation(self, method: str, path: str) -> tuple[Path, dict[str, Any]] | None:
        for prefix, spec in self._specs():
            if prefix and not path.startswith(prefix + "/"):
                continue
            rel = path[len(prefix) :]
            for template, ops in _spec(spec)["paths"].items():
                if _template_regex(template).match(rel) and method.lower() in ops:
                    return spec, ops[method.lower()]
        return None

    def schema(self, spec: Path, name: str, body: Any, where: str) -> list[str]:
        """Their validation of ``body`` against ``components.schemas.<name>`` of ``spec``."""
        self.validated += 1
        found = schema_validation.validate(str(bundled(spec)), f"components.schemas.{name}", body)
        out = [f"{where}: {name}: {e.json_path}: {e.message}" for e in found]
        self.errors += out
        return out

    def query(self, q: Query) -> list[str]:
        """Validate one of their ``Query`` records (request body and response body)."""
        method, path = q.request.method, urlparse(q.request.url).path
        where = f"{method} {path} -> {q.status_code}"
        found = self.operation(method, path)
        if found is None:
            self.not_in_yamls.append(f"{method} {_UUID.sub('{id}', path)}")
            return []
        spec, op = found
        out: list[str] = []
        req = _schema_name(op.get("requestBody"))
        if req and q.request.json is not None:
            out += self.schema(spec, req, q.request.json, where + " (request)")
        responses = op.get("responses", {})
        declared = responses.get(str(q.status_code)) or responses.get("default")
        name = _schema_name(declared)
        if name:
            if q.response.json is None:
                self.validated += 1
                out.append(f"{where}: a {name} was declared but the body is not JSON")
                self.errors += out[-1:]
            else:
                out += self.schema(spec, name, q.response.json, where)
        return out


# -------------------------------------------------------------------- F3548 notification receiver


@dataclass
class Notification:
    body: dict[str, Any]
    parsed: f3548.PutOperationalIntentDetailsParameters | None
    problems: list[str]


class NotificationReceiver:
    """A USS's ``POST /uss/v1/operational_intents`` (notifyOperationalIntentDetailsChanged) as their
    mock_uss serves it: the token checked by their ``requires_scope_decorator`` (RS256 against
    ``public_key``, ``aud`` in ``audience``, scope utm.strategic_coordination), the body parsed with
    their type and validated against utm.yaml; answers 204. Runs in a thread on 127.0.0.1."""

    def __init__(self, public_key: str, audience: str, checker: SchemaChecker, utm_yaml: Path) -> None:
        self.notifications: list[Notification] = []
        self.refused: list[str] = []
        self._lock = threading.Lock()
        app = flask.Flask("interop-receiver")
        requires_scope = auth_validation.requires_scope_decorator(public_key, audience)

        @app.errorhandler(auth_validation.InvalidAccessTokenError)
        def bad_token(e: Exception) -> tuple[str, int]:
            self.refused.append(f"401 {e}")
            return str(e), 401

        @app.errorhandler(auth_validation.InvalidScopeError)
        def bad_scope(e: Exception) -> tuple[str, int]:
            self.refused.append(f"403 {e}")
            return str(e), 403

        @app.route("/uss/v1/operational_intents", methods=["POST"])
        @requires_scope(SCOPE_SC)
        def notify() -> tuple[str, int]:
            body = flask.request.get_json(silent=True) or {}
            problems = checker.schema(
                utm_yaml, "PutOperationalIntentDetailsParameters", body, "notification to the receiver"
            )
            parsed = None
            try:
                parsed = ImplicitDict.parse(body, f3548.PutOperationalIntentDetailsParameters)
            except (ValueError, TypeError, KeyError) as exc:
                problems.append(f"parse: {exc}")
            with self._lock:
                self.notifications.append(Notification(body, parsed, problems))
            return "", 204

        logging.getLogger("werkzeug").setLevel(logging.ERROR)  # no line per request on stderr
        self._server = make_server("127.0.0.1", 0, app, threaded=True)
        self.base_url = f"http://127.0.0.1:{self._server.server_port}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def about(self, intent_id: str) -> list[Notification]:
        with self._lock:
            return [n for n in self.notifications if n.body.get("operational_intent_id") == intent_id]

    def close(self) -> None:
        self._server.shutdown()
