"""Alembic environment on ``SQLModel.metadata`` (batch mode for SQLite, foreign keys off while migrating).

A batch migration rebuilds a SQLite table (create copy, copy rows, drop old, rename). With foreign keys
on, dropping the old ``sessions`` table would cascade-delete every chunk and event row, so migrations
always run on a connection whose ``PRAGMA foreign_keys`` is OFF.
"""

from __future__ import annotations

from logging.config import fileConfig

from sqlalchemy import text
from sqlmodel import SQLModel

import app.models  # noqa: F401  (registers the tables on SQLModel.metadata)
from alembic import context
from app.core.config import Settings
from app.core.db import make_engine

config = context.config
if config.config_file_name is not None and config.attributes.get("configure_logger", True):
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = SQLModel.metadata


def _url() -> str:
    url = config.attributes.get("url") or config.get_main_option("sqlalchemy.url")
    return str(url) if url else Settings().database_url


def run_migrations_offline() -> None:
    context.configure(
        url=_url(),
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=True,
        dialect_opts={"paramstyle": "named"},
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    engine = make_engine(_url(), foreign_keys=False)
    try:
        with engine.connect() as connection:
            if connection.dialect.name == "sqlite":
                # Belt and braces: the pragma is a no-op inside a transaction, so check it took effect.
                connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
                fk = connection.execute(text("PRAGMA foreign_keys")).scalar()
                connection.commit()
                if fk:
                    raise RuntimeError("refusing to migrate SQLite with foreign keys ON")
            context.configure(
                connection=connection,
                target_metadata=target_metadata,
                render_as_batch=True,
                compare_type=True,
            )
            with context.begin_transaction():
                context.run_migrations()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
