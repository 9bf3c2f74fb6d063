# docker compose up --build: the API on http://127.0.0.1:8000 with jobs kept in a named volume.
#
# A render cluster and a shared job store (one image serves every role):
#   RENDER_EXECUTOR=dask RENDER_DATABASE_URL=postgresql://render:render@postgres/render \
#     docker compose --profile cluster up --build --scale worker=4
# scheduler: `dask scheduler`; worker: `dask worker --nthreads 1` with the render preload (one
# render at a time per process, kernels loaded before it joins); postgres: the job store.
services:
  api:
    build: .
    image: render-service:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      RENDER_WORKERS: "2"
      RENDER_DATA_DIR: /data
      RENDER_API_KEYS: "${RENDER_API_KEYS:-}"
      RENDER_ADMIN_KEYS: "${RENDER_ADMIN_KEYS:-}"
      RENDER_METRICS_KEY: "${RENDER_METRICS_KEY:-}"
      RENDER_DATABASE_URL: "${RENDER_DATABASE_URL:-}"  # empty: SQLite in the volume
      RENDER_EXECUTOR: "${RENDER_EXECUTOR:-local}"  # dask: renders on the worker service
      RENDER_DASK_SCHEDULER: "tcp://scheduler:8786"
      RENDER_CORS_ORIGINS: "${RENDER_CORS_ORIGINS:-}"
      RENDER_RENDER_SECONDS: "120"
      RENDER_QUEUE_LENGTH: "16"
    volumes:
      - render-data:/data
    restart: unless-stopped
    stop_grace_period: 30s
    healthcheck:
      test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
      interval: 30s
      timeout: 5s
      start_period: 30s
      retries: 3

  scheduler:
    image: render-service:latest
    profiles: ["cluster"]
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 8786), 4)"]
      interval: 30s
      timeout: 5s
      retries: 3

  worker:
    image: render-service:latest
    profiles: ["cluster"]
    command:
      - dask
      - worker
      - tcp://scheduler:8786
      - --nthreads
      - "1"
      - --no-dashboard
      - --preload
      - service.workers.dask_preload
    environment:
      RENDER_RENDER_THREADS: "1"  # the kernel threads of its one render
      RENDER_DATA_DIR: /data
    volumes:
      - render-data:/data  # job outputs are written here, read by the API
    depends_on: [scheduler]
    restart: unless-stopped
    healthcheck:
      disable: true

  postgres:
    image: postgres:15-bookworm
    profiles: ["cluster"]
    environment:
      POSTGRES_USER: render
      POSTGRES_PASSWORD: render
      POSTGRES_DB: render
    volumes:
      - render-db:/var/lib/postgresql/data
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "render"]
      interval: 10s
      timeout: 5s
      retries: 5

volumes:
  render-data: {}
  render-db: {}
