# docker compose up            -> KneeTrack on http://127.0.0.1:8000 with the built-in simulator
# docker compose --profile serial up kneetrack-serial   -> the same, with the sensor bridge on /dev/ttyUSB0
services:
  kneetrack:
    build: .
    image: kneetrack:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      KNEE_DEFAULT_SOURCE: simulator
    volumes:
      - kneetrack-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz').status != 200)"]
      interval: 15s
      timeout: 3s
      retries: 3
      start_period: 30s
    restart: unless-stopped

  kneetrack-serial:
    profiles: ["serial"]
    build: .
    image: kneetrack:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      KNEE_DEFAULT_SOURCE: none
    devices:
      - "/dev/ttyUSB0:/dev/ttyUSB0"
    volumes:
      - kneetrack-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz').status != 200)"]
      interval: 15s
      timeout: 3s
      retries: 3
      start_period: 30s
    restart: unless-stopped

volumes:
  kneetrack-data:
