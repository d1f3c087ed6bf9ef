"""``python -m app`` (what ``make run`` calls): serve ``app.main:app`` on the configured host and port."""

from __future__ import annotations

import logging

import uvicorn

from app.core.config import UVICORN_OPTIONS, get_settings


def main() -> None:
    settings = get_settings()
    logging.basicConfig(level=settings.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    uvicorn.run(
        "app.main:app",
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        **UVICORN_OPTIONS,
    )


if __name__ == "__main__":
    main()
