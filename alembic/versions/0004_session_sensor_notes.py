"""sessions: the pipeline's notes on the sensors (magnetometer decision, gyroscope offsets)

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-14 10:00:00

A nullable column: existing sessions keep NULL (no notes were kept when they ran). Adding a column is
plain ``ALTER TABLE`` on SQLite; the downgrade's drop rebuilds ``sessions``, which env.py runs with
foreign keys off so the rebuild cannot cascade into chunks and events.
"""

from collections.abc import Sequence

import sqlalchemy as sa

from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("sensor_notes", sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.drop_column("sensor_notes")
