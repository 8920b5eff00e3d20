# The containerised loop: a zenoh router plus the services, all in client mode on the router (docs/compose.md).
#   docker compose up --build                          the loop on compose's bridge network (ports on 127.0.0.1)
#   docker compose --profile host up --build router-host robot_sim-host inference-host alignment-host \
#       expert-host teleop-host                        the same loop on the host's network (engines without a bridge)
#   bash scripts/compose_check.sh                      builds, brings the host profile up, checks it, tears it down
# The same loop without docker: scripts/loop.sh (README). Every service serves HTTP before the router answers and
# joins the bus in the background, so start order does not matter (depends_on only orders the start). Configuration
# is the services' own environment variables (EW2D_ROBOT_*, EW2D_INFER_*, EW2D_ALIGN_*, EW2D_TELEOP_*, EW2D_ZENOH_*);
# the ${...} below are read from your shell (or .env) when compose starts. Written for `docker compose` (v2) and
# Debian's docker-compose 1.29 alike: no `version:` key, no keys newer than 1.29 knows.

x-build-args: &build-args  # Dockerfile build arguments, from your shell
  BASE_IMAGE: ${EW2D_BASE_IMAGE:-python:3.11-slim}
  EXTRA_CA_CERT: ${EW2D_EXTRA_CA_CERT:-}  # e.g. docker/certs/extra-ca.pem behind a TLS-inspecting proxy
  PIP_EXTRA_INDEX_URL: ${EW2D_PIP_EXTRA_INDEX_URL:-}

# one image per extra (EXTRAS): the router and the pki job have only the shared contract's dependencies
x-core: &core
  image: ew2d-core:latest
  build: {context: ., args: {<<: *build-args, EXTRAS: ""}}
x-robot_sim: &robot_sim-image
  image: ew2d-robot-sim:latest
  build: {context: ., args: {<<: *build-args, EXTRAS: robot_sim}}
x-inference: &inference-image
  image: ew2d-inference:latest
  build: {context: ., args: {<<: *build-args, EXTRAS: inference}}
x-alignment: &alignment-image
  image: ew2d-alignment:latest
  build: {context: ., args: {<<: *build-args, EXTRAS: alignment}}
x-teleop: &teleop-image
  image: ew2d-teleop:latest
  build: {context: ., args: {<<: *build-args, EXTRAS: teleop}}

x-health: &health {interval: 10s, timeout: 8s, retries: 3, start_period: 120s}

x-bus: &bus
  EW2D_ZENOH_MODE: client
  EW2D_ZENOH_CONNECT: tcp/router:7447
  EW2D_ZENOH_MULTICAST: "false"

# the robot renders at the resolution the shipped policy (models/policy-default.safetensors) was trained at
x-robot-env: &robot-env
  EW2D_ROBOT_ROBOT_ID: robot0
  EW2D_ROBOT_TASK: ${EW2D_ROBOT_TASK:-open_box}
  EW2D_ROBOT_IMAGE_HEIGHT: "96"
  EW2D_ROBOT_IMAGE_WIDTH: "128"
# runtime checkpoint swaps (POST /v1/checkpoint, only with EW2D_INFER_API_KEY) are confined to the runs volume
x-infer-env: &infer-env
  EW2D_INFER_CHECKPOINT_ROOT: /app/runs
# teleop's synthetic operator (as services.launcher runs it): episode 0 of the expert store, replayed as a tracked
# person; it previews, and takes over on POST http://127.0.0.1:8030/v1/takeover. EW2D_TELEOP_SOURCE=bridge for
# headset apps (ws://127.0.0.1:8030/v1/teleop/ws), zenoh for OperatorInput on the bus.
x-teleop-env: &teleop-env
  EW2D_TELEOP_ROBOT_ID: robot0
  EW2D_TELEOP_SOURCE: ${EW2D_TELEOP_SOURCE:-synthetic}
  EW2D_TELEOP_EXPERT_STORE: /app/data/expert
