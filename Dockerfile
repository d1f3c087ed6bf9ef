# KneeTrack server: migrations, then uvicorn on 0.0.0.0:8000 (publish it on 127.0.0.1 only, see compose).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    KNEE_HOST=0.0.0.0 \
    KNEE_PORT=8000 \
    KNEE_DATA_DIR=/data \
    NUMBA_CACHE_DIR=/opt/kneetrack/numba

WORKDIR /srv/kneetrack
COPY pyproject.toml README.md ./
COPY pipeline ./pipeline
COPY app ./app
COPY alembic ./alembic
COPY alembic.ini ./
COPY frontend ./frontend
# the numba kernels are compiled into the image (else every new container compiles them for ~45 s)
RUN pip install . && python -m pipeline warmup && chmod -R a+rX /opt/kneetrack && mkdir -p /data && useradd --system --uid 1000 --home /srv/kneetrack knee \
    && chown knee /data && usermod -a -G dialout knee
USER knee
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"
CMD ["sh", "-c", "alembic upgrade head && exec python -m app"]
