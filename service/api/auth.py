"""Bearer tokens and who they are.

* the admin token (``ASV_TWIN_ADMIN_TOKEN``): everything, including registering and deleting
  vessels and issuing read-only tokens;
* one gateway token per vessel: reads that vessel and writes its telemetry and route; it can be
  rotated (the old one stops working at once);
* read-only tokens, for one vessel or for the fleet (a fleet reader may also scrape /metrics).

Tokens are 256-bit random strings, stored only as SHA-256 hashes (a plain hash of a random
256-bit secret cannot be brute-forced). The admin token is compared in constant time
(``hmac.compare_digest``); the others are found by their hash, so a lookup's timing tells
nothing about the token itself."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from service.store.records import TokenRole

#: who a token is: the admin, a vessel's gateway or a read-only reader
Role = Literal["admin", "gateway", "reader"]


def new_gateway_token() -> str:
    """A new gateway token: ``gw_`` and 256 random bits (URL-safe base64)."""
    return "gw_" + secrets.token_urlsafe(32)


def new_read_token() -> str:
    """A new read-only token: ``ro_`` and 256 random bits (URL-safe base64)."""
    return "ro_" + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """The token as stored: its SHA-256, 64 hex digits."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Principal:
    """Who a valid token is: its ``role`` (``admin``, ``gateway`` or ``reader``), the vessel of
    a gateway or a one-vessel reader (None: the admin, or a fleet reader), and ``key``, the
    token's hash (what the rate limit counts by)."""

    role: Role
    vessel_id: str | None = None  # the gateway's or reader's vessel; None: admin, or a fleet reader
    key: str = ""  # the token's hash: what rate limits count by

    def may_read(self, vessel_id: str) -> bool:
        """The admin, the vessel's own gateway or reader, or a fleet reader."""
        return self.role == "admin" or self.vessel_id == vessel_id or (self.role == "reader" and self.vessel_id is None)

    def may_write(self, vessel_id: str) -> bool:
        """The admin, or the vessel's own gateway (never a reader)."""
        return self.role == "admin" or (self.role == "gateway" and self.vessel_id == vessel_id)

    @property
    def fleet_wide(self) -> bool:
        """May see the whole fleet (and /metrics): the admin or a fleet reader."""
        return self.role == "admin" or (self.role == "reader" and self.vessel_id is None)


class TokenBook:
    """Who a bearer token is. Gateway and reader hashes come from the store (cached here; every
    change of a token, this replica's or another's, goes through :meth:`forget`)."""

    def __init__(self, admin_token: str, lookup: Callable[[str], tuple[TokenRole, str | None] | None]) -> None:
        self._admin_hash = hash_token(admin_token)
        self._lookup = lookup  # token_hash -> (role, vessel_id) | None
        self._cache: dict[str, Principal] = {}
        self._lock = threading.Lock()
        #: counts the forgets: a lookup that a forget overtook is not cached (it may have read the
        #: token as it was before the change that the forget was for)
        self._generation = 0

    def identify(self, token: str | None) -> Principal | None:
        """The token's principal, or None for no token or one that is not (or no longer) valid."""
        if not token:
            return None
        h = hash_token(token)
        if hmac.compare_digest(h, self._admin_hash):
            return Principal("admin", None, h)
        who = self._cache.get(h)
        if who is None:
            generation = self._generation
            found = self._lookup(h)
            if found is None:
                return None
            who = Principal(found[0], found[1], h)
            with self._lock:
                if generation == self._generation:
                    self._cache[h] = who
        return who

    def forget(self, token_hash: str | None = None, vessel_id: str | None = None) -> None:
        """Drop a token (by hash) or every token of a vessel from the cache."""
        with self._lock:
            self._generation += 1
            for h in [h for h, p in self._cache.items() if h == token_hash or (vessel_id and p.vessel_id == vessel_id)]:
                del self._cache[h]

    def forget_all(self) -> None:
        """Drop every cached token (after changes may have been missed)."""
        with self._lock:
            self._generation += 1
            self._cache.clear()
