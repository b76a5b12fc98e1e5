"""No secret in any log: the tokens a request carries are redacted from every log record the
service writes, at every level, before any handler formats it.

uvicorn's access log writes the request target whole (``GET /v1/...?token=...``, ``"WebSocket
/v1/vessels/v/stream?token=..." [accepted]``), and at ``--log-level trace`` it dumps every ASGI
scope with its headers (``Authorization``, ``Sec-WebSocket-Protocol``). :class:`RedactSecrets`
rewrites a record's message and arguments (keeping their shape: uvicorn's access formatter unpacks
its arguments) and its traceback, replacing with ``[redacted]``:

* the value of a ``token=`` or ``access_token=`` query parameter;
* what follows ``Bearer`` (a header) or ``bearer.`` (the WebSocket subprotocol that carries a token);
* the value of an ``authorization`` or ``sec-websocket-protocol`` header in a dumped scope;
* anything shaped like one of the service's tokens (``adm_``, ``gw_``, ``ro_`` and 16 or more
  URL-safe characters), wherever it appears;
* the literal secrets it is given (the admin token, which a user may choose freely).

:func:`install` puts one filter on uvicorn's loggers and on every handler of theirs and of the root
logger (a handler's filter sees the records of every logger that reaches it);
:func:`uvicorn_log_config` is uvicorn's default logging configuration with the filter on its
handlers, for ``asv-twin serve``.
"""

from __future__ import annotations

import copy
import logging
import re
from collections.abc import Iterable
from typing import Any

REDACTED = "[redacted]"

#: the loggers uvicorn writes to (the access log, its errors and WebSocket lines, the ASGI trace)
UVICORN_LOGGERS = ("uvicorn", "uvicorn.error", "uvicorn.access", "uvicorn.asgi")

_PATTERNS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"(?i)\b((?:access_)?token=)[^&\s\"'\\]+"), r"\g<1>" + REDACTED),
    (re.compile(r"(?i)\b(bearer(?:\s+|\.))[^\s\"',;\\()\[\]]+"), r"\g<1>" + REDACTED),
    (
        re.compile(r"(?i)(b?['\"](?:authorization|sec-websocket-protocol)['\"][,:]\s*b?['\"])[^'\"]*"),
        r"\g<1>" + REDACTED,
    ),
    (re.compile(r"\b(adm|gw|ro)_[A-Za-z0-9_-]{16,}"), r"\g<1>_" + REDACTED),
)


def redact(text: str, secrets: Iterable[str] = ()) -> str:
    """``text`` with every token-shaped value, and each of ``secrets``, replaced by ``[redacted]``."""
    for secret in secrets:
        if secret:
            text = text.replace(secret, REDACTED)
    for pattern, replacement in _PATTERNS:
        text = pattern.sub(replacement, text)
    return text


class RedactSecrets(logging.Filter):
    """Redacts a record in place (see the module docstring); never drops one. ``secrets``: literal
    strings to redact as well (shorter than 8 characters they are ignored: they would mangle the
    log without protecting anything)."""

    def __init__(self, secrets: Iterable[str] = ()) -> None:
        super().__init__()
        self.secrets = tuple(s for s in secrets if len(s) >= 8)

    def filter(self, record: logging.LogRecord) -> bool:
        """Rewrite ``record``'s message, arguments and traceback; True (it is always logged)."""
        if isinstance(record.msg, str):
            record.msg = redact(record.msg, self.secrets)
        if isinstance(record.args, tuple):
            record.args = tuple(self._arg(a) for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: self._arg(v) for k, v in record.args.items()}
        if record.exc_info and not record.exc_text:
            record.exc_text = logging.Formatter().formatException(record.exc_info)
        if record.exc_text:
            record.exc_text = redact(record.exc_text, self.secrets)
        return True

    def _arg(self, value: Any) -> Any:
        """An argument as it was, unless its text holds a secret: then that text, redacted (such
        arguments are strings, or dicts and bytes logged with ``%s``)."""
        if isinstance(value, (int, float)) or value is None:
            return value
        text = value if isinstance(value, str) else str(value)
        clean = redact(text, self.secrets)
        return value if clean == text else clean


def install(secrets: Iterable[str] = ()) -> RedactSecrets:
    """Put a :class:`RedactSecrets` (one, replacing any installed before) on uvicorn's loggers and
    on every handler of theirs and of the root logger; the filter."""
    new = RedactSecrets(secrets)
    loggers = [logging.getLogger(name) for name in UVICORN_LOGGERS] + [logging.getLogger()]
    targets: list[logging.Filterer] = [*loggers, *(h for lg in loggers for h in lg.handlers)]
    for target in targets:
        for old in [f for f in target.filters if isinstance(f, RedactSecrets)]:
            target.removeFilter(old)
        target.addFilter(new)
    return new


def uvicorn_log_config() -> dict[str, Any]:
    """uvicorn's default logging configuration with :class:`RedactSecrets` on its handlers."""
    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config.setdefault("filters", {})["redact_secrets"] = {"()": RedactSecrets}
    for handler in config.get("handlers", {}).values():
        handler.setdefault("filters", []).append("redact_secrets")
    return config
