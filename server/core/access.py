"""Access settings: the API's access tokens, the origins CORS lets call it from a browser,
and the refusal to listen beyond loopback without a token (docs/architecture.md, Layers).
The requests themselves are checked by ``server.api.auth``.

- With no token configured the server is for its own machine: ``ohrc serve`` listens on
  loopback only (``check_listen_host`` refuses any other address) and every call is open.
- Tokens come from ``OHRC_API_TOKEN`` and/or ``OHRC_API_TOKEN_FILE`` (one token a line,
  blank lines and text after ``#`` ignored), each at least ``MIN_TOKEN_LENGTH`` printable
  ASCII characters.
- CORS is off unless ``OHRC_CORS_ORIGINS`` lists origins (comma-separated,
  ``scheme://host[:port]``); then exactly those may call the API from a browser.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

MIN_TOKEN_LENGTH = 16
_ORIGIN = re.compile(r"https?://[^/\s,*]+")


class AccessConfigError(ValueError):
    """An access setting (token, token file, CORS origin) is unusable."""


def access_tokens(env: Mapping[str, str]) -> tuple[str, ...]:
    """The tokens of ``OHRC_API_TOKEN`` and the file ``OHRC_API_TOKEN_FILE`` (either or
    both; none: open access); raise AccessConfigError naming the variable or line."""
    tokens = []
    if env.get("OHRC_API_TOKEN", "").strip():
        tokens.append(_checked(env["OHRC_API_TOKEN"].strip(), "OHRC_API_TOKEN"))
    if env.get("OHRC_API_TOKEN_FILE"):
        tokens += read_token_file(Path(env["OHRC_API_TOKEN_FILE"]))
    return tuple(dict.fromkeys(tokens))


def read_token_file(path: Path) -> list[str]:
    """The tokens of a token file: one a line, ``#`` starts a comment, blank lines skipped."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AccessConfigError(f"OHRC_API_TOKEN_FILE {path}: cannot read it ({exc})") from None
    tokens = [
        _checked(line.split("#", 1)[0].strip(), f"OHRC_API_TOKEN_FILE {path} line {n}")
        for n, line in enumerate(text.splitlines(), 1)
        if line.split("#", 1)[0].strip()
    ]
    if not tokens:
        raise AccessConfigError(
            f"OHRC_API_TOKEN_FILE {path} holds no token (one a line, '#' starts a comment)"
        )
    return tokens


def _checked(token: str, where: str) -> str:
    if len(token) < MIN_TOKEN_LENGTH or not (token.isascii() and token.isprintable()):
        raise AccessConfigError(
            f"{where}: a token must be at least {MIN_TOKEN_LENGTH} printable ASCII "
            "characters; make one with: python -c 'import secrets; "
            "print(secrets.token_urlsafe(32))'"
        )
    return token


def cors_origins(env: Mapping[str, str]) -> tuple[str, ...]:
    """The origins of ``OHRC_CORS_ORIGINS`` (comma-separated ``scheme://host[:port]``)."""
    origins = tuple(
        o.strip().rstrip("/") for o in env.get("OHRC_CORS_ORIGINS", "").split(",") if o.strip()
    )
    for origin in origins:
        if not _ORIGIN.fullmatch(origin):
            raise AccessConfigError(
                f"OHRC_CORS_ORIGINS: {origin!r} is not an origin "
                "(scheme://host[:port], no path, no wildcard)"
            )
    return origins


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or address) is this machine's loopback interface."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_listen_host(host: str, tokens: Sequence[str]) -> None:
    """Refuse to listen beyond loopback without an access token (AccessConfigError)."""
    if not tokens and not is_loopback(host):
        raise AccessConfigError(
            f"refusing to listen on {host} without an access token: anyone who reaches it "
            "could use the API. Set OHRC_API_TOKEN or OHRC_API_TOKEN_FILE, or listen on "
            "127.0.0.1"
        )
