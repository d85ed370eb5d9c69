"""Session tokens of the web page: HMAC-SHA256 of the student id, role and expiry.

The lab server (LaboREM's "Virtual Manager", thesis §1.4.4: storage, scheduling, security) knows
who the student is; the executive does not. It hands the student a token, minted with a secret
both share (``[web] secret`` or the environment variable ``[web] secret_env``), and the page
shows it to the executive, which checks it and nothing else::

    v1.<role>.<base64url(student id)>.<expiry, UNIX s>.<base64url(HMAC-SHA256(secret, message))>
    message = "v1\\n<role>\\n<expiry>\\n<student id>"   (the id last: no separator can be forged)

Roles: ``student`` (may queue for control, commands when in control) and ``teacher`` (watches;
the emergency land is always allowed to it). Mint one with `mint_token`, or from a shell::

    labdrone web-token alice --ttl-s 3600            # when the CLI lists it (COMMANDS "web-token")
    python -m labdrone.executive.web.tokens alice --teacher --lab trees/lab.toml

and open the page as ``http://HOST:PORT/#token=<token>`` (a URL fragment never reaches a server
log). Expiry is compared with UNIX time passed in (``now``), never read here.
"""

from __future__ import annotations

import argparse
import base64
import binascii
import hashlib
import hmac
import math
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ROLES", "Principal", "TokenError", "mint_token", "verify_token", "resolve_secret",
           "add_arguments", "run"]

ROLES = ("student", "teacher")
_VERSION = "v1"
_MAX_ID_CHARS = 64
_MAX_TOKEN_CHARS = 512


class TokenError(ValueError):
    """A token that does not grant access; the message says why and what to do."""


@dataclass(frozen=True)
class Principal:
    """Who a valid token names: the student id, the role, the expiry (UNIX s)."""

    student_id: str
    role: str
    expires_unix: int

    @property
    def teacher(self) -> bool:
        return self.role == "teacher"


def _b64(raw: bytes) -> str:
    return base64.urlsafe_b64encode(raw).rstrip(b"=").decode("ascii")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def _message(role: str, student_id: str, expires_unix: int) -> bytes:
    return f"{_VERSION}\n{role}\n{expires_unix}\n{student_id}".encode("utf-8")


def _check_id(student_id: object) -> str:
    if not isinstance(student_id, str) or not student_id.strip() or len(student_id) > _MAX_ID_CHARS \
            or not student_id.isprintable():
        raise TokenError(f"student id: expected 1..{_MAX_ID_CHARS} printable characters; got {student_id!r}")
    return student_id


def mint_token(secret: bytes, student_id: str, *, expires_unix: float, role: str = "student") -> str:
    """A token for ``student_id`` with ``role``, valid until ``expires_unix`` (UNIX s).

    Raises `TokenError` for an empty secret, a bad id or role, or a non-finite expiry.
    """
    if not secret:
        raise TokenError("mint_token: the secret is empty")
    _check_id(student_id)
    if role not in ROLES:
        raise TokenError(f"mint_token: role must be one of {', '.join(ROLES)}; got {role!r}")
    if not math.isfinite(expires_unix):
        raise TokenError(f"mint_token: expires_unix must be a finite UNIX time; got {expires_unix!r}")
    exp = int(expires_unix)
    sig = hmac.new(secret, _message(role, student_id, exp), hashlib.sha256).digest()
    return ".".join((_VERSION, role, _b64(student_id.encode("utf-8")), str(exp), _b64(sig)))


def verify_token(token: object, secret: bytes, *, now: float) -> Principal:
    """The `Principal` of a valid, unexpired ``token``; `TokenError` saying why otherwise.

    ``now`` is the UNIX time (s) the expiry is compared with.
    """
    if not isinstance(token, str) or not token:
        raise TokenError("no session token: the lab server gives one with the page's address (#token=...)")
    if len(token) > _MAX_TOKEN_CHARS:
        raise TokenError(f"malformed session token: longer than {_MAX_TOKEN_CHARS} characters")
    parts = token.split(".")
    if len(parts) != 5 or parts[0] != _VERSION:
        raise TokenError("malformed session token: expected v1.ROLE.ID.EXPIRY.SIGNATURE")
    _, role, id_b64, exp_text, sig_b64 = parts
    if role not in ROLES:
        raise TokenError(f"malformed session token: role must be one of {', '.join(ROLES)}; got {role!r}")
    try:
        student_id = _unb64(id_b64).decode("utf-8")
        sig = _unb64(sig_b64)
        exp = int(exp_text)
    except (ValueError, binascii.Error, UnicodeDecodeError):
        raise TokenError("malformed session token: its id, expiry or signature does not decode") from None
    if not secret:
        raise TokenError("this executive has no token secret: no session token can be checked")
    want = hmac.new(secret, _message(role, student_id, exp), hashlib.sha256).digest()
    if not hmac.compare_digest(sig, want):
        raise TokenError("session token refused: its signature is not this lab's (forged, altered, "
                         "or minted with another secret)")
    if now >= exp:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(exp))
        raise TokenError(f"session token expired at {stamp} ({now - exp:.0f} s ago); "
                         "ask the lab server for a new one")
    return Principal(_check_id(student_id), role, exp)


def resolve_secret(web: Any, environ: Mapping[str, str] | None = None) -> tuple[bytes | None, str]:
    """The token secret of a lab's `WebConfig` and where it came from: ``[web] secret``, else the
    environment variable ``[web] secret_env``; (None, why) when neither is set."""
    env = os.environ if environ is None else environ
    if web.secret:
        return web.secret.encode("utf-8"), "[web] secret"
    value = env.get(web.secret_env, "")
    if value:
        return value.encode("utf-8"), f"${web.secret_env}"
    return None, f"neither [web] secret nor ${web.secret_env} is set"


# ------------------------------------------------------------------ command line
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone web-token`` (and ``python -m labdrone.executive.web.tokens``)."""
    parser.add_argument("student", help="student id the lab server knows the student by")
    parser.add_argument("--teacher", action="store_true", help="a teacher's token (may always emergency-land)")
    parser.add_argument("--ttl-s", type=float, default=3600.0, metavar="S", help="valid for S seconds (default 3600)")
    parser.add_argument("--lab", metavar="TOML", help="lab description whose [web] secret to use "
                                                      "(default: the shipped trees/lab.toml)")


def run(args: argparse.Namespace) -> int:
    """Print a token; exit 2 when no secret is configured or the input is bad."""
    from labdrone.lab import LabConfigError, default_lab_path, load_lab

    try:
        lab = load_lab(args.lab if args.lab else default_lab_path())
    except LabConfigError as exc:
        print(f"labdrone web-token: {exc}", file=sys.stderr)
        return 2
    secret, where = resolve_secret(lab.web)
    if secret is None:
        print(f"labdrone web-token: no secret: {where} (set ${lab.web.secret_env} to the lab server's secret)",
              file=sys.stderr)
        return 2
    if not (math.isfinite(args.ttl_s) and args.ttl_s > 0):
        print(f"labdrone web-token: --ttl-s must be a positive number of seconds; got {args.ttl_s}", file=sys.stderr)
        return 2
    try:
        token = mint_token(secret, args.student, expires_unix=time.time() + args.ttl_s,
                           role="teacher" if args.teacher else "student")
    except TokenError as exc:
        print(f"labdrone web-token: {exc}", file=sys.stderr)
        return 2
    print(token)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="labdrone web-token", description="mint a session token for the web page")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
