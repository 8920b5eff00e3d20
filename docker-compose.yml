# The containerised loop: a zenoh router plus the services, all in client mode on the router.
#   docker compose up --build
# The same loop without docker: scripts/loop.sh (README). Every service serves HTTP before the router answers and
# joins the bus in the background, so start order does not matter (depends_on only orders the start).
x-bus: &bus
  EW2D_ZENOH_MODE: client
  EW2D_ZENOH_CONNECT: tcp/router:7447
  EW2D_ZENOH_MULTICAST: "false"

services:
  router:
    build: {context: ., args: {EXTRAS: ""}}
    command: python -m shared.bus --listen tcp/0.0.0.0:7447
    ports: ["127.0.0.1:7447:7447"]

  robot_sim:
    build: {context: ., args: {EXTRAS: robot_sim}}
    command: python -m services.robot_sim --host 0.0.0.0 --port 8020
    environment: {<<: *bus, EW2D_ROBOT_ROBOT_ID: robot0}
    ports: ["127.0.0.1:8020:8020"]
    cap_add: [SYS_NICE]  # real-time priority for the 30 Hz control thread (falls back with a warning without it)
    depends_on: [router]

  inference:
    build: {context: ., args: {EXTRAS: inference}}
    command: python -m services.inference --host 0.0.0.0 --port 8000
    environment: {<<: *bus}
    ports: ["127.0.0.1:8000:8000", "127.0.0.1:8001:8001"]  # HTTP, openpi websocket
    volumes: ["./runs:/app/runs"]
    depends_on: [router]

  alignment:
    build: {context: ., args: {EXTRAS: alignment}}
    command: python -m services.alignment --host 0.0.0.0 --port 8010
    environment: {<<: *bus}
    ports: ["127.0.0.1:8010:8010"]
    volumes: ["./runs:/app/runs"]
    depends_on: [router]

  teleop:
    build: {context: ., args: {EXTRAS: teleop}}
    command: python -m services.teleop --host 0.0.0.0 --port 8030
    # headset apps connect to ws://127.0.0.1:8030/v1/teleop/ws; EW2D_TELEOP_SOURCE: zenoh for OperatorInput on the bus
    environment: {<<: *bus, EW2D_TELEOP_ROBOT_ID: robot0, EW2D_TELEOP_SOURCE: bridge}
    ports: ["127.0.0.1:8030:8030"]
    depends_on: [router]
