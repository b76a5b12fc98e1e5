"""AIS target reports per vessel: the newest report of each target, kept until it is too old."""

from __future__ import annotations

import time
from collections.abc import Sequence

from sqlalchemy import delete, insert, select, update

from service.store.changes import ChangeKind
from service.store.records import TargetReport
from service.store.resource import Resource
from service.store.tables import targets


class TargetRepository(Resource):
    """The stored AIS reports (:class:`service.store.records.TargetReport`), the newest per target."""

    def upsert(self, vessel_id: str, reports: Sequence[TargetReport]) -> tuple[int, int]:
        """Keep each target's newest report: (accepted, stale) counts. A report not newer (by
        ``t``) than the stored one of its target, or superseded by a newer one of the same target
        in ``reports``, is stale; an ``IntegrityError`` if the vessel is not registered."""
        now = time.time()
        accepted = stale = 0
        with self.engine.begin() as conn:
            stored = dict(
                conn.execute(select(targets.c.target_id, targets.c.t).where(targets.c.vessel_id == vessel_id)).all()
            )
            newest: dict[str, TargetReport] = {}
            for r in reports:
                earlier = newest.get(r.target_id)
                seen = earlier.t if earlier is not None else stored.get(r.target_id)
                if seen is not None and not r.t > seen:
                    stale += 1
                    continue
                if earlier is not None:
                    stale += 1  # superseded within this request
                newest[r.target_id] = r
            for tid, r in newest.items():
                values = {k: v for k, v in r.to_dict().items() if k != "target_id"}
                if tid in stored:
                    conn.execute(
                        update(targets)
                        .where(targets.c.vessel_id == vessel_id, targets.c.target_id == tid)
                        .values(**values, received_at=now)
                    )
                else:
                    conn.execute(insert(targets).values(vessel_id=vessel_id, target_id=tid, **values, received_at=now))
                accepted += 1
            if accepted:
                self._tell(conn, ChangeKind.TARGETS, vessel_id)
        return accepted, stale

    def list(self, vessel_id: str) -> list[TargetReport]:
        """The vessel's stored target reports (the newest of each target), by target id."""
        with self.engine.connect() as conn:
            rows = (
                conn.execute(select(targets).where(targets.c.vessel_id == vessel_id).order_by(targets.c.target_id))
                .mappings()
                .all()
            )
        return [TargetReport.from_row(r) for r in rows]

    def delete_before(self, vessel_id: str, t: float) -> int:
        """Forget the targets last reported before vessel time ``t`` (s): how many."""
        with self.engine.begin() as conn:
            n: int = conn.execute(delete(targets).where(targets.c.vessel_id == vessel_id, targets.c.t < t)).rowcount
            if n:
                self._tell(conn, ChangeKind.TARGETS, vessel_id)
        return n
