# One image recipe for every service; EXTRAS picks what a container installs (see pyproject.toml extras).
#   docker build --build-arg EXTRAS=robot_sim -t ew2d-robot-sim .
# Build arguments (docs/compose.md):
#   BASE_IMAGE           a Debian-based image with python3 >= 3.11 (default python:3.11-slim; scripts/compose_check.sh
#                        builds ew2d-base:bookworm from Debian's packages where no registry can be reached)
#   EXTRAS               the service's extra: robot_sim | inference | alignment | teleop | "" (the router)
#   EXTRA_CA_CERT        a PEM bundle in the build context under docker/certs/ (e.g. docker/certs/extra-ca.pem):
#                        trusted by pip during the build and by requests at run time (TLS-inspecting proxies)
#   PIP_EXTRA_INDEX_URL  another package index, e.g. a CPU-only torch index
# Wheels put into docker/wheels/ are offered to pip (--find-links) and removed after the install: a CPU torch wheel
# there keeps the CUDA build out. Works with the classic builder (docker-compose 1.29) and BuildKit alike.
ARG BASE_IMAGE=python:3.11-slim

# ---- code: the packages and the shipped models, the same in every image (built and stored once)
FROM ${BASE_IMAGE} AS code
COPY . /src
RUN mkdir /app && cd /src && cp -a pyproject.toml README.md shared services training robot_runtime robot_model \
    models /app/

# ---- the service image. The classic builder copies the whole file system for every step (with the vfs storage
# driver, a full copy on disk), so the settings come first and each image adds only two layers of its own.
FROM ${BASE_IMAGE}
ARG EXTRA_CA_CERT=""
# PIP_CERT / REQUESTS_CA_BUNDLE are set only when EXTRA_CA_CERT is given (empty otherwise: unset for pip and
# requests). The shipped GeoFormer model is the alignment service's default, the shipped policy the inference
# service's ("none" serves a fresh model). The code runs from /app (PYTHONPATH), not installed.
ENV PIP_CERT=${EXTRA_CA_CERT:+/etc/ew2d/ca-bundle.pem} \
    REQUESTS_CA_BUNDLE=${EXTRA_CA_CERT:+/etc/ew2d/ca-bundle.pem} \
    PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    MUJOCO_GL=egl PYOPENGL_PLATFORM=egl \
    PATH=/opt/venv/bin:$PATH PYTHONPATH=/app \
    EW2D_ALIGN_MODEL_DIR=/app/models \
    EW2D_INFER_CHECKPOINT=/app/models/policy-default.safetensors
WORKDIR /app
CMD ["python", "-m", "shared.bus", "--listen", "tcp/0.0.0.0:7447"]
# system libraries (OpenMP for pinocchio; headless rendering for robot_sim: EGL through Mesa llvmpipe, OSMesa as the
# fallback where the distribution still has it) and the extra CA: the same layer in every image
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
    osmesa=""; apt-cache show libosmesa6 > /dev/null 2>&1 && osmesa=libosmesa6; \
    apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libglib2.0-0 libgomp1 $osmesa; \
    python3 -c "import ensurepip" 2> /dev/null || apt-get install -y --no-install-recommends python3-venv; \
    apt-get clean; rm -rf /var/lib/apt/lists/*
# set only when EXTRA_CA_CERT is given (empty otherwise, which pip and requests treat as unset)
# a virtual environment with the service's extra, read from pyproject.toml alone (a code change does not re-run
# pip). A venv works the same on python:3.11-slim and on Debian's python3, whose system pip refuses to install
# without --break-system-packages. The wheels of docker/wheels/ are removed after the install.
ARG EXTRAS=""
ARG PIP_EXTRA_INDEX_URL=""
COPY pyproject.toml docker/requirements.py /tmp/ew2d/
COPY docker/wheels/ /tmp/ew2d/wheels/
RUN set -eu; \
    python3 /tmp/ew2d/requirements.py /tmp/ew2d/pyproject.toml "$EXTRAS" > /tmp/ew2d/requirements.txt; \
    python3 -m venv /opt/venv; \
    /opt/venv/bin/pip install --find-links /tmp/ew2d/wheels \
        ${PIP_EXTRA_INDEX_URL:+--extra-index-url "$PIP_EXTRA_INDEX_URL"} -r /tmp/ew2d/requirements.txt; \
    if /opt/venv/bin/pip list 2> /dev/null | grep -qi "^nvidia-"; then \
      echo "note: CUDA wheels came in (put a CPU torch wheel in docker/wheels/ or pass PIP_EXTRA_INDEX_URL)" >&2; \
    fi; \
    rm -rf /tmp/ew2d
COPY --from=code /app /app
