"""Authentication: OAuth2 bearer JWTs (RS256) and scope checks for the FastAPI routes.

Tokens are verified with PyJWT against a configured PEM public key (``AUTH_PUBLIC_KEY_FILE``) or a JWKS
file (``AUTH_JWKS_FILE``, the key picked by the token's ``kid``). A token must be RS256-signed, unexpired
(``exp``, with ``AUTH_LEEWAY_S`` of clock skew), for our audience (``aud`` = ``AUTH_AUDIENCE``), from
``AUTH_ISSUER`` when one is set, and carry ``sub``. Scopes come from the ``scope`` claim (space
separated, as in RFC 8693 / the F3548 ecosystem) or ``scp`` (a list).

Scopes:

* ``utm.strategic_coordination``: another USS calling the F3548 USS-to-USS endpoints (ASTM F3548-21).
* ``uam.operations.write``: an operator submitting, modifying and cancelling its own operations.
* ``uam.operations.read``: reading operations, contracts, jobs and volumes.
* ``uam.airspace.write``: an airspace manager importing the airspace and managing constraints.
* ``interuss.flight_planning.plan``: the InterUSS test driver's virtual user (``/flight_planning/v1``
  flight plans and user notifications).
* ``interuss.flight_planning.direct_automated_test``: the test director (status, clear area, delete).

Modes (``AUTH_MODE``):

* ``jwt`` (the default): production. A public key or JWKS file is required; the process refuses to start
  without one.
* ``dev``: development only, chosen explicitly (``make run`` does). Tokens are still required and still
  verified, but against a local RSA key pair generated once into ``AUTH_DEV_KEY_DIR`` (default
  ``$XDG_CACHE_HOME/uam-deconfliction`` or ``~/.cache/uam-deconfliction``), so anyone on this machine can
  mint one with ``python -m app token``. A loud warning is logged at start-up.
* ``none``: no authentication at all (tests of other concerns): every request acts as the principal
  ``anonymous`` with every scope. Also explicit only, with a loud warning at start-up.

Failures are RFC 9457 problem+json: 401 (with ``WWW-Authenticate: Bearer``) for a missing, malformed,
tampered, expired or wrong-audience token, 403 for a valid token without the required scope or for a
principal that does not own the resource.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import jwt
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import rsa
from fastapi import Depends, FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.adapters.tokens import (  # noqa: F401  (re-exported: the API's scopes and dev tokens)
    ALGORITHM,
    ALL_SCOPES,
    DEV_PRIVATE_KEY,
    DEV_PUBLIC_KEY,
    OPERATOR_SCOPES,
    SCOPE_AIRSPACE_WRITE,
    SCOPE_FLIGHT_PLANNING_PLAN,
    SCOPE_FLIGHT_PLANNING_TEST,
    SCOPE_OPERATIONS_READ,
    SCOPE_OPERATIONS_WRITE,
    SCOPE_STRATEGIC_COORDINATION,
    DevKeyPair,
    ensure_dev_keypair,
    mint_dev_token,
    mint_token,
)
from app.api.errors import PROBLEM, PROBLEM_SCHEMA, problem_body
from app.settings import AuthSettings

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Principal:
    """The authenticated caller: ``subject`` (the token's ``sub``) and its granted scopes."""

    subject: str
    scopes: frozenset[str] = field(default_factory=frozenset)
    claims: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def has(self, scope: str) -> bool:
        return scope in self.scopes


class AuthError(Exception):
    """Authentication (401) or authorisation (403) failure, rendered as problem+json."""

    def __init__(self, status: int, detail: str, error: str | None = None) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.error = error  # RFC 6750 error code for WWW-Authenticate

    @property
    def title(self) -> str:
        return "Unauthorized" if self.status == 401 else "Forbidden"

    def headers(self) -> dict[str, str]:
        if self.status == 401:
            value = 'Bearer realm="uam-deconfliction"'
            if self.error:
                value += f', error="{self.error}", error_description="{self.detail}"'
            return {"WWW-Authenticate": value}
        if self.error:
            return {"WWW-Authenticate": f'Bearer error="{self.error}"'}
        return {}

    def problem(self) -> dict[str, Any]:
        return problem_body(self.status, self.title, self.detail)


def unauthorized(detail: str, error: str | None = "invalid_token") -> AuthError:
    return AuthError(401, detail, error)


def forbidden(detail: str, error: str | None = None) -> AuthError:
    return AuthError(403, detail, error)


# -------------------------------------------------------------------- keys


class KeyStore:
    """Public keys that may sign tokens: one PEM key, or the RSA keys of a JWKS file (by ``kid``)."""

    def __init__(self, keys: dict[str | None, Any]) -> None:
        if not keys:
            raise ValueError("no signing keys")
        self._keys = keys

    @classmethod
    def from_pem(cls, pem: bytes) -> KeyStore:
        key = serialization.load_pem_public_key(pem)
        if not isinstance(key, rsa.RSAPublicKey):
            raise ValueError("the public key is not an RSA key")
        return cls({None: key})

    @classmethod
    def from_pem_file(cls, path: Path) -> KeyStore:
        return _load_keys(path, "AUTH_PUBLIC_KEY_FILE", lambda p: cls.from_pem(p.read_bytes()))

    @classmethod
    def from_jwks(cls, text: str) -> KeyStore:
        try:
            jwks = jwt.PyJWKSet.from_json(text)
        except (jwt.PyJWKSetError, json.JSONDecodeError, ValueError) as exc:
            raise ValueError(f"invalid JWKS: {exc}") from None
        keys = {k.key_id: k.key for k in jwks.keys if k.key_type == "RSA"}
        if not keys:
            raise ValueError("the JWKS holds no RSA key")
        return cls(keys)

    @classmethod
    def from_jwks_file(cls, path: Path) -> KeyStore:
        return _load_keys(path, "AUTH_JWKS_FILE", lambda p: cls.from_jwks(p.read_text()))

    def key_for(self, kid: str | None) -> Any:
        if None in self._keys and len(self._keys) == 1:
            return self._keys[None]  # a single configured PEM key signs every token
        if kid is None:
            if len(self._keys) == 1:
                return next(iter(self._keys.values()))
            raise unauthorized("the token has no 'kid' and several keys are configured")
        if kid not in self._keys:
            raise unauthorized(f"unknown signing key id {kid!r}")
        return self._keys[kid]


def _load_keys(path: Path, setting: str, parse: Callable[[Path], KeyStore]) -> KeyStore:
    """``parse(path)``; a file that cannot be read or parsed is a ValueError naming ``setting``."""
    try:
        return parse(Path(path))
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot load {setting} {path}: {exc}") from None


class TokenVerifier:
    """Verifies RS256 bearer tokens and turns them into a :class:`Principal`."""

    def __init__(
        self,
        keys: KeyStore,
        audience: str,
        issuer: str | None = None,
        leeway_s: float = 30.0,
        mode: str = "jwt",
    ) -> None:
        self.keys = keys
        self.audience = audience
        self.issuer = issuer
        self.leeway_s = leeway_s
        self.mode = mode

    def verify(self, token: str) -> Principal:
        """Raise :class:`AuthError` (401) unless ``token`` is valid; return its principal."""
        try:
            header = jwt.get_unverified_header(token)
        except jwt.DecodeError:
            raise unauthorized("malformed token") from None
        if header.get("alg") != ALGORITHM:
            raise unauthorized(f"token algorithm must be {ALGORITHM}")
        key = self.keys.key_for(header.get("kid"))
        try:
            claims = jwt.decode(
                token,
                key,
                algorithms=[ALGORITHM],
                audience=self.audience,
                issuer=self.issuer,
                leeway=self.leeway_s,
                options={"require": ["exp", "sub", "aud"]},
            )
        except jwt.ExpiredSignatureError:
            raise unauthorized("token expired") from None
        except jwt.InvalidAudienceError:
            raise unauthorized(f"token audience is not {self.audience!r}") from None
        except jwt.InvalidIssuerError:
            raise unauthorized("token issuer is not accepted") from None
        except jwt.InvalidSignatureError:
            raise unauthorized("token signature is invalid") from None
        except jwt.MissingRequiredClaimError as exc:
            raise unauthorized(f"token lacks the {exc.claim!r} claim") from None
        except jwt.ImmatureSignatureError:
            raise unauthorized("token is not valid yet") from None
        except jwt.InvalidTokenError as exc:
            raise unauthorized(f"invalid token: {exc}") from None
        subject = claims.get("sub")
        if not isinstance(subject, str) or not subject:
            raise unauthorized("token 'sub' must be a non-empty string")
        return Principal(subject=subject, scopes=frozenset(_scopes(claims)), claims=claims)


def _scopes(claims: dict[str, Any]) -> Iterable[str]:
    scope = claims.get("scope")
    if isinstance(scope, str):
        yield from scope.split()
    scp = claims.get("scp")
    if isinstance(scp, str):
        yield from scp.split()
    elif isinstance(scp, list):
        yield from (s for s in scp if isinstance(s, str))


DEV_MODE_WARNING = (
    "\n" + "!" * 78 + "\n"
    "!! AUTH_MODE=dev: DEVELOPMENT AUTHENTICATION. Tokens are checked against a local dev key\n"
    "!! ({path}) that anyone on this machine can use to mint tokens\n"
    "!! (python -m app token --subject NAME). Never expose this service like this.\n"
    "!! For production set AUTH_MODE=jwt and AUTH_PUBLIC_KEY_FILE or AUTH_JWKS_FILE.\n" + "!" * 78
)


NO_AUTH_WARNING = (
    "\n" + "!" * 78 + "\n"
    "!! AUTH_MODE=none: AUTHENTICATION IS OFF. Every request acts as 'anonymous' with every scope.\n"
    "!! For tests and local experiments only. Production: AUTH_MODE=jwt with a key.\n" + "!" * 78
)
ANONYMOUS = "anonymous"


def build_verifier(settings: AuthSettings) -> TokenVerifier | None:
    """The verifier for ``settings`` (None when authentication is off, ``AUTH_MODE=none``).

    Raises ValueError when production mode has no key configured. Dev and none modes log a loud
    warning (level WARNING) every time the verifier is built, i.e. at start-up.
    """
    if settings.mode == "none":
        log.warning(NO_AUTH_WARNING)
        return None
    if settings.mode == "dev":
        pair = ensure_dev_keypair(settings.dev_key_dir)
        log.warning(DEV_MODE_WARNING.format(path=pair.private_path))
        keys = KeyStore({pair.kid: serialization.load_pem_public_key(pair.public_pem)})
    elif settings.jwks_file is not None:
        keys = KeyStore.from_jwks_file(settings.jwks_file)
    elif settings.public_key_file is not None:
        keys = KeyStore.from_pem_file(settings.public_key_file)
    else:
        raise ValueError(
            "AUTH_MODE=jwt needs AUTH_PUBLIC_KEY_FILE or AUTH_JWKS_FILE "
            "(or AUTH_MODE=dev for local development with a generated key)"
        )
    return TokenVerifier(keys, settings.audience, settings.issuer, settings.leeway_s, mode=settings.mode)


# -------------------------------------------------------------------- FastAPI wiring

bearer_scheme = HTTPBearer(
    auto_error=False,
    scheme_name="BearerAuth",
    description=(
        "OAuth2 bearer JWT (RS256). Scopes: utm.strategic_coordination (USS-to-USS, ASTM F3548-21), "
        "uam.operations.write, uam.operations.read, uam.airspace.write, interuss.flight_planning.plan, "
        "interuss.flight_planning.direct_automated_test (InterUSS flight_planning v1)."
    ),
)

AUTH_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {
        "description": "Missing, malformed, expired, tampered or wrong-audience bearer token",
        "content": {PROBLEM: {"schema": PROBLEM_SCHEMA}},
    },
    403: {
        "description": "The token lacks the required scope, or the caller does not own the resource",
        "content": {PROBLEM: {"schema": PROBLEM_SCHEMA}},
    },
}


