"""Bearer tokens: the admin token (from the environment) and one gateway token per vessel,
stored as SHA-256 hashes (the tokens are 256-bit random, so a plain hash cannot be brute-forced)
and compared in constant time."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass


def new_gateway_token() -> str:
    return "gw_" + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Principal:
    role: str  # "admin" | "gateway"
    vessel_id: str | None = None

    def may_access(self, vessel_id: str) -> bool:
        return self.role == "admin" or self.vessel_id == vessel_id


class TokenBook:
    """Who a bearer token is. Gateway hashes come from the store (and are cached here)."""

    def __init__(self, admin_token: str, lookup_gateway) -> None:
        self._admin_hash = hash_token(admin_token)
        self._lookup = lookup_gateway  # token_hash -> vessel_id | None
        self._cache: dict[str, str] = {}

    def identify(self, token: str | None) -> Principal | None:
        if not token:
            return None
        h = hash_token(token)
        if hmac.compare_digest(h, self._admin_hash):
            return Principal("admin")
        vessel = self._cache.get(h)
        if vessel is None:
            vessel = self._lookup(h)
            if vessel is None:
                return None
            self._cache[h] = vessel
        return Principal("gateway", vessel)

    def forget_vessel(self, vessel_id: str) -> None:
        for h in [h for h, v in self._cache.items() if v == vessel_id]:
            del self._cache[h]
