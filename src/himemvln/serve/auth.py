"""The bearer token: required whenever the server listens beyond loopback.

The token comes from an environment variable (``HIMEMVLN_SERVE_TOKEN`` by default), never from
a flag or a file, so it does not end up in shell history, a process listing or a config file
that gets committed. It is compared in constant time and never written to a log: messages name
the variable, not its value.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import os
from collections.abc import Mapping

from himemvln.errors import ConfigError

log = logging.getLogger(__name__)

MIN_TOKEN_LENGTH = 16
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain", "ip6-localhost"})


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and localhost; ``0.0.0.0`` and ``::`` listen everywhere."""
    name = host.strip().strip("[]").lower()
    if name in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything, so treat it as remote


def resolve_token(
    host: str, token_env: str, environ: Mapping[str, str] | None = None
) -> str | None:
    """The token the server enforces, or None (loopback with no token set).

    Raises :class:`ConfigError` (the server refuses to start) when the host is not loopback and
    no token is set, or when a token is set but shorter than 16 characters.
    """
    env = os.environ if environ is None else environ
    token = env.get(token_env, "").strip() or None
    if token is None:
        if not is_loopback(host):
            raise ConfigError(
                f"refusing to listen on {host}: beyond loopback every request needs a bearer "
                f"token. Set the environment variable {token_env} to a secret of at least "
                f"{MIN_TOKEN_LENGTH} characters (e.g. `export {token_env}=$(openssl rand -hex "
                "24)`) and give the same token to the robot's client, or listen on 127.0.0.1"
            )
        return None
    if len(token) < MIN_TOKEN_LENGTH:
        raise ConfigError(
            f"the token in {token_env} is {len(token)} characters; use at least "
            f"{MIN_TOKEN_LENGTH} (e.g. `openssl rand -hex 24`)"
        )
    log.info("bearer token required (from $%s)", token_env)
    return token


def bearer_matches(header: str | None, token: str) -> bool:
    """Whether an ``Authorization`` header carries ``Bearer <token>`` (constant-time compare)."""
    if not header:
        return False
    scheme, _, value = header.partition(" ")
    if scheme.lower() != "bearer":
        return False
    return hmac.compare_digest(value.strip().encode(), token.encode())
