"""What one replica changed, told to the others: PostgreSQL's NOTIFY, sent in the transaction of
the change (delivered if and only if it committed, in commit order), and LISTEN on a connection of
each replica's own.

A change names its ``kind`` and vessel, and the replica it came from (which ignores its own: it
applied the change as it made it):

* ``vessel``: registered, changed (route, origin) or deleted: the others read it again;
* ``token``: a gateway token rotated (the vessel's) or a read-only one revoked (its hash): the
  others forget what they cached of it, so it is refused everywhere at once;
* ``revision``: a vessel's new revision: the others read it (and its prediction) for their
  stream's clients and GET .../twin;
* ``telemetry``: new samples of a vessel up to ``last_t``: the replica that runs it schedules;
* ``targets``: a vessel's AIS targets changed.

On SQLite (one replica) nothing is sent. A replica whose LISTEN connection broke reconnects and
reads everything again (it may have missed changes meanwhile): :meth:`ChangeListener` calls
``resync``.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import psycopg
from sqlalchemy import Connection, func, select
from sqlalchemy.engine import URL

log = logging.getLogger("asv_twin.changes")

#: the NOTIFY channel of the service's changes
CHANNEL = "asv_twin_changes"


class ChangeKind(StrEnum):
    """What a change is about; its payload's ``data`` per kind: ``telemetry`` (``last_t``),
    ``revision`` (``revision``), ``token`` (``token_hash``, when a read-only token went)."""

    VESSEL = "vessel"
    TARGETS = "targets"
    TOKEN = "token"
    TELEMETRY = "telemetry"
    REVISION = "revision"


@dataclass(frozen=True, slots=True)
class Change:
    """One change (module docstring): ``kind``, the vessel, the replica it came from and what
    else its kind carries (``revision``, ``last_t``, ``token_hash``)."""

    kind: ChangeKind
    vessel_id: str | None
    origin: str
    data: dict[str, Any] = field(default_factory=dict)

    def payload(self) -> str:
        """The NOTIFY payload (compact JSON, well under PostgreSQL's 8,000 bytes)."""
        return json.dumps({"k": self.kind, "v": self.vessel_id, "o": self.origin, **self.data}, separators=(",", ":"))

    @classmethod
    def parse(cls, payload: str) -> Change:
        """The change of a payload (ValueError if it is not one)."""
        body = json.loads(payload)
        if not isinstance(body, dict) or "k" not in body or "o" not in body:
            raise ValueError(f"not a change: {payload[:200]!r}")
        kind, vessel_id, origin = body.pop("k"), body.pop("v", None), body.pop("o")
        try:
            known = ChangeKind(kind)
        except ValueError:
            raise ValueError(f"a change of unknown kind {kind!r}") from None
        return cls(known, vessel_id, str(origin), body)


def notify(conn: Connection, change: Change) -> None:
    """Send ``change`` when ``conn``'s transaction commits (PostgreSQL; nothing on SQLite)."""
    if conn.dialect.name == "postgresql":
        conn.execute(select(func.pg_notify(CHANNEL, change.payload())))


def libpq_url(url: URL) -> str:
    """A SQLAlchemy PostgreSQL URL as libpq's (what psycopg.connect takes)."""
    return url.set(drivername="postgresql").render_as_string(hide_password=False)


class ChangeListener:
    """LISTEN for the other replicas' changes on a connection of its own, on a thread: ``apply``
    each one that did not come from ``origin``; ``resync()`` after a reconnection (changes may
    have been missed)."""

    def __init__(
        self, url: URL, origin: str, apply: Callable[[Change], None], resync: Callable[[], None], poll_s: float = 0.5
    ) -> None:
        self.conninfo = libpq_url(url)
        self.origin = origin
        self.apply = apply
        self.resync = resync
        self.poll_s = poll_s
        self.received = 0  # changes from other replicas applied
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="change-listener", daemon=True)

    def start(self, timeout_s: float = 30.0) -> None:
        """Start listening; return once LISTEN is in place (no change after this is missed)."""
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError(f"could not LISTEN on the store within {timeout_s:.0f} s")

    def close(self) -> None:
        """Stop listening."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=self.poll_s + 5.0)

    def _run(self) -> None:
        first = True
        while not self._stop.is_set():
            try:
                with psycopg.connect(self.conninfo, autocommit=True, connect_timeout=10) as conn:
                    conn.execute(f"LISTEN {CHANNEL}")
                    if not first:
                        self.resync()
                    first = False
                    self._ready.set()
                    while not self._stop.is_set():
                        for note in conn.notifies(timeout=self.poll_s):
                            self._dispatch(note.payload)
            except psycopg.Error as exc:
                if self._stop.is_set():
                    return
                log.error("LISTEN connection to the store lost (%s); reconnecting", exc)
                self._stop.wait(1.0)

    def _dispatch(self, payload: str) -> None:
        try:
            change = Change.parse(payload)
        except ValueError as exc:
            log.warning("ignored a notification: %s", exc)
            return
        if change.origin == self.origin:
            return
        try:
            self.apply(change)
            self.received += 1
        except Exception as exc:  # one change's fault: the next resync catches up
            log.error("could not apply %s of vessel %s: %s", change.kind, change.vessel_id, exc, exc_info=exc)
