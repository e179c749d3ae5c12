"""Bearer-token authentication: real RS256 tokens through a real FastAPI app (ASGI in-process)."""

from __future__ import annotations

import argparse
import base64
import json
import logging
import multiprocessing
import stat
import time

import jwt
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import rsa
from fastapi import Depends, FastAPI
from fastapi.testclient import TestClient

from app.api.auth import (
    AUTH_RESPONSES,
    OPERATOR_SCOPES,
    SCOPE_OPERATIONS_READ,
    SCOPE_OPERATIONS_WRITE,
    SCOPE_STRATEGIC_COORDINATION,
    AuthError,
    AuthSettings,
    KeyStore,
    Principal,
    TokenVerifier,
    build_verifier,
    ensure_dev_keypair,
    ensure_owner,
    install_auth,
    mint_dev_token,
    mint_token,
    require_scopes,
)
from app.cli import token as token_cli

AUD = "uss.example.test"


def rsa_pair() -> tuple[bytes, bytes]:
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    priv = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    pub = key.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    )
    return priv, pub


@pytest.fixture(scope="module")
def keys() -> dict[str, tuple[bytes, bytes]]:
    return {"main": rsa_pair(), "other": rsa_pair()}


def make_app(verifier: TokenVerifier) -> FastAPI:
    app = FastAPI()
    install_auth(app, verifier)
    owners = {"op1": "alice"}

    @app.get("/uss", responses=AUTH_RESPONSES)
    async def uss(p: Principal = Depends(require_scopes(SCOPE_STRATEGIC_COORDINATION))) -> dict:
        return {"subject": p.subject}

    @app.post("/operations", responses=AUTH_RESPONSES)
    async def submit(p: Principal = Depends(require_scopes(SCOPE_OPERATIONS_WRITE))) -> dict:
        return {"subject": p.subject, "scopes": sorted(p.scopes)}

    @app.get("/volumes")
    async def volumes(
        p: Principal = Depends(
            require_scopes(SCOPE_OPERATIONS_READ, SCOPE_STRATEGIC_COORDINATION, any_of=True)
        ),
    ) -> dict:
        return {"subject": p.subject}

    @app.delete("/operations/{op}")
    async def cancel(op: str, p: Principal = Depends(require_scopes(SCOPE_OPERATIONS_WRITE))) -> dict:
        ensure_owner(p, owners[op])
        return {"cancelled": op}

    return app


@pytest.fixture(scope="module")
def client(keys) -> TestClient:
    verifier = TokenVerifier(KeyStore.from_pem(keys["main"][1]), audience=AUD)
    return TestClient(make_app(verifier))


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def tok(keys, subject="alice", scopes=OPERATOR_SCOPES, key="main", **kw) -> str:
    return mint_token(keys[key][0], subject, scopes, audience=kw.pop("audience", AUD), **kw)


def assert_problem(r, status: int, needle: str) -> None:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["status"] == status and needle in body["detail"], body


def test_valid_token_gives_the_principal(client, keys):
    r = client.post("/operations", headers=bearer(tok(keys)))
    assert r.status_code == 200
    assert r.json() == {"subject": "alice", "scopes": sorted(OPERATOR_SCOPES)}


def test_no_token_is_401_with_www_authenticate(client):
    r = client.post("/operations")
    assert_problem(r, 401, "bearer token is required")
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert_problem(client.post("/operations", headers={"Authorization": "Basic YTpi"}), 401, "bearer")


def test_wrong_scope_is_403(client, keys):
    r = client.get("/uss", headers=bearer(tok(keys)))
    assert_problem(r, 403, "utm.strategic_coordination")
    assert 'error="insufficient_scope"' in r.headers["www-authenticate"]
    uss = tok(keys, "uss2", [SCOPE_STRATEGIC_COORDINATION])
    assert client.get("/uss", headers=bearer(uss)).json() == {"subject": "uss2"}
    assert_problem(client.post("/operations", headers=bearer(uss)), 403, "uam.operations.write")


def test_any_of_scopes(client, keys):
    assert (
        client.get("/volumes", headers=bearer(tok(keys, scopes=[SCOPE_OPERATIONS_READ]))).status_code == 200
    )
    assert (
        client.get("/volumes", headers=bearer(tok(keys, scopes=[SCOPE_STRATEGIC_COORDINATION]))).status_code
        == 200
    )
    assert_problem(client.get("/volumes", headers=bearer(tok(keys, scopes=["other"]))), 403, " or ")


def test_expired_token_is_refused(client, keys):
    old = tok(keys, ttl_s=60, now=time.time() - 3600)
    r = client.post("/operations", headers=bearer(old))
    assert_problem(r, 401, "expired")
    assert 'error="invalid_token"' in r.headers["www-authenticate"]


