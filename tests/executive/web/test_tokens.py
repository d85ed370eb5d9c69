"""Session tokens: HMAC-SHA256 of role, expiry and student id with the lab's secret."""

from __future__ import annotations

import base64
import hashlib
import hmac

import pytest

from labdrone.executive.web.tokens import Principal, TokenError, mint_token, resolve_secret, verify_token
from labdrone.lab.web import WebConfig

SECRET = b"a-lab-server-secret-of-some-length"
NOW = 1_700_000_000.0


def test_token_round_trip_and_signature_is_the_documented_hmac():
    """A minted token verifies to its principal; its signature is HMAC-SHA256 of the documented message."""
    token = mint_token(SECRET, "alice@iut", expires_unix=NOW + 60)
    assert verify_token(token, SECRET, now=NOW) == Principal("alice@iut", "student", int(NOW + 60))
    version, role, id_b64, exp, sig = token.split(".")
    message = f"v1\nstudent\n{int(NOW + 60)}\nalice@iut".encode()
    oracle = base64.urlsafe_b64encode(hmac.new(SECRET, message, hashlib.sha256).digest()).rstrip(b"=").decode()
    assert (version, role, exp, sig) == ("v1", "student", str(int(NOW + 60)), oracle)
    assert verify_token(mint_token(SECRET, "t", expires_unix=NOW + 1, role="teacher"), SECRET, now=NOW).teacher


@pytest.mark.parametrize("forge, why", [
    (lambda t: t.replace(".student.", ".teacher."), "signature"),           # promote oneself
    (lambda t: ".".join(t.split(".")[:2] + [base64.urlsafe_b64encode(b"bob").rstrip(b"=").decode()]
                        + t.split(".")[3:]), "signature"),                    # become another student
    (lambda t: ".".join(t.split(".")[:3] + [str(int(NOW + 10**6))] + t.split(".")[4:]), "signature"),  # extend
    (lambda t: t[:-2] + ("AA" if not t.endswith("AA") else "BB"), "signature"),
    (lambda t: "v2" + t[2:], "malformed"),
    (lambda t: t.replace(".", ":"), "malformed"),
    (lambda t: "", "no session token"),
])
def test_forged_or_malformed_tokens_are_refused_with_the_reason(forge, why):
    """Altering any part of a token (role, id, expiry, signature, format) makes it invalid, saying why."""
    token = mint_token(SECRET, "alice", expires_unix=NOW + 60)
    with pytest.raises(TokenError, match=why):
        verify_token(forge(token), SECRET, now=NOW)


def test_another_secret_and_expiry_are_refused():
    """A token of another lab's secret is refused; an expired one says when it expired and what to do."""
    token = mint_token(SECRET, "alice", expires_unix=NOW + 60)
    with pytest.raises(TokenError, match="signature"):
        verify_token(token, b"another-secret-entirely", now=NOW)
    with pytest.raises(TokenError, match=r"expired at .* UTC \(1 s ago\); ask the lab server for a new one"):
        verify_token(token, SECRET, now=NOW + 61)
    with pytest.raises(TokenError, match="expired"):
        verify_token(token, SECRET, now=NOW + 60)  # the expiry instant itself is no longer valid


def test_secret_comes_from_the_lab_file_or_its_environment_variable():
    """[web] secret wins; else $secret_env; neither: None with the reason."""
    assert resolve_secret(WebConfig(secret="x" * 16), {"LABDRONE_WEB_SECRET": "env"}) == (b"x" * 16, "[web] secret")
    assert resolve_secret(WebConfig(secret_env="LAB_KEY"), {"LAB_KEY": "k"}) == (b"k", "$LAB_KEY")
    secret, why = resolve_secret(WebConfig(), {})
    assert secret is None and "LABDRONE_WEB_SECRET" in why


def test_mint_refuses_bad_input():
    """An empty secret, an unknown role or an unprintable id cannot be minted."""
    for kwargs in ({"role": "admin"},):
        with pytest.raises(TokenError, match="role"):
            mint_token(SECRET, "alice", expires_unix=NOW, **kwargs)
    with pytest.raises(TokenError, match="secret"):
        mint_token(b"", "alice", expires_unix=NOW)
    with pytest.raises(TokenError, match="student id"):
        mint_token(SECRET, "al\nice", expires_unix=NOW)


def test_the_command_line_helper_mints_with_the_labs_secret(monkeypatch, capsys):
    """``labdrone web-token`` (tokens.main) prints a token the executive accepts; no secret: exit 2."""
    import time

    from labdrone.executive.web.tokens import main

    monkeypatch.setenv("LABDRONE_WEB_SECRET", "the-lab-servers-secret")
    assert main(["alice", "--teacher", "--ttl-s", "120"]) == 0
    token = capsys.readouterr().out.strip()
    p = verify_token(token, b"the-lab-servers-secret", now=time.time())
    assert (p.student_id, p.role) == ("alice", "teacher") and 100 < p.expires_unix - time.time() <= 120
    monkeypatch.delenv("LABDRONE_WEB_SECRET")
    assert main(["alice"]) == 2
    assert "set $LABDRONE_WEB_SECRET" in capsys.readouterr().err
