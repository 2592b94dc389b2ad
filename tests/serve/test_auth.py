"""The bearer token: required off loopback (the server refuses to start), never logged."""

from __future__ import annotations

import logging

import pytest

from himemvln.cli.main import main
from himemvln.errors import ConfigError
from himemvln.serve.auth import bearer_matches, is_loopback, resolve_token

TOKEN = "0123456789abcdef-not-a-real-secret"


@pytest.mark.parametrize("host", ["127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost"])
def test_loopback_hosts(host: str) -> None:
    assert is_loopback(host)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "robot-workstation.lan"])
def test_other_hosts(host: str) -> None:
    assert not is_loopback(host)


def test_no_token_refused_off_loopback() -> None:
    with pytest.raises(ConfigError, match="refusing to listen on 0.0.0.0.*HIMEMVLN_SERVE_TOKEN"):
        resolve_token("0.0.0.0", "HIMEMVLN_SERVE_TOKEN", environ={})
    assert resolve_token("127.0.0.1", "HIMEMVLN_SERVE_TOKEN", environ={}) is None
    assert resolve_token("0.0.0.0", "T", environ={"T": TOKEN}) == TOKEN
    with pytest.raises(ConfigError, match="at least 16"):
        resolve_token("0.0.0.0", "T", environ={"T": "short"})


def test_bearer_header() -> None:
    assert bearer_matches(f"Bearer {TOKEN}", TOKEN)
    assert bearer_matches(f"bearer {TOKEN}", TOKEN)
    assert not bearer_matches(None, TOKEN)
    assert not bearer_matches(f"Basic {TOKEN}", TOKEN)
    assert not bearer_matches("Bearer " + TOKEN[:-1], TOKEN)


def test_serve_command_refuses_to_start_without_a_token(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: object
) -> None:
    pytest.importorskip("fastapi")
    monkeypatch.delenv("HIMEMVLN_SERVE_TOKEN", raising=False)
    code = main(["serve", "--host", "0.0.0.0", "--port", "1", "--log-dir", str(tmp_path)])
    assert code == 2
    assert "HIMEMVLN_SERVE_TOKEN" in capsys.readouterr().err


def test_the_token_never_reaches_the_logs(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setenv("HIMEMVLN_SERVE_TOKEN", TOKEN)
    with caplog.at_level(logging.DEBUG, logger="himemvln"):
        assert resolve_token("0.0.0.0", "HIMEMVLN_SERVE_TOKEN") == TOKEN
    assert "HIMEMVLN_SERVE_TOKEN" in caplog.text and TOKEN not in caplog.text