def test_not_yet_valid_token_is_refused(client, keys):
    assert_problem(
        client.post("/operations", headers=bearer(tok(keys, now=time.time() + 3600))), 401, "not valid yet"
    )


def test_tampered_token_is_refused(client, keys):
    header, payload, sig = tok(keys, "mallory", [SCOPE_OPERATIONS_READ]).split(".")
    claims = json.loads(base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4)))
    claims["scope"] = " ".join([SCOPE_OPERATIONS_WRITE, SCOPE_STRATEGIC_COORDINATION])
    forged = base64.urlsafe_b64encode(json.dumps(claims).encode()).rstrip(b"=").decode()
    assert_problem(client.get("/uss", headers=bearer(f"{header}.{forged}.{sig}")), 401, "signature")


def test_token_signed_by_another_key_is_refused(client, keys):
    assert_problem(client.post("/operations", headers=bearer(tok(keys, key="other"))), 401, "signature")


def test_wrong_audience_is_refused(client, keys):
    assert_problem(
        client.post("/operations", headers=bearer(tok(keys, audience="someone.else"))), 401, "audience"
    )


def test_algorithm_confusion_and_none_are_refused(client, keys):
    claims = {"sub": "eve", "aud": AUD, "exp": int(time.time()) + 600, "scope": SCOPE_OPERATIONS_WRITE}
    hs = jwt.encode(claims, "a-shared-secret-of-sufficient-length-32b", algorithm="HS256")
    assert_problem(client.post("/operations", headers=bearer(hs)), 401, "RS256")
    none = jwt.encode(claims, None, algorithm="none")
    assert_problem(client.post("/operations", headers=bearer(none)), 401, "RS256")
    assert_problem(client.post("/operations", headers=bearer("not-a-jwt")), 401, "malformed")


def test_missing_subject_is_refused(client, keys):
    claims = {"aud": AUD, "exp": int(time.time()) + 600, "scope": SCOPE_OPERATIONS_WRITE}
    t = jwt.encode(claims, keys["main"][0], algorithm="RS256")
    assert_problem(client.post("/operations", headers=bearer(t)), 401, "'sub'")


def test_another_operator_cannot_cancel_my_operation(client, keys):
    assert_problem(client.delete("/operations/op1", headers=bearer(tok(keys, "bob"))), 403, "owner")
    assert client.delete("/operations/op1", headers=bearer(tok(keys, "alice"))).json() == {"cancelled": "op1"}


def test_scp_list_claim_and_issuer(keys):
    verifier = TokenVerifier(KeyStore.from_pem(keys["main"][1]), audience=AUD, issuer="https://auth.test")
    t = mint_token(
        keys["main"][0], "u", [], audience=AUD, issuer="https://auth.test", extra={"scp": ["a", "b"]}
    )
    assert verifier.verify(t).scopes == {"a", "b"}
    with pytest.raises(AuthError, match="issuer"):
        verifier.verify(mint_token(keys["main"][0], "u", [], audience=AUD, issuer="https://evil.test"))
    with pytest.raises(AuthError, match="'iss'"):
        verifier.verify(mint_token(keys["main"][0], "u", [], audience=AUD))


def test_jwks_file_picks_the_key_by_kid(tmp_path, keys):
    jwks = {"keys": []}
    for kid in ("main", "other"):
        jwk = json.loads(jwt.algorithms.RSAAlgorithm.to_jwk(serialization.load_pem_public_key(keys[kid][1])))
        jwk.update(kid=kid, use="sig", alg="RS256")
        jwks["keys"].append(jwk)
    path = tmp_path / "jwks.json"
    path.write_text(json.dumps(jwks))
    verifier = build_verifier(AuthSettings(mode="jwt", jwks_file=path, audience=AUD))
    for kid in ("main", "other"):
        assert verifier.verify(tok(keys, kid, key=kid, kid=kid)).subject == kid
    with pytest.raises(AuthError, match="signature"):
        verifier.verify(tok(keys, key="other", kid="main"))
    with pytest.raises(AuthError, match="unknown signing key"):
        verifier.verify(tok(keys, kid="nope"))
    with pytest.raises(AuthError, match="no 'kid'"):
        verifier.verify(tok(keys))


def test_production_mode_without_a_key_refuses_to_start(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="AUTH_PUBLIC_KEY_FILE"):
        build_verifier(AuthSettings(mode="jwt"))
    bad = tmp_path / "bad.pem"
    bad.write_text("garbage")
    with pytest.raises(ValueError, match="cannot load"):
        build_verifier(AuthSettings(mode="jwt", public_key_file=bad))
    monkeypatch.delenv("AUTH_MODE", raising=False)
    assert AuthSettings().mode == "jwt"  # production is the default


def test_pem_file_mode(tmp_path, keys):
    path = tmp_path / "pub.pem"
    path.write_bytes(keys["main"][1])
    verifier = build_verifier(AuthSettings(mode="jwt", public_key_file=path, audience=AUD))
    assert verifier.verify(tok(keys, "carol")).subject == "carol"


def test_dev_mode_warns_loudly_and_accepts_minted_dev_tokens(tmp_path, caplog, keys):
    settings = AuthSettings(mode="dev", dev_key_dir=tmp_path / "keys", audience=AUD)
    with caplog.at_level(logging.WARNING, logger="app.api.auth"):
        verifier = build_verifier(settings)
    assert "AUTH_MODE=dev" in caplog.text and "DEVELOPMENT" in caplog.text
    client = TestClient(make_app(verifier))
    t = mint_dev_token(settings, "dave")
    assert client.post("/operations", headers=bearer(t)).json()["subject"] == "dave"
    assert_problem(client.post("/operations", headers=bearer(tok(keys))), 401, "signature")
    assert stat.S_IMODE((tmp_path / "keys" / "dev-private.pem").stat().st_mode) == 0o600


def _make_pair(directory: str, queue) -> None:
    queue.put(ensure_dev_keypair(directory).public_pem)


def test_dev_key_pair_is_generated_once_even_by_concurrent_processes(tmp_path):
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_make_pair, args=(str(tmp_path), queue)) for _ in range(3)]
    for p in procs:
        p.start()
    got = {queue.get(timeout=60) for _ in procs}
    for p in procs:
        p.join(timeout=60)
    assert len(got) == 1
    assert ensure_dev_keypair(tmp_path).public_pem in got


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    token_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.handler(args)


def test_token_command_prints_a_verifiable_token_on_its_last_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("AUTH_DEV_KEY_DIR", str(tmp_path))
    assert run_cli(["token", "--subject", "erin"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    verifier = build_verifier(AuthSettings(mode="dev"))
    p = verifier.verify(out[-1])
    assert p.subject == "erin" and p.scopes == set(OPERATOR_SCOPES)
    assert run_cli(["token", "--subject", "uss-b", "--scope", SCOPE_STRATEGIC_COORDINATION]) == 0
    p = verifier.verify(capsys.readouterr().out.strip().splitlines()[-1])
    assert p.scopes == {SCOPE_STRATEGIC_COORDINATION}


def test_token_command_bad_input_is_a_cli_error(tmp_path, monkeypatch):
    from app.cli import CliError

    monkeypatch.setenv("AUTH_DEV_KEY_DIR", str(tmp_path))
    with pytest.raises(CliError, match="subject"):
        run_cli(["token", "--subject", "  "])
    with pytest.raises(CliError, match="ttl"):
        run_cli(["token", "--subject", "x", "--ttl", "-5"])
    with pytest.raises(CliError, match="spaces"):
        run_cli(["token", "--subject", "x", "--scope", "a b"])


def test_none_mode_is_explicit_loud_and_gives_an_anonymous_principal(caplog):
    with caplog.at_level(logging.WARNING, logger="app.api.auth"):
        verifier = build_verifier(AuthSettings(mode="none"))
    assert verifier is None and "AUTHENTICATION IS OFF" in caplog.text
    client = TestClient(make_app(verifier))
    assert client.get("/uss").json() == {"subject": "anonymous"}


def test_method_scopes_read_vs_write(keys):
    from app.api.auth import require_method_scopes

    app = FastAPI()
    install_auth(app, TokenVerifier(KeyStore.from_pem(keys["main"][1]), audience=AUD))
    access = require_method_scopes(read=[SCOPE_OPERATIONS_READ], write=[SCOPE_OPERATIONS_WRITE])

    @app.get("/thing", dependencies=[Depends(access)])
    async def read() -> dict:
        return {"ok": True}

    @app.post("/thing", dependencies=[Depends(access)])
    async def write() -> dict:
        return {"ok": True}

    client = TestClient(app)
    reader = bearer(tok(keys, scopes=[SCOPE_OPERATIONS_READ]))
    assert client.get("/thing", headers=reader).status_code == 200
    assert_problem(client.post("/thing", headers=reader), 403, SCOPE_OPERATIONS_WRITE)
    assert (
        client.post("/thing", headers=bearer(tok(keys, scopes=[SCOPE_OPERATIONS_WRITE]))).status_code == 200
    )
    assert_problem(client.get("/thing"), 401, "bearer")


def test_settings_from_a_verifier_are_built_lazily(tmp_path, keys):
    app = make_app(None)  # install_auth with AuthSettings: the verifier is built at start-up
    install_auth(app, AuthSettings(mode="dev", dev_key_dir=tmp_path))
    assert not (tmp_path / "dev-private.pem").exists()
    with TestClient(app) as client:
        r = client.get("/uss", headers=bearer(tok(keys, scopes=[SCOPE_STRATEGIC_COORDINATION])))
        assert_problem(r, 401, "signature")
    assert (tmp_path / "dev-private.pem").exists()