def install_auth(app: FastAPI, source: TokenVerifier | AuthSettings | None) -> None:
    """Render :class:`AuthError` as problem+json and attach the token verifier.

    ``source`` is a verifier, None (authentication off), or :class:`AuthSettings`, from which the
    verifier is built by :func:`start_auth` (call it in the app's lifespan, so that a misconfigured
    production server refuses to start and dev mode warns at start-up) or else at the first request.
    Building the OpenAPI document needs neither.
    """
    app.state.auth_installed = True
    if isinstance(source, AuthSettings):
        app.state.auth_settings = source
        app.state.token_verifier = _PENDING
    else:
        app.state.token_verifier = source
    app.add_exception_handler(AuthError, auth_error_handler)


_PENDING = object()


def start_auth(app: FastAPI) -> None:
    """Build the verifier from the installed :class:`AuthSettings` now (idempotent)."""
    if getattr(app.state, "token_verifier", None) is _PENDING:
        app.state.token_verifier = build_verifier(app.state.auth_settings)


async def auth_error_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, AuthError)
    return JSONResponse(exc.problem(), status_code=exc.status, headers=exc.headers(), media_type=PROBLEM)


def _verifier(request: Request) -> TokenVerifier | None:
    if not getattr(request.app.state, "auth_installed", False):
        raise RuntimeError("authentication is not installed on this app (call install_auth)")
    start_auth(request.app)
    return request.app.state.token_verifier


