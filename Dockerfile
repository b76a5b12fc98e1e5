# asv-twin service image (CPU only).
#   docker compose up --build          # service + 3 simulated fouling vessels (docker-compose.yml)
#   docker build -t asv-twin . && docker run -p 127.0.0.1:8000:8000 -e ASV_TWIN_ADMIN_TOKEN=... asv-twin
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# torch first, from the CPU index: a bare `torch` from PyPI pulls the CUDA build (GBs of wheels);
# `pip install .` below then finds torch==2.13.0 (+cpu) already satisfied. Its own layer, so that
# code changes do not download it again.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

COPY pyproject.toml README.md ./
COPY twin_core ./twin_core
COPY service ./service
COPY clients ./clients
RUN pip install .

# the shipped policies: service/settings.py looks for them next to the *source* tree, which a
# non-editable install does not have, so name them explicitly
COPY models ./models
ENV ASV_TWIN_WEIGHTS_POLICY=/app/models/weights-disturbances.zip \
    ASV_TWIN_MODEL_POLICY=/app/models/model-drift.zip \
    ASV_TWIN_DATA_DIR=/data \
    ASV_TWIN_HOST=0.0.0.0 \
    ASV_TWIN_PORT=8000

# no root at run time; /data exists (owned by the user) so that a fresh named volume inherits it.
# The NMPC solver runs without CasADi's JIT here (no gcc in the slim image): slower predictions,
# same results. CasADi writes scratch files into the working directory, so run from /data.
RUN useradd --create-home --uid 10001 asv && mkdir -p /data && chown asv:asv /data
USER asv
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=10s --timeout=5s --start-period=60s --retries=5 \
    CMD python -c "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3).status == 200 else 1)"

CMD ["asv-twin", "serve", "--host", "0.0.0.0", "--port", "8000"]
