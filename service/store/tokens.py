"""The tokens the store knows, by their hashes: each vessel's gateway token and the read-only
tokens (one vessel's or the fleet's)."""

from __future__ import annotations

import time

from sqlalchemy import delete, insert, select, update

from service.store.changes import ChangeKind
from service.store.records import ReadTokenRecord, TokenRole
from service.store.resource import Resource
from service.store.tables import read_tokens, vessels


class TokenRepository(Resource):
    """Gateway and read-only tokens (never the token itself: its SHA-256)."""

    def owner(self, token_hash: str) -> tuple[TokenRole, str | None] | None:
        """(role, vessel_id) of a token hash: ("gateway", id), ("reader", id or None), or None."""
        with self.engine.connect() as conn:
            vid = conn.execute(select(vessels.c.vessel_id).where(vessels.c.token_hash == token_hash)).scalar()
            if vid is not None:
                return "gateway", vid
            row = conn.execute(select(read_tokens.c.vessel_id).where(read_tokens.c.token_hash == token_hash)).first()
        return ("reader", row[0]) if row is not None else None

    def set_gateway(self, vessel_id: str, token_hash: str) -> bool:
        """Replace the vessel's gateway token (by its hash); False if the vessel is not registered."""
        with self.engine.begin() as conn:
            n = conn.execute(
                update(vessels).where(vessels.c.vessel_id == vessel_id).values(token_hash=token_hash)
            ).rowcount
            self._tell(conn, ChangeKind.TOKEN, vessel_id)
        return n > 0

    def create_reader(
        self, token_id: str, token_hash: str, vessel_id: str | None, label: str | None
    ) -> ReadTokenRecord:
        """Store a read-only token (by its hash) for ``vessel_id``, or the fleet (None)."""
        record = ReadTokenRecord(token_id, token_hash, vessel_id, label, time.time())
        with self.engine.begin() as conn:
            conn.execute(
                insert(read_tokens).values(
                    token_id=token_id,
                    token_hash=token_hash,
                    vessel_id=vessel_id,
                    label=label,
                    created_at=record.created_at,
                )
            )
        return record

    def list_readers(self) -> list[ReadTokenRecord]:
        """Every read-only token, oldest first."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(read_tokens).order_by(read_tokens.c.created_at)).mappings().all()
        return [ReadTokenRecord.from_row(r) for r in rows]

    def delete_reader(self, token_id: str) -> str | None:
        """The deleted read-only token's hash, or None if there was none."""
        with self.engine.begin() as conn:
            h = conn.execute(select(read_tokens.c.token_hash).where(read_tokens.c.token_id == token_id)).scalar()
            if h is not None:
                conn.execute(delete(read_tokens).where(read_tokens.c.token_id == token_id))
                self._tell(conn, ChangeKind.TOKEN, None, token_hash=h)
        return h
