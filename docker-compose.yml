# `docker compose up` runs KneeTrack with the simulated demo session, no sensor needed.
# With a serial bridge on /dev/ttyUSB0: docker compose -f docker-compose.yml -f docker-compose.serial.yml up
services:
  kneetrack:
    build: .
    image: kneetrack:latest
    restart: unless-stopped
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      KNEE_DEFAULT_SOURCE: simulator
      KNEE_DATA_DIR: /data
    volumes:
      - kneetrack-data:/data
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"
      interval: 15s
      timeout: 5s
      start_period: 30s
      retries: 3

volumes:
  kneetrack-data:
