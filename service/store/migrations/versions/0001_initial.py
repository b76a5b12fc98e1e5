"""The schema before Alembic, as commit 8701d73's ``metadata.create_all`` made it: vessels,
targets, read_tokens, twin_revisions and telemetry (the 9 required fields, ``received_at``, the 4
optional sensor fields). Frozen here, names and all: this revision must not change when the code
does.

:data:`TABLES` is also what :func:`service.store.tables.migrate` brings a store made before Alembic up to
(the tables it lacks, the nullable columns it lacks) before it stamps it.

Revision ID: 0001
Revises: -
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def _vessel_fk() -> sa.ForeignKey:
    return sa.ForeignKey("vessels.vessel_id", ondelete="CASCADE")


def _vessels() -> list[sa.Column]:
    return [
        sa.Column("vessel_id", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(200), nullable=True),
        sa.Column("model", sa.String(32), nullable=False),
        sa.Column("params", sa.JSON, nullable=False),
        sa.Column("token_hash", sa.String(64), nullable=False, unique=True, index=True),
        sa.Column("route", sa.JSON, nullable=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("origin", sa.JSON, nullable=True),
    ]


def _targets() -> list[sa.Column]:
    return [
        sa.Column("vessel_id", sa.String(64), _vessel_fk(), primary_key=True),
        sa.Column("target_id", sa.String(64), primary_key=True),
        sa.Column("t", sa.Float, nullable=False),
        sa.Column("x", sa.Float, nullable=False),
        sa.Column("y", sa.Float, nullable=False),
        sa.Column("sog_mps", sa.Float, nullable=False),
        sa.Column("cog_rad", sa.Float, nullable=False),
        sa.Column("length_m", sa.Float, nullable=False),
        sa.Column("name", sa.String(64), nullable=True),
        sa.Column("received_at", sa.Float, nullable=False),
    ]


def _read_tokens() -> list[sa.Column]:
    return [
        sa.Column("token_id", sa.String(32), primary_key=True),
        sa.Column("token_hash", sa.String(64), nullable=False, unique=True, index=True),
        sa.Column("vessel_id", sa.String(64), _vessel_fk(), nullable=True),
        sa.Column("label", sa.String(200), nullable=True),
        sa.Column("created_at", sa.Float, nullable=False),
    ]


def _twin_revisions() -> list[sa.Column]:
    return [
        sa.Column("vessel_id", sa.String(64), _vessel_fk(), primary_key=True),
        sa.Column("revision", sa.Integer, primary_key=True),
        sa.Column("updated_at", sa.Float, nullable=False),
        sa.Column("t_s", sa.Float, nullable=True),
        sa.Column("body", sa.JSON, nullable=False),
    ]


def _telemetry() -> list[sa.Column]:
    return [
        sa.Column("vessel_id", sa.String(64), _vessel_fk(), primary_key=True),
        sa.Column("t", sa.Float, primary_key=True),
        *(sa.Column(name, sa.Float, nullable=False) for name in ("x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")),
        sa.Column("received_at", sa.Float, nullable=False),
        *(sa.Column(name, sa.Float, nullable=True) for name in ("u_w", "v_w", "wind_speed_mps", "wind_angle_rad")),
    ]


#: the tables of this revision in the order they are created: name -> (fresh columns, the
#: table's keyword arguments); fresh on each call, a Column belongs to one Table
TABLES: dict[str, tuple[Callable[[], list[sa.Column]], dict[str, Any]]] = {
    "vessels": (_vessels, {}),
    "targets": (_targets, {}),
    "read_tokens": (_read_tokens, {}),
    "twin_revisions": (_twin_revisions, {}),
    "telemetry": (_telemetry, {"sqlite_with_rowid": False}),
}


def upgrade() -> None:
    """Create the five tables (and the unique indexes on the token hashes)."""
    for name, (columns, options) in TABLES.items():
        op.create_table(name, *columns(), **options)


def downgrade() -> None:
    """Drop them, the referencing ones first."""
    for name in reversed(TABLES):
        op.drop_table(name)
