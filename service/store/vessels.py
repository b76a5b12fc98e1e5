"""The vessels: registration (with the first revision and the lease row), lookup, deletion with
everything stored of them, the route and the origin of their NED frame."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from sqlalchemy import bindparam, delete, insert, select, update

from service.store.changes import ChangeKind
from service.store.records import VesselRecord
from service.store.resource import Resource
from service.store.tables import leases, predictions, read_tokens, revisions, targets, telemetry, vessels
from twin_core.geodesy import Origin
from twin_core.twin import TwinRevision

#: the columns of a vessel's row that make its record (the token hash stays in the store)
_VESSEL_COLUMNS = tuple(c for c in vessels.c if c.name != "token_hash")

#: re-expresses NED positions in a new frame: (x, y) -> (x, y), metres
Move = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class VesselRepository(Resource):
    """The registered vessels (:class:`service.store.records.VesselRecord`)."""

    def create(
        self,
        vessel_id: str,
        name: str | None,
        model: str,
        params: dict[str, float],
        token_hash: str,
        initial_revision: TwinRevision,
        origin: Origin | None = None,
    ) -> VesselRecord:
        """Register a vessel with its first revision (number 1, ``t_s`` None); an
        ``IntegrityError`` if ``vessel_id`` (or the token hash) is taken."""
        now = time.time()
        with self.engine.begin() as conn:
            conn.execute(
                insert(vessels).values(
                    vessel_id=vessel_id,
                    name=name,
                    model=model,
                    params=params,
                    token_hash=token_hash,
                    route=None,
                    created_at=now,
                    origin=None if origin is None else origin.to_dict(),
                )
            )
            conn.execute(
                insert(revisions).values(
                    vessel_id=vessel_id, revision=1, updated_at=now, t_s=None, body=initial_revision.to_dict()
                )
            )
            conn.execute(insert(leases).values(vessel_id=vessel_id, owner=None, expires_at=0.0))
            self._tell(conn, ChangeKind.VESSEL, vessel_id)
        return VesselRecord(vessel_id, name, model, dict(params), None, now, origin)

    def get(self, vessel_id: str) -> VesselRecord | None:
        """The vessel, or None if it is not registered."""
        with self.engine.connect() as conn:
            row = conn.execute(select(*_VESSEL_COLUMNS).where(vessels.c.vessel_id == vessel_id)).mappings().first()
        return VesselRecord.from_row(row) if row else None

    def list(self) -> list[VesselRecord]:
        """Every registered vessel, by id."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(*_VESSEL_COLUMNS).order_by(vessels.c.vessel_id)).mappings().all()
        return [VesselRecord.from_row(r) for r in rows]

    def delete(self, vessel_id: str) -> bool:
        """The vessel and everything stored of it (telemetry, revisions, targets, read-only
        tokens); False if it was not registered."""
        with self.engine.begin() as conn:
            for table in (read_tokens, targets, telemetry, revisions, predictions, leases):
                conn.execute(delete(table).where(table.c.vessel_id == vessel_id))
            n = conn.execute(delete(vessels).where(vessels.c.vessel_id == vessel_id)).rowcount
            self._tell(conn, ChangeKind.VESSEL, vessel_id)
        return n > 0

    def set_route(self, vessel_id: str, route: dict[str, Any]) -> None:
        """Store the vessel's route (``Route.to_dict()``; NED metres about its origin)."""
        with self.engine.begin() as conn:
            conn.execute(update(vessels).where(vessels.c.vessel_id == vessel_id).values(route=route))
            self._tell(conn, ChangeKind.VESSEL, vessel_id)

    def set_origin(self, vessel_id: str, origin: Origin, move: Move | None) -> bool:
        """Set the vessel's origin. ``move`` re-expresses what is stored (telemetry, route,
        targets) in the new frame, in the same transaction; None leaves positions as they are.
        False if the vessel is gone."""
        with self.engine.begin() as conn:
            # the row locked first: a lat/lon batch converted about the old origin is stored
            # before, and re-expressed here, or refused after (OriginMoved)
            row = conn.execute(
                select(vessels.c.route).where(vessels.c.vessel_id == vessel_id).with_for_update()
            ).first()
            if row is None:
                return False
            if move is not None:
                for table in (telemetry, targets):
                    key = table.c.t if table is telemetry else table.c.target_id
                    rows = conn.execute(select(key, table.c.x, table.c.y).where(table.c.vessel_id == vessel_id)).all()
                    if rows:
                        x, y = move(np.array([r[1] for r in rows], float), np.array([r[2] for r in rows], float))
                        conn.execute(
                            update(table)
                            .where(table.c.vessel_id == vessel_id, key == bindparam("k"))
                            .values(x=bindparam("nx"), y=bindparam("ny")),
                            [{"k": r[0], "nx": float(a), "ny": float(b)} for r, a, b in zip(rows, x, y, strict=True)],
                        )
                route = row[0]
                if route:
                    wps = np.asarray(route["waypoints"], float)
                    x, y = move(wps[:, 0], wps[:, 1])
                    route = {**route, "waypoints": np.stack([x, y], axis=1).tolist()}
                    conn.execute(update(vessels).where(vessels.c.vessel_id == vessel_id).values(route=route))
            conn.execute(update(vessels).where(vessels.c.vessel_id == vessel_id).values(origin=origin.to_dict()))
            self._tell(conn, ChangeKind.VESSEL, vessel_id)
        return True
