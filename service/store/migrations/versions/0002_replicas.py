"""The tables of several replicas on one store: ``twin_predictions`` (each vessel's
latest prediction, for the replicas that did not make it), ``replicas`` (heartbeats) and
``vessel_leases`` (which replica runs each vessel's passes, until when).

Commit 8084775 made these with ``metadata.create_all`` before Alembic; :func:`service.store.tables.migrate`
stamps a store that has them with this revision.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def _twin_predictions() -> list[sa.Column]:
    return [
        sa.Column("vessel_id", sa.String(64), sa.ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
        sa.Column("revision", sa.Integer, nullable=False),
        sa.Column("body", sa.JSON, nullable=False),
    ]


def _replicas() -> list[sa.Column]:
    return [
        sa.Column("replica_id", sa.String(64), primary_key=True),
        sa.Column("host", sa.String(255), nullable=False),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("started_at", sa.Float, nullable=False),
        sa.Column("seen_at", sa.Float, nullable=False),
    ]


def _vessel_leases() -> list[sa.Column]:
    return [
        sa.Column("vessel_id", sa.String(64), sa.ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
        sa.Column("owner", sa.String(64), nullable=True),
        sa.Column("expires_at", sa.Float, nullable=False),
    ]


#: the tables of this revision in the order they are created: name -> (fresh columns, the
#: table's keyword arguments)
TABLES: dict[str, tuple[Callable[[], list[sa.Column]], dict[str, Any]]] = {
    "twin_predictions": (_twin_predictions, {}),
    "replicas": (_replicas, {}),
    "vessel_leases": (_vessel_leases, {}),
}


def upgrade() -> None:
    """Create the three tables."""
    for name, (columns, options) in TABLES.items():
        op.create_table(name, *columns(), **options)


def downgrade() -> None:
    """Drop them."""
    for name in reversed(TABLES):
        op.drop_table(name)
