"""The worker's status of each vessel in its lease row (``vessel_leases.status``): what GET
.../twin says of the worker on a replica that does not run the vessel, as its runner last wrote it.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Add the column (NULL until the vessel's runner writes it)."""
    with op.batch_alter_table("vessel_leases") as batch:
        batch.add_column(sa.Column("status", sa.JSON, nullable=True))


def downgrade() -> None:
    """Drop it."""
    with op.batch_alter_table("vessel_leases") as batch:
        batch.drop_column("status")
