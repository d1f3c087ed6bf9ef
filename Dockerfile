# KneeTrack server: migrations run at start-up (KNEE_MIGRATE_ON_START), then uvicorn.
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    KNEE_HOST=0.0.0.0 \
    KNEE_PORT=8000 \
    KNEE_DATA_DIR=/data \
    KNEE_DATABASE_URL=sqlite:////data/kneetrack.db

WORKDIR /srv/kneetrack
COPY pyproject.toml README.md LICENSE alembic.ini ./
COPY pipeline ./pipeline
COPY app ./app
COPY alembic ./alembic
COPY frontend ./frontend
RUN pip install . && mkdir -p /data

EXPOSE 8000
VOLUME ["/data"]
HEALTHCHECK --interval=15s --timeout=3s --start-period=30s --retries=3 \
  CMD python -c "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz').status != 200)"
# alembic upgrade head first (also done at start-up; explicit here so a failed migration stops the container)
CMD ["sh", "-c", "alembic upgrade head && python -m app"]
