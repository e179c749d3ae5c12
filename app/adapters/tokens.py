"""Bearer-token material: the scopes, the local development RSA key pair and RS256 minting.

Used by the HTTP layer (which verifies tokens), the CLI (``python -m app token``) and the outbox worker
(which calls peer USSs with a dev token in ``AUTH_MODE=dev``). Times are POSIX seconds.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jwt
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import rsa

from app.settings import AuthSettings

SCOPE_STRATEGIC_COORDINATION = "utm.strategic_coordination"
SCOPE_OPERATIONS_WRITE = "uam.operations.write"
SCOPE_OPERATIONS_READ = "uam.operations.read"
SCOPE_AIRSPACE_WRITE = "uam.airspace.write"
# InterUSS flight_planning v1 (uas_standards ...flight_planning.v1.constants.Scope): the test driver's
# virtual user, and the test director (status, clear area, delete).
SCOPE_FLIGHT_PLANNING_PLAN = "interuss.flight_planning.plan"
SCOPE_FLIGHT_PLANNING_TEST = "interuss.flight_planning.direct_automated_test"
OPERATOR_SCOPES: tuple[str, ...] = (SCOPE_OPERATIONS_WRITE, SCOPE_OPERATIONS_READ)
ALL_SCOPES: tuple[str, ...] = (
    SCOPE_STRATEGIC_COORDINATION,
    SCOPE_OPERATIONS_WRITE,
    SCOPE_OPERATIONS_READ,
    SCOPE_AIRSPACE_WRITE,
    SCOPE_FLIGHT_PLANNING_PLAN,
    SCOPE_FLIGHT_PLANNING_TEST,
)
ALGORITHM = "RS256"
DEV_PRIVATE_KEY = "dev-private.pem"
DEV_PUBLIC_KEY = "dev-public.pem"


# -------------------------------------------------------------------- dev key pair and minting


@dataclass(frozen=True)
class DevKeyPair:
    private_pem: bytes
    public_pem: bytes
    kid: str
    private_path: Path
    public_path: Path


def ensure_dev_keypair(directory: Path) -> DevKeyPair:
    """The local development RSA key pair in ``directory``, generated once (safe across processes)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    priv_path = directory / DEV_PRIVATE_KEY
    if not priv_path.exists():
        key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
        pem = key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
        _create_once(priv_path, pem, 0o600)
    private_pem = priv_path.read_bytes()
    private_key = serialization.load_pem_private_key(private_pem, password=None)
    public_pem = private_key.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    )
    pub_path = directory / DEV_PUBLIC_KEY
    if not pub_path.exists() or pub_path.read_bytes() != public_pem:
        _create_once(pub_path, public_pem, 0o644, replace=True)
    kid = "dev-" + hashlib.sha256(public_pem).hexdigest()[:16]
    return DevKeyPair(private_pem, public_pem, kid, priv_path, pub_path)


def _create_once(path: Path, data: bytes, mode: int, replace: bool = False) -> None:
    """Write ``data`` to a temp file and link it into place; the first writer wins unless ``replace``."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        if replace:
            os.replace(tmp, path)
        else:
            with contextlib.suppress(FileExistsError):  # another process created it first
                os.link(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def mint_token(
    private_pem: bytes,
    subject: str,
    scopes: Iterable[str],
    audience: str,
    ttl_s: float = 3600.0,
    issuer: str | None = None,
    kid: str | None = None,
    now: float | None = None,
    extra: dict[str, Any] | None = None,
) -> str:
    """An RS256 token for ``subject`` with ``scopes`` (space-separated ``scope`` claim)."""
    issued = int(time.time() if now is None else now)
    claims: dict[str, Any] = {
        "sub": subject,
        "aud": audience,
        "scope": " ".join(scopes),
        "iat": issued,
        "nbf": issued,
        "exp": issued + int(ttl_s),
        "jti": uuid.uuid4().hex,
    }
    if issuer:
        claims["iss"] = issuer
    if extra:
        claims.update(extra)
    headers = {"kid": kid} if kid else None
    return jwt.encode(claims, private_pem, algorithm=ALGORITHM, headers=headers)


def mint_dev_token(
    settings: AuthSettings, subject: str, scopes: Iterable[str] | None = None, ttl_s: float | None = None
) -> str:
    """A token signed by the local dev key (operator scopes when ``scopes`` is None)."""
    pair = ensure_dev_keypair(settings.dev_key_dir)
    return mint_token(
        pair.private_pem,
        subject,
        OPERATOR_SCOPES if scopes is None else scopes,
        audience=settings.audience,
        ttl_s=settings.dev_token_ttl_s if ttl_s is None else ttl_s,
        issuer=settings.issuer,
        kid=pair.kid,
    )
