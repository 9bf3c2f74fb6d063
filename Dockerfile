# The render service: one uvicorn process per container, the worker pool inside it.
# Build: docker build -t render-service .   Run: docker run -p 8000:8000 -v render-data:/data render-service
ARG PYTHON_VERSION=3.11

FROM python:${PYTHON_VERSION}-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
COPY pyproject.toml README.md ./
COPY renderer ./renderer
COPY service ./service
# meshoptimizer (EXT_meshopt_compression) ships only a source distribution: a C++ compiler
# builds it here; the runtime stage copies the venv and needs none.
# hadolint ignore=DL3008
RUN apt-get update && apt-get install -y --no-install-recommends g++ \
    && rm -rf /var/lib/apt/lists/*
# The project's runtime dependencies, as `make install` installs them minus the dev extra.
RUN pip install --no-cache-dir .
# The numba kernels compiled into a cache the image carries (a worker on a CPU of another kind
# recompiles once at start, before it reports ready).
ENV NUMBA_CACHE_DIR=/opt/numba-cache
RUN python -m renderer --compile-kernels

FROM python:${PYTHON_VERSION}-slim-bookworm AS runtime
LABEL org.opencontainers.image.title="render-service" \
      org.opencontainers.image.description="CPU rasterizing render service (glTF, native JSON)"
RUN groupadd --system --gid 10001 render \
    && useradd --system --uid 10001 --gid render --home-dir /app --shell /usr/sbin/nologin render \
    && mkdir -p /app /data \
    && chown render:render /app /data
COPY --from=build /opt/venv /opt/venv
COPY --from=build --chown=render:render /opt/numba-cache /opt/numba-cache
ENV PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/opt/numba-cache \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    RENDER_DATA_DIR=/data \
    RENDER_WORKERS=2
WORKDIR /app
USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
CMD ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
