"""sessions: sensor placement and free-text notes

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 04:40:00

The downgrade drops two columns, which SQLite can only do by rebuilding the ``sessions`` table; env.py
runs it with foreign keys off so the rebuild cannot cascade into chunks and events.
"""

from collections.abc import Sequence

import sqlalchemy as sa
import sqlmodel

from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column(
                "placement", sqlmodel.sql.sqltypes.AutoString(length=200), nullable=False, server_default=""
            )
        )
        batch_op.add_column(
            sa.Column(
                "notes", sqlmodel.sql.sqltypes.AutoString(length=4000), nullable=False, server_default=""
            )
        )
    # Rebuild so the server defaults (needed only to fill existing rows) do not linger in the schema.
    with op.batch_alter_table("sessions", schema=None, recreate="always") as batch_op:
        batch_op.alter_column("placement", server_default=None)
        batch_op.alter_column("notes", server_default=None)


def downgrade() -> None:
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.drop_column("notes")
        batch_op.drop_column("placement")
