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
    # rendered at the resolution the shipped policy (models/policy-default.safetensors) was trained at
    environment: {<<: *bus, EW2D_ROBOT_ROBOT_ID: robot0, EW2D_ROBOT_IMAGE_HEIGHT: "96", EW2D_ROBOT_IMAGE_WIDTH: "128"}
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

  # ---------------------------------------------------------------------------------------------------------------
  # profile "mesh": beyond one machine. router-b stands for a router on a second host: it joins the main router
  # (--connect), and robot1 is a robot_sim of that host, a client of router-b only. Services on either side see each
  # other as on one bus (chunks for robot1 come from the inference service above). On real hosts, give router-b
  # --connect tcp/<host-a>:7447 and publish 7447 on host A; nothing else changes.
  #   docker compose --profile mesh up --build
  router-b:
    profiles: [mesh]
    build: {context: ., args: {EXTRAS: ""}}
    command: python -m shared.bus --listen tcp/0.0.0.0:7447 --connect tcp/router:7447
    ports: ["127.0.0.1:7457:7447"]
    depends_on: [router]

  robot1:
    profiles: [mesh]
    build: {context: ., args: {EXTRAS: robot_sim}}
    command: python -m services.robot_sim --host 0.0.0.0 --port 8020
    environment: {EW2D_ZENOH_MODE: client, EW2D_ZENOH_CONNECT: "tcp/router-b:7447", EW2D_ZENOH_MULTICAST: "false",
                  EW2D_ROBOT_ROBOT_ID: robot1}
    ports: ["127.0.0.1:8021:8020"]
    cap_add: [SYS_NICE]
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
    profiles: [secure]
    build: {context: ., args: {EXTRAS: ""}}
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
    profiles: [secure]
    build: {context: ., args: {EXTRAS: ""}}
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
    depends_on: {pki: {condition: service_completed_successfully}}

  robot_sim-secure:
    profiles: [secure]
    build: {context: ., args: {EXTRAS: robot_sim}}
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
    depends_on: [router-secure]

  inference-secure:
    profiles: [secure]
    build: {context: ., args: {EXTRAS: inference}}
    command: python -m services.inference --host 0.0.0.0 --port 8000
    environment:
      <<: *tls-client
      EW2D_ZENOH_TLS_CERTIFICATE: /pki/inference.pem
      EW2D_ZENOH_TLS_PRIVATE_KEY: /pki/inference.key
      EW2D_INFER_API_KEY:  # from your shell: the HTTP routes' API key (export it before up)
    volumes: ["pki:/pki:ro", "./runs:/app/runs"]
    ports: ["127.0.0.1:8100:8000", "127.0.0.1:8101:8001"]
    depends_on: [router-secure]

  teleop-secure:
    profiles: [secure]
    build: {context: ., args: {EXTRAS: teleop}}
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
    depends_on: [router-secure]

volumes:
  pki:
