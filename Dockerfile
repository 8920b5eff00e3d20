# One image recipe for every service; EXTRAS picks what a container installs (see pyproject.toml extras).
#   docker build --build-arg EXTRAS=robot_sim -t ew2d-robot-sim .
# torch is pinned to 2.13.0; on x86_64 PyPI serves a CUDA build. For a CPU-only image pass a CPU wheel index of
# your choice as PIP_EXTRA_INDEX_URL.
FROM python:3.11-slim
ARG EXTRAS=""
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
# headless rendering for robot_sim: EGL through Mesa (llvmpipe), OSMesa as the fallback
RUN apt-get update && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri \
    libosmesa6 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY services ./services
COPY training ./training
COPY robot_runtime ./robot_runtime
COPY robot_model ./robot_model
# the shipped GeoFormer model (the alignment service's default); a pip install has no models/ beside the package
COPY models ./models
ENV EW2D_ALIGN_MODEL_DIR=/app/models
# and the shipped policy (the inference service's default when the file exists; "none" serves a fresh model)
ENV EW2D_INFER_CHECKPOINT=/app/models/policy-default.safetensors
RUN pip install ${PIP_EXTRA_INDEX_URL:+--extra-index-url "$PIP_EXTRA_INDEX_URL"} ".${EXTRAS:+[$EXTRAS]}"
