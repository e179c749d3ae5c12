"""``python -m app token``: mint a development bearer token with the local dev key.

The token is signed by the dev key pair of :mod:`app.api.auth` (generated once into ``AUTH_DEV_KEY_DIR``)
and is accepted only by a service running with ``AUTH_MODE=dev``. The token is printed on the last line
of standard output, so ``TOKEN=$(python -m app token --subject alice | tail -n 1)`` works.
"""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime

from pydantic import ValidationError

from app.api.auth import ALL_SCOPES, OPERATOR_SCOPES, AuthSettings, mint_dev_token


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "token",
        help="mint a development bearer token (local dev key; for AUTH_MODE=dev)",
        description="Mint a development JWT signed by the local dev key and print it on the last line.",
    )
    p.add_argument("--subject", required=True, help="the token's subject (operator or USS name)")
    p.add_argument(
        "--scope",
        action="append",
        dest="scopes",
        metavar="S",
        help=f"a scope to grant (repeatable); default: {' '.join(OPERATOR_SCOPES)}; "
        f"known: {', '.join(ALL_SCOPES)}",
    )
    p.add_argument(
        "--ttl", type=float, default=None, help="lifetime in seconds (default AUTH_DEV_TOKEN_TTL_S)"
    )
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from app.cli import CliError

    subject = args.subject.strip()
    if not subject:
        raise CliError("--subject must not be empty")
    if args.ttl is not None and not (0 < args.ttl <= 366 * 86400):
        raise CliError("--ttl must be between 0 and one year (seconds)")
    scopes = [s for s in (args.scopes or []) if s.strip()] or None
    if scopes is not None and any(" " in s for s in scopes):
        raise CliError("a --scope must not contain spaces (repeat --scope for several)")
    try:
        settings = AuthSettings()
    except ValidationError as exc:
        raise CliError(f"bad AUTH_* setting: {exc.errors()[0]['loc'][0]}: {exc.errors()[0]['msg']}") from None
    try:
        token = mint_dev_token(settings, subject, scopes, ttl_s=args.ttl)
    except OSError as exc:
        raise CliError(f"cannot use the dev key in {settings.dev_key_dir}: {exc}") from None
    ttl = settings.dev_token_ttl_s if args.ttl is None else args.ttl
    expires = datetime.fromtimestamp(datetime.now(UTC).timestamp() + ttl, UTC).isoformat(timespec="seconds")
    granted = " ".join(scopes or OPERATOR_SCOPES)
    print(
        f"# dev token for {subject!r}, scopes: {granted}; expires {expires}; valid only with AUTH_MODE=dev",
        file=sys.stderr,
    )
    print(token)
    return 0
