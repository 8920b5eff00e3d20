# One image recipe for every service; EXTRAS picks what a container installs (see pyproject.toml extras).
#   docker build --build-arg EXTRAS=robot_sim -t ew2d-robot-sim .
# Build arguments (docs/compose.md):
#   BASE_IMAGE           a Debian-based image with python3 >= 3.11 (default python:3.11-slim; scripts/compose_check.sh
#                        builds ew2d-base:bookworm from Debian's packages where no registry can be reached)
#   EXTRAS               the service's extra: robot_sim | inference | alignment | teleop | "" (the router)
#   EXTRA_CA_CERT        a PEM bundle in the build context under docker/certs/ (e.g. docker/certs/extra-ca.pem):
#                        trusted by pip during the build and by requests at run time (TLS-inspecting proxies)
#   PIP_EXTRA_INDEX_URL  another package index, e.g. a CPU-only torch index
# Wheels put into docker/wheels/ are offered to pip (--find-links) in the build stage only: a CPU torch wheel
# there keeps the CUDA build out. Works with the classic builder (docker-compose 1.29) and BuildKit alike.
ARG BASE_IMAGE=python:3.11-slim

# ---- base: system libraries (headless rendering for robot_sim: EGL through Mesa llvmpipe, OSMesa as the
# fallback) and the extra CA; shared by every image, so it is built and stored once
FROM ${BASE_IMAGE} AS base
ARG EXTRA_CA_CERT=""
COPY docker/certs/ /tmp/ew2d-certs/
RUN set -eu; \
    if [ -n "$EXTRA_CA_CERT" ]; then \
      src="/tmp/ew2d-certs/${EXTRA_CA_CERT#docker/certs/}"; \
      [ -f "$src" ] || { echo "EXTRA_CA_CERT: $EXTRA_CA_CERT is not a file under docker/certs/" >&2; exit 1; }; \
      grep -q "BEGIN CERTIFICATE" "$src" || { echo "EXTRA_CA_CERT: $EXTRA_CA_CERT holds no PEM certificate" >&2; exit 1; }; \
      mkdir -p /etc/ew2d; cat /etc/ssl/certs/ca-certificates.crt "$src" > /etc/ew2d/ca-bundle.pem; \
    fi; \
    rm -rf /tmp/ew2d-certs; \
    export DEBIAN_FRONTEND=noninteractive; \
    apt-get update; \
    apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 libglib2.0-0; \
    python3 -c "import ensurepip" 2> /dev/null || apt-get install -y --no-install-recommends python3-venv; \
    apt-get clean; rm -rf /var/lib/apt/lists/*
# set only when EXTRA_CA_CERT is given (empty otherwise, which pip and requests treat as unset)
ENV PIP_CERT=${EXTRA_CA_CERT:+/etc/ew2d/ca-bundle.pem} \
    REQUESTS_CA_BUNDLE=${EXTRA_CA_CERT:+/etc/ew2d/ca-bundle.pem} \
    PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    MUJOCO_GL=egl PYOPENGL_PLATFORM=egl

# ---- deps: a virtual environment with the service's extra (a venv works the same on python:3.11-slim and on
# Debian's python3, whose system pip refuses to install without --break-system-packages). Read from pyproject.toml
# alone, so a code change does not re-run pip; the wheels of docker/wheels/ stay in this stage.
FROM base AS deps
COPY pyproject.toml docker/requirements.py /tmp/ew2d/
COPY docker/wheels/ /tmp/ew2d/wheels/
ARG EXTRAS=""
ARG PIP_EXTRA_INDEX_URL=""
RUN set -eu; \
    python3 /tmp/ew2d/requirements.py /tmp/ew2d/pyproject.toml "$EXTRAS" > /tmp/ew2d/requirements.txt; \
    python3 -m venv /opt/venv; \
    /opt/venv/bin/pip install --find-links /tmp/ew2d/wheels \
        ${PIP_EXTRA_INDEX_URL:+--extra-index-url "$PIP_EXTRA_INDEX_URL"} -r /tmp/ew2d/requirements.txt; \
    if /opt/venv/bin/pip list 2> /dev/null | grep -qi "^nvidia-"; then \
      echo "note: CUDA wheels came in (put a CPU torch wheel in docker/wheels/ or pass PIP_EXTRA_INDEX_URL)" >&2; \
    fi

# ---- code: the packages and the shipped models, the same in every image (built and stored once)
FROM base AS code
COPY . /src
RUN mkdir /app && cd /src && cp -a pyproject.toml README.md shared services training robot_runtime robot_model \
    models /app/

# ---- the service image: base + its venv + the code (run from /app, not installed: PYTHONPATH)
FROM base
COPY --from=deps /opt/venv /opt/venv
COPY --from=code /app /app
WORKDIR /app
# the shipped GeoFormer model (the alignment service's default) and policy (the inference service's default;
# "none" serves a fresh model)
ENV PATH=/opt/venv/bin:$PATH PYTHONPATH=/app \
    EW2D_ALIGN_MODEL_DIR=/app/models \
    EW2D_INFER_CHECKPOINT=/app/models/policy-default.safetensors
CMD ["python", "-m", "shared.bus", "--listen", "tcp/0.0.0.0:7447"]
