"""Telemetry of vessels that do not report their actuators, and of gateways that take the course
over ground for a heading: ``telemetry.tau_u`` and ``tau_r`` may be NULL (not reported, never 0),
and ``telemetry.heading_from_cog`` (1.0 where the sample's heading is its course over ground, NULL
where it was measured).

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """The inputs nullable (SQLite: the table rebuilt with its rows), the flag added (NULL on every
    stored sample: their headings were measured, as the samples said)."""
    with op.batch_alter_table("telemetry") as batch:
        batch.alter_column("tau_u", existing_type=sa.Float, nullable=True)
        batch.alter_column("tau_r", existing_type=sa.Float, nullable=True)
        batch.add_column(sa.Column("heading_from_cog", sa.Float, nullable=True))


def downgrade() -> None:
    """The flag dropped; samples without an input cannot go back (NOT NULL): they are deleted."""
    op.execute("DELETE FROM telemetry WHERE tau_u IS NULL OR tau_r IS NULL")
    with op.batch_alter_table("telemetry") as batch:
        batch.drop_column("heading_from_cog")
        batch.alter_column("tau_u", existing_type=sa.Float, nullable=False)
        batch.alter_column("tau_r", existing_type=sa.Float, nullable=False)
