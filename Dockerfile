# lanechange bridge image: CPU torch, dependencies in their own layer, runs as a non-root user.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Dependency layer: rebuilt only when pyproject.toml changes. torch comes from the CPU-only
# index first, so the resolver never pulls a multi-GB CUDA build.
COPY pyproject.toml ./
RUN pip install --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0" \
 && python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
 && pip install -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt

# Code layer.
COPY README.md ./
COPY bridge ./bridge
COPY planner ./planner
COPY agent ./agent
COPY mock_sim ./mock_sim
COPY lanechange ./lanechange
RUN pip install --no-deps . \
 && useradd --create-home --uid 10001 lanechange \
 && mkdir -p /results /runs && chown lanechange /results /runs

USER lanechange
WORKDIR /home/lanechange

EXPOSE 4567
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["python", "-c", "import json, sys, urllib.request; sys.exit(0 if json.load(urllib.request.urlopen('http://127.0.0.1:4567/healthz', timeout=2))['status'] == 'ok' else 1)"]

# Inside the container the bridge must listen on all interfaces; docker-compose publishes it on
# the host's loopback only (127.0.0.1:4567:4567).
CMD ["lanechange", "serve", "--host", "0.0.0.0", "--port", "4567"]
