# Two stateless API replicas behind nginx, one PostgreSQL store, a Ray cluster (a head and a worker)
# that runs both replicas' twin passes, and a gateway simulator (3 fouling vessels, 20x speed-up,
# 600 s of vessel time).
#   export ASV_TWIN_ADMIN_TOKEN=$(openssl rand -hex 24) POSTGRES_PASSWORD=$(openssl rand -hex 24) RAY_AUTH_TOKEN=$(openssl rand -hex 32)
#   docker compose up --build
# RAY_AUTH_TOKEN is the Ray cluster's token (Ray refuses to start a head without one, and every
# node and client must have the head's): compose refuses to start without it, and passes the one
# value to ray-head, ray-worker, api-1 and api-2. Keep it secret; nothing here holds one.
# Only nginx is published, on 127.0.0.1:8000 (HTTP and the WebSocket stream, load-balanced over
# api-1 and api-2, deploy/nginx.conf); the replicas and postgres are reachable on the compose network
# only. The store is PostgreSQL (its data in the named volume postgres-data); the replicas share
# one admin token (the default change-me is for a first try only: set your own) and each has its
# own ASV_TWIN_REPLICA_ID. The password goes into the database URL: keep it URL-safe (hex is).
# postgres reads POSTGRES_* on its first start only (an empty postgres-data): later changes need a new volume.
# The replicas run their passes as actors on the Ray cluster (ASV_TWIN_EXECUTOR=ray; each keeps
# ASV_TWIN_WORKERS of them, one CPU each): ray-head schedules and runs them, ray-worker adds its
# CPUs (docker compose up --scale ray-worker=N adds more). Ray's ports stay on the compose network.
# Rerun is off by default; ASV_TWIN_RERUN=save makes each replica record into its own volume
# (/data/rerun/fleet.rrd in api-1-data, api-2-data). The simulated vessels sail off Trondheim and
# report their positions as lat/lon.

x-image: &image
  build: .
  image: asv-twin:latest

x-ray-token: &ray-token ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN to the Ray cluster token, for example openssl rand -hex 32}

x-ray-environment: &ray-environment
  RAY_AUTH_TOKEN: *ray-token

x-api-environment: &api-environment
  RAY_AUTH_TOKEN: *ray-token
  ASV_TWIN_DATABASE_URL: postgresql+psycopg://${POSTGRES_USER:-asv}:${POSTGRES_PASSWORD:-change-me}@postgres:5432/${POSTGRES_DB:-asv_twin}
  ASV_TWIN_ADMIN_TOKEN: ${ASV_TWIN_ADMIN_TOKEN:-change-me}
  ASV_TWIN_DATA_DIR: /data
  ASV_TWIN_RERUN: ${ASV_TWIN_RERUN:-off}
  ASV_TWIN_EXECUTOR: ray
  ASV_TWIN_RAY_ADDRESS: ray-head:6379
  # uvicorn takes the client's address from nginx's X-Forwarded-For (nginx sets it; the replicas
  # are not published, so only the compose network reaches them)
  FORWARDED_ALLOW_IPS: "*"

x-api: &api
  <<: *image
  command: ["asv-twin", "serve", "--host", "0.0.0.0", "--port", "8000"]
  depends_on:
    postgres:
      condition: service_healthy
    ray-head:
      condition: service_healthy
  healthcheck:
    test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3).status == 200 else 1)"]
    interval: 10s
    timeout: 5s
    retries: 5
    start_period: 60s
  restart: unless-stopped

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: ${POSTGRES_USER:-asv}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-change-me}
      POSTGRES_DB: ${POSTGRES_DB:-asv_twin}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      # over TCP: the image's first-start initialisation runs a server on the Unix socket only,
      # which a socket check would already call ready
      test: ["CMD-SHELL", "pg_isready -h 127.0.0.1 -p 5432 -U \"$${POSTGRES_USER}\" -d \"$${POSTGRES_DB}\""]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 30s
    restart: unless-stopped

  # the Ray head: the cluster's control (GCS on 6379) and CPUs of its own for the passes
  ray-head:
    <<: *image
    command: ["ray", "start", "--head", "--block", "--port", "6379", "--include-dashboard=false", "--disable-usage-stats"]
    environment: *ray-environment
    shm_size: 1gb
    healthcheck:
      test: ["CMD", "ray", "status", "--address", "127.0.0.1:6379"]
      interval: 10s
      timeout: 10s
      retries: 10
      start_period: 30s
    restart: unless-stopped

  # more CPUs for the passes (scale it: docker compose up --scale ray-worker=4)
  ray-worker:
    <<: *image
    command: ["ray", "start", "--address", "ray-head:6379", "--block", "--disable-usage-stats"]
    environment: *ray-environment
    shm_size: 1gb
    depends_on:
      ray-head:
        condition: service_healthy
    restart: unless-stopped

  api-1:
    <<: *api
    environment:
      <<: *api-environment
      ASV_TWIN_REPLICA_ID: api-1
    volumes:
      - api-1-data:/data

  api-2:
    <<: *api
    environment:
      <<: *api-environment
      ASV_TWIN_REPLICA_ID: api-2
    volumes:
      - api-2-data:/data

  nginx:
    image: nginx:1.27
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      api-1:
        condition: service_healthy
      api-2:
        condition: service_healthy
    restart: unless-stopped

  gateway:
    <<: *image
    command: ["asv-twin", "gateway-sim", "--url", "http://nginx:8000", "--vessels", "3", "--fouling", "0.3",
              "--speedup", "20", "--duration", "600", "--origin", "63.44,10.38", "--latlon"]
    environment:
      ASV_TWIN_ADMIN_TOKEN: ${ASV_TWIN_ADMIN_TOKEN:-change-me}
    depends_on:
      nginx:
        condition: service_started
    restart: "no"

volumes:
  postgres-data:
  api-1-data:
  api-2-data:
