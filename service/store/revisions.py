"""The twin revisions of each vessel, numbered from 1, and the prediction of its latest pass."""

from __future__ import annotations

import time
from typing import Any

from sqlalchemy import delete, func, insert, select

from service.store.changes import ChangeKind
from service.store.leases import LeaseLost
from service.store.records import RevisionRecord
from service.store.resource import Resource
from service.store.tables import leases, predictions, revisions, vessels


class RevisionRepository(Resource):
    """Twin revisions (:class:`service.store.records.RevisionRecord`) and the latest prediction."""

    def add(
        self,
        vessel_id: str,
        body: dict[str, Any],
        t_s: float | None,
        prediction: dict[str, Any] | None = None,
        fenced: bool = False,
    ) -> tuple[int, float] | None:
        """Store the next revision (``body``: the JSON document, ``TwinRevision.to_dict()`` and
        its ``position``; ``t_s``: the vessel time it has seen up to) and the pass's
        ``prediction`` (``Prediction.to_dict()``) as the vessel's latest: (its number, updated_at),
        or None if the vessel is gone. ``fenced``: only while this replica holds the vessel's
        lease (:class:`service.store.leases.LeaseLost` if another one has it now)."""
        now = time.time()
        with self.engine.begin() as conn:
            registered = select(vessels.c.vessel_id).where(vessels.c.vessel_id == vessel_id)
            if fenced:
                owner = conn.execute(
                    select(leases.c.owner).where(leases.c.vessel_id == vessel_id).with_for_update()
                ).scalar()
                if owner != self.replica_id:
                    if conn.execute(registered).first():
                        raise LeaseLost(f"vessel {vessel_id!r} is run by replica {owner!r} now")
                    return None
            elif conn.execute(registered).first() is None:
                return None
            last = conn.execute(
                select(func.max(revisions.c.revision)).where(revisions.c.vessel_id == vessel_id)
            ).scalar()
            rev = int(last or 0) + 1
            conn.execute(
                insert(revisions).values(vessel_id=vessel_id, revision=rev, updated_at=now, t_s=t_s, body=body)
            )
            conn.execute(delete(predictions).where(predictions.c.vessel_id == vessel_id))
            if prediction is not None:
                conn.execute(insert(predictions).values(vessel_id=vessel_id, revision=rev, body=prediction))
            self._tell(conn, ChangeKind.REVISION, vessel_id, revision=rev)
        return rev, now

    def latest_prediction(self, vessel_id: str) -> tuple[int, dict[str, Any]] | None:
        """The vessel's latest pass's prediction: (the revision it came with, its
        ``Prediction.to_dict()``), or None (no pass has made one since the latest revision)."""
        with self.engine.connect() as conn:
            row = conn.execute(
                select(predictions.c.revision, predictions.c.body).where(predictions.c.vessel_id == vessel_id)
            ).first()
        return (int(row[0]), dict(row[1])) if row else None

    def latest_number(self, vessel_id: str) -> int | None:
        """The number of the vessel's newest revision (without reading its body), or None."""
        with self.engine.connect() as conn:
            n = conn.execute(select(func.max(revisions.c.revision)).where(revisions.c.vessel_id == vessel_id)).scalar()
        return int(n) if n is not None else None

    def latest(self, vessel_id: str) -> RevisionRecord | None:
        """The vessel's newest revision, or None if it is not registered."""
        q = select(revisions).where(revisions.c.vessel_id == vessel_id).order_by(revisions.c.revision.desc()).limit(1)
        with self.engine.connect() as conn:
            row = conn.execute(q).mappings().first()
        return RevisionRecord.from_row(row) if row else None

    def history(self, vessel_id: str, since: int | None, limit: int) -> list[RevisionRecord]:
        """Up to ``limit`` revisions numbered after ``since`` (None: from the first), oldest first."""
        q = select(revisions).where(revisions.c.vessel_id == vessel_id)
        if since is not None:
            q = q.where(revisions.c.revision > since)
        with self.engine.connect() as conn:
            rows = conn.execute(q.order_by(revisions.c.revision).limit(limit)).mappings().all()
        return [RevisionRecord.from_row(r) for r in rows]
