"""The one configuration object: every setting comes from here (env prefix ``KNEE_``)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

UVICORN_OPTIONS: dict[str, Any] = {"ws_per_message_deflate": False}
"""Keyword arguments for ``uvicorn.run``/``uvicorn.Config`` wherever the app is served (``python -m app``,
the end-to-end tests). No permessage-deflate: the binary frame batches hardly compress (float64 fields),
and compressing every message once per viewer took ~80 % of the event loop at 20 sessions × 5 viewers
(py-spy, BENCHMARKS.md "Load"); the ~20 KB/s a viewer receives needs no compression."""


class Settings(BaseSettings):
    """Server settings, read from the environment (``KNEE_DATABASE_URL``, ``KNEE_PORT``, ...) or ``.env``."""

    model_config = SettingsConfigDict(env_prefix="KNEE_", env_file=".env", extra="ignore")

    data_dir: Path = Field(default=Path("data"), description="Folder for the SQLite file and uploads.")
    database_url: str = Field(
        default="",
        description="SQLAlchemy URL; empty means sqlite:///<data_dir>/kneetrack.db. PostgreSQL works too.",
    )
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    default_source: Literal["simulator", "none"] = Field(
        default="simulator",
        description="'simulator' creates and starts one demo simulated session at start-up.",
    )
    demo_exercise: str = "squats"
    worker_processes: int = Field(
        default=2,
        ge=0,
        le=64,
        description="Pipeline host processes; 0 runs the pipelines in one thread of the server process.",
    )
    migrate_on_start: bool = True
    frontend_dir: Path = Path("frontend")
    viewer_queue_len: int = Field(default=64, ge=1, description="Messages buffered per WebSocket viewer.")
    viewer_stall_close_s: float = Field(
        default=30.0,
        gt=0,
        description="A viewer whose queue keeps dropping (never catches up) this long is closed with 4408.",
    )
    log_level: str = "info"

    # --- accounts and limits ---
    admin_user: str = Field(
        default="admin", min_length=1, max_length=64, description="Name of the first admin (KNEE_ADMIN_USER)."
    )
    admin_password: SecretStr | None = Field(
        default=None,
        description="Password of the first admin (KNEE_ADMIN_PASSWORD); unset: a random one, printed once.",
    )
    token_ttl_s: int = Field(default=12 * 3600, ge=60, description="Lifetime of a login token, s.")
    cookie_secure: Literal["auto", "always", "never"] = Field(
        default="auto",
        description="Secure cookies: 'auto' when the request came over https (or via a TLS proxy).",
    )
    login_window_s: float = Field(default=60.0, gt=0, description="Window of the login rate limit, s.")
    login_max_failures_user: int = Field(
        default=5, ge=1, description="Failed logins per username per window."
    )
    login_max_failures_ip: int = Field(default=20, ge=1, description="Failed logins per client per window.")
    max_body_bytes: int = Field(default=1 << 20, ge=1024, description="Largest JSON request body, bytes.")
    max_upload_bytes: int = Field(default=256 << 20, ge=1024, description="Largest recording upload, bytes.")
    max_upload_rows: int = Field(default=2_000_000, ge=1, description="Most data rows in one upload.")

    @model_validator(mode="after")
    def _default_database_url(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{(self.data_dir / 'kneetrack.db').as_posix()}"
        return self

    @property
    def upload_dir(self) -> Path:
        return self.data_dir / "uploads"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings (tests build their own ``Settings`` and pass it to ``create_app``)."""
    return Settings()
