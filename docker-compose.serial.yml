# Override: pass the USB serial bridge into the container. Use together with docker-compose.yml:
#   docker compose -f docker-compose.yml -f docker-compose.serial.yml up
# then create a session with {"source": {"kind": "serial", "url": "/dev/ttyUSB0"}}.
services:
  kneetrack:
    devices:
      - "/dev/ttyUSB0:/dev/ttyUSB0"
    group_add:
      - dialout