async def authenticate(
    request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer_scheme)
) -> Principal:
    """Dependency: the verified principal of the request's bearer token (401 without one)."""
    verifier = _verifier(request)
    if verifier is None:  # AUTH_MODE=none
        principal = Principal(ANONYMOUS, frozenset(ALL_SCOPES))
        request.state.principal = principal
        return principal
    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials:
        raise AuthError(401, "a bearer token is required (Authorization: Bearer <JWT>)")
    principal = verifier.verify(credentials.credentials)
    request.state.principal = principal
    return principal


#: A route parameter ``principal: Caller`` is the request's verified principal.
Caller = Annotated[Principal, Depends(authenticate)]


def require_scopes(*scopes: str, any_of: bool = False) -> Callable[..., Awaitable[Principal]]:
    """Dependency factory: a principal holding every one of ``scopes`` (or at least one with ``any_of``).

    Use as ``principal: Principal = Depends(require_scopes(SCOPE_OPERATIONS_WRITE))``.
    """
    needed = tuple(scopes)

    async def dependency(principal: Caller) -> Principal:
        held = principal.scopes
        ok = any(s in held for s in needed) if any_of else all(s in held for s in needed)
        if needed and not ok:
            joiner = " or " if any_of else " and "
            raise forbidden(f"this endpoint requires scope {joiner.join(needed)}", error="insufficient_scope")
        return principal

    dependency.__name__ = "require_" + "_".join(s.replace(".", "_") for s in needed)
    return dependency


def require_method_scopes(read: Iterable[str], write: Iterable[str]) -> Callable[..., Awaitable[Principal]]:
    """Router-wide dependency: GET/HEAD/OPTIONS need any of ``read``, other methods any of ``write``."""
    read_s, write_s = tuple(read), tuple(write)

    async def dependency(request: Request, principal: Caller) -> Principal:
        needed = read_s if request.method in ("GET", "HEAD", "OPTIONS") else write_s
        if not any(s in principal.scopes for s in needed):
            raise forbidden(f"this request requires scope {' or '.join(needed)}", error="insufficient_scope")
        return principal

    return dependency


def ensure_owner(principal: Principal, owner: str) -> None:
    """403 unless ``principal`` is ``owner`` (only the owner may modify or cancel its operation)."""
    if principal.subject != owner:
        raise forbidden("only the owner of this operation may change it")


#: Router-wide access rules (app.api.app): reading needs any operator, airspace or USS scope; changing
#: operations needs uam.operations.write, changing the airspace or constraints uam.airspace.write.
OPERATOR_ACCESS = require_method_scopes(
    read=(SCOPE_OPERATIONS_READ, SCOPE_OPERATIONS_WRITE), write=(SCOPE_OPERATIONS_WRITE,)
)
AIRSPACE_ACCESS = require_method_scopes(
    read=(SCOPE_OPERATIONS_READ, SCOPE_OPERATIONS_WRITE, SCOPE_AIRSPACE_WRITE, SCOPE_STRATEGIC_COORDINATION),
    write=(SCOPE_AIRSPACE_WRITE,),
)