# the expert job: one scripted expert episode (services.robot_sim.expert) into the data volume, once
x-expert: &expert
  <<: *robot_sim-image
  restart: "no"
  environment: {EW2D_TELEOP_EXPERT_STORE: /app/data/expert, EW2D_EXPERT_TASK: "${EW2D_ROBOT_TASK:-open_box}"}
  volumes: ["data:/app/data"]
  command:
    - python
    - -c
    - |
      import os
      from services.robot_sim.config import SimConfig
      from services.robot_sim.expert import run_expert_episode
      from shared.episodes import EpisodeStore
      path, task = os.environ["EW2D_TELEOP_EXPERT_STORE"], os.environ["EW2D_EXPERT_TASK"]
      try:
          n = len(EpisodeStore(path, create=False))
      except (OSError, ValueError):
          n = 0
      if n:
          print(f"expert store {path}: {n} episode(s), kept")
      else:
          r = run_expert_episode(SimConfig(task=task, render=False), 1, store=EpisodeStore(path), stop_on_success=True)
          print(f"expert store {path}: one {task} episode, {r['steps']} steps, success {r['success']}")

x-runs: &runs "${EW2D_RUNS_DIR:-./runs}:/app/runs:ro"  # checkpoints (training writes runs/ on the host)

services:
  router:
    <<: *core
    command: python -m shared.bus --listen tcp/0.0.0.0:7447
    restart: unless-stopped
    ports: ["127.0.0.1:7447:7447"]
    # a zenoh client session opened through the router (EW2D_ZENOH_CONNECT's default, tcp/127.0.0.1:7447)
    healthcheck: {<<: *health, test: [CMD, python, -c, "from shared.bus import open_session; open_session().close()"]}

  robot_sim:
    <<: *robot_sim-image
    command: python -m services.robot_sim --host 0.0.0.0 --port 8020
    restart: unless-stopped
    environment: {<<: [*bus, *robot-env]}
    ports: ["127.0.0.1:8020:8020"]
    cap_add: [SYS_NICE]  # real-time priority for the 30 Hz control thread (falls back with a warning without it)
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8020/healthz', timeout=5)"]}
    depends_on: [router]

  inference:
    <<: *inference-image
    command: python -m services.inference --host 0.0.0.0 --port 8000
    restart: unless-stopped
    environment: {<<: [*bus, *infer-env]}
    ports: ["127.0.0.1:8000:8000", "127.0.0.1:8001:8001"]  # HTTP, openpi websocket
    volumes: [*runs]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/healthz', timeout=5)"]}
    depends_on: [router]

  alignment:
    <<: *alignment-image
    command: python -m services.alignment --host 0.0.0.0 --port 8010
    restart: unless-stopped
    environment: {<<: *bus}
    ports: ["127.0.0.1:8010:8010"]
    volumes: [*runs]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8010/healthz', timeout=5)"]}
    depends_on: [router]

  expert:
    <<: *expert

  teleop:
    <<: *teleop-image
    command: python -m services.teleop --host 0.0.0.0 --port 8030
    restart: unless-stopped
    environment: {<<: [*bus, *teleop-env]}
    ports: ["127.0.0.1:8030:8030"]
    volumes: ["data:/app/data:ro"]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8030/healthz', timeout=5)"]}
    depends_on: {router: {condition: service_started}, expert: {condition: service_completed_successfully}}

  # ---------------------------------------------------------------------------------------------------------------
  # profile "host": the same services on the host's network (network_mode: host), for engines without a bridge
  # (dockerd --bridge=none) or to reach the bus from host processes. Everything binds 127.0.0.1; the ports come from
  # your shell (defaults as in the bridge setup above). Name the services, or the bridge ones start too:
  #   docker compose --profile host up --build router-host robot_sim-host inference-host alignment-host \
  #       expert-host teleop-host
  router-host:
    <<: *core
    profiles: [host]
    network_mode: host
    command: python -m shared.bus --listen tcp/127.0.0.1:${EW2D_ROUTER_PORT:-7447}
    restart: unless-stopped
    environment: {EW2D_ZENOH_CONNECT: "tcp/127.0.0.1:${EW2D_ROUTER_PORT:-7447}"}  # read by the healthcheck only
    healthcheck: {<<: *health, test: [CMD, python, -c, "from shared.bus import open_session; open_session().close()"]}

  robot_sim-host:
    <<: *robot_sim-image
    profiles: [host]
    network_mode: host
    command: python -m services.robot_sim --host 127.0.0.1 --port ${EW2D_ROBOT_PORT:-8020}
    restart: unless-stopped
    environment: {<<: [*bus, *robot-env], EW2D_ZENOH_CONNECT: "tcp/127.0.0.1:${EW2D_ROUTER_PORT:-7447}"}
    cap_add: [SYS_NICE]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:${EW2D_ROBOT_PORT:-8020}/healthz', timeout=5)"]}
    depends_on: [router-host]

  inference-host:
    <<: *inference-image
    profiles: [host]
    network_mode: host
    command: python -m services.inference --host 127.0.0.1 --port ${EW2D_INFER_PORT:-8000}  # websocket: port + 1
    restart: unless-stopped
    environment: {<<: [*bus, *infer-env], EW2D_ZENOH_CONNECT: "tcp/127.0.0.1:${EW2D_ROUTER_PORT:-7447}"}
    volumes: [*runs]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:${EW2D_INFER_PORT:-8000}/healthz', timeout=5)"]}
    depends_on: [router-host]

  alignment-host:
    <<: *alignment-image
    profiles: [host]
    network_mode: host
    command: python -m services.alignment --host 127.0.0.1 --port ${EW2D_ALIGN_PORT:-8010}
    restart: unless-stopped
    environment: {<<: *bus, EW2D_ZENOH_CONNECT: "tcp/127.0.0.1:${EW2D_ROUTER_PORT:-7447}"}
    volumes: [*runs]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:${EW2D_ALIGN_PORT:-8010}/healthz', timeout=5)"]}
    depends_on: [router-host]

  expert-host:
    <<: *expert
    profiles: [host]
    network_mode: host

  teleop-host:
    <<: *teleop-image
    profiles: [host]
    network_mode: host
    command: python -m services.teleop --host 127.0.0.1 --port ${EW2D_TELEOP_PORT:-8030}
    restart: unless-stopped
    environment: {<<: [*bus, *teleop-env], EW2D_ZENOH_CONNECT: "tcp/127.0.0.1:${EW2D_ROUTER_PORT:-7447}"}
    volumes: ["data:/app/data:ro"]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:${EW2D_TELEOP_PORT:-8030}/healthz', timeout=5)"]}
    depends_on: {router-host: {condition: service_started}, expert-host: {condition: service_completed_successfully}}

  # ---------------------------------------------------------------------------------------------------------------
  # profile "mesh": beyond one machine. router-b stands for a router on a second host: it joins the main router
  # (--connect), and robot1 is a robot_sim of that host, a client of router-b only. Services on either side see each
  # other as on one bus (chunks for robot1 come from the inference service above). On real hosts, give router-b
  # --connect tcp/<host-a>:7447 and publish 7447 on host A; nothing else changes.
  #   docker compose --profile mesh up --build
  router-b:
    <<: *core
    profiles: [mesh]
    restart: unless-stopped
    command: python -m shared.bus --listen tcp/0.0.0.0:7447 --connect tcp/router:7447
    ports: ["127.0.0.1:7457:7447"]
    healthcheck: {<<: *health, test: [CMD, python, -c, "from shared.bus import open_session; open_session().close()"]}
    depends_on: [router]

  robot1:
    <<: *robot_sim-image
    profiles: [mesh]
    restart: unless-stopped
    command: python -m services.robot_sim --host 0.0.0.0 --port 8020
    environment: {EW2D_ZENOH_MODE: client, EW2D_ZENOH_CONNECT: "tcp/router-b:7447", EW2D_ZENOH_MULTICAST: "false",
                  EW2D_ROBOT_ROBOT_ID: robot1}
    ports: ["127.0.0.1:8021:8020"]
    cap_add: [SYS_NICE]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8020/healthz', timeout=5)"]}
    depends_on: [router-b]

  # ---------------------------------------------------------------------------------------------------------------
  # profile "secure": mutual TLS on the bus and the router's access control list (shared.bus.security). pki makes a
  # CA and one certificate per service into the pki volume at first start (no private key is committed; to use
  # your own PKI, fill the volume instead). router-secure accepts only tls/ sessions with a certificate of that CA
  # and lets only teleop and inference drive robots (commands, chunks, takeover, episode resets), only robot0
  # publish observations and status. The HTTP API keys come from your shell (EW2D_ROBOT_API_KEY,
  # EW2D_INFER_API_KEY, EW2D_TELEOP_API_KEY). Start the secure stack alone by naming its services:
  #   docker compose --profile secure up --build router-secure robot_sim-secure inference-secure teleop-secure
  pki:
    <<: *core
    profiles: [secure]
    restart: "no"  # a one-shot job
    volumes: ["pki:/pki"]
    command:
      - sh
      - -ec
      - |
        cd /pki
        [ -f ca.pem ] || openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 365 \
          -keyout ca.key -out ca.pem -subj /CN=ew2d-bus-ca
        for cn in router-secure robot0 inference teleop alignment; do
          [ -f $$cn.pem ] && continue
          printf "subjectAltName=DNS:$$cn,DNS:localhost\nextendedKeyUsage=serverAuth,clientAuth\n" > $$cn.ext
          openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout $$cn.key -out $$cn.csr -subj /CN=$$cn
          openssl x509 -req -in $$cn.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 365 -out $$cn.pem -extfile $$cn.ext
        done

  router-secure:
    <<: *core
    profiles: [secure]
    restart: unless-stopped
    command: python -m shared.bus --listen tls/0.0.0.0:7447
    environment:
      EW2D_ZENOH_TLS_ROOT_CA: /pki/ca.pem
      EW2D_ZENOH_TLS_CERTIFICATE: /pki/router-secure.pem
      EW2D_ZENOH_TLS_PRIVATE_KEY: /pki/router-secure.key
      EW2D_ZENOH_TLS_MTLS: "true"
      EW2D_ZENOH_ACL_DRIVERS: teleop,inference
      EW2D_ZENOH_ACL_ROBOTS: robot0
    volumes: ["pki:/pki:ro"]
    ports: ["127.0.0.1:7448:7447"]
    # a TCP connect (a zenoh session here needs a client certificate, which the router keeps to itself)
    healthcheck: {<<: *health, test: [CMD, python, -c, "import socket; socket.create_connection(('127.0.0.1', 7447), 5).close()"]}
    depends_on: {pki: {condition: service_completed_successfully}}

  robot_sim-secure:
    <<: *robot_sim-image
    profiles: [secure]
    restart: unless-stopped
    command: python -m services.robot_sim --host 0.0.0.0 --port 8020
    environment:
      <<: &tls-client {EW2D_ZENOH_MODE: client, EW2D_ZENOH_CONNECT: "tls/router-secure:7447",
                       EW2D_ZENOH_MULTICAST: "false", EW2D_ZENOH_TLS_ROOT_CA: /pki/ca.pem, EW2D_ZENOH_TLS_MTLS: "true"}
      EW2D_ZENOH_TLS_CERTIFICATE: /pki/robot0.pem
      EW2D_ZENOH_TLS_PRIVATE_KEY: /pki/robot0.key
      EW2D_ROBOT_ROBOT_ID: robot0
      EW2D_ROBOT_API_KEY:  # from your shell: the HTTP routes' API key (export it before up)
    volumes: ["pki:/pki:ro"]
    ports: ["127.0.0.1:8120:8020"]
    cap_add: [SYS_NICE]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8020/healthz', timeout=5)"]}
    depends_on: [router-secure]

  inference-secure:
    <<: *inference-image
    profiles: [secure]
    restart: unless-stopped
    command: python -m services.inference --host 0.0.0.0 --port 8000
    environment:
      <<: *tls-client
      EW2D_ZENOH_TLS_CERTIFICATE: /pki/inference.pem
      EW2D_ZENOH_TLS_PRIVATE_KEY: /pki/inference.key
      EW2D_INFER_API_KEY:  # from your shell: the HTTP routes' API key (export it before up)
    volumes: ["pki:/pki:ro", "./runs:/app/runs"]
    ports: ["127.0.0.1:8100:8000", "127.0.0.1:8101:8001"]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/healthz', timeout=5)"]}
    depends_on: [router-secure]

  teleop-secure:
    <<: *teleop-image
    profiles: [secure]
    restart: unless-stopped
    command: python -m services.teleop --host 0.0.0.0 --port 8030
    environment:
      <<: *tls-client
      EW2D_ZENOH_TLS_CERTIFICATE: /pki/teleop.pem
      EW2D_ZENOH_TLS_PRIVATE_KEY: /pki/teleop.key
      EW2D_TELEOP_ROBOT_ID: robot0
      EW2D_TELEOP_SOURCE: bridge
      EW2D_TELEOP_API_KEY:  # from your shell: the HTTP routes' API key (export it before up)
    volumes: ["pki:/pki:ro"]
    ports: ["127.0.0.1:8130:8030"]
    healthcheck: {<<: *health, test: [CMD, python, -c, "import urllib.request as u; u.urlopen('http://127.0.0.1:8030/healthz', timeout=5)"]}
    depends_on: [router-secure]

volumes:
  data:  # the expert store (teleop's synthetic operator)
  pki:
