# The service and a gateway simulator (3 fouling vessels, 20x speed-up, 600 s of vessel time).
#   ASV_TWIN_ADMIN_TOKEN=$(openssl rand -hex 24) docker compose up --build
# The API is published on 127.0.0.1:8000 only; the SQLite store and the Rerun recordings
# (ASV_TWIN_RERUN=save: the fleet's recording, /data/rerun/fleet.rrd) live in the named volume.
# The simulated vessels sail off Trondheim and report their positions as lat/lon.

x-image: &image
  build: .
  image: asv-twin:latest

services:
  service:
    <<: *image
    command: ["asv-twin", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      ASV_TWIN_ADMIN_TOKEN: ${ASV_TWIN_ADMIN_TOKEN:-change-me}
      ASV_TWIN_DATA_DIR: /data
      ASV_TWIN_RERUN: save
    volumes:
      - asv-twin-data:/data
    ports:
      - "127.0.0.1:8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3).status == 200 else 1)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 60s
    restart: unless-stopped

  gateway:
    <<: *image
    command: ["asv-twin", "gateway-sim", "--url", "http://service:8000", "--vessels", "3", "--fouling", "0.3",
              "--speedup", "20", "--duration", "600", "--origin", "63.44,10.38", "--latlon"]
    environment:
      ASV_TWIN_ADMIN_TOKEN: ${ASV_TWIN_ADMIN_TOKEN:-change-me}
    depends_on:
      service:
        condition: service_healthy
    restart: "no"

volumes:
  asv-twin-data:
