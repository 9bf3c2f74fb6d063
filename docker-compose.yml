# docker compose up --build: the API on http://127.0.0.1:8000 with jobs kept in a named volume.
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

volumes:
  render-data: {}
