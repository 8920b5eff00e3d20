#!/usr/bin/env bash
# The containerised loop, checked with a real Docker engine (docs/compose.md): installs what is missing (docker.io,
# debootstrap, docker-compose), starts dockerd (--iptables=false --bridge=none --storage-driver=vfs) when no engine
# answers, builds a local base image from Debian's packages (ew2d-base:bookworm, kept for the next run), builds the
# service images with this machine's pip CA bundle and local wheels, brings the loop up with the compose "host"
# profile on free ports, checks that chunks flow (robot_sim /v1/status: chunks_accepted rising) and that the HTTP
# APIs answer (inference /healthz, /v1/metadata and a real /v1/act; alignment /healthz and /v1/models; teleop
# healthy with the synthetic operator), prints a PASS/FAIL summary with timings and tears everything down (also on
# failure or Ctrl-C); a dockerd it started is stopped again. Needs root on a Debian-like host.
#   bash scripts/compose_check.sh            images cached from an earlier run are reused
#   bash scripts/compose_check.sh --cold     removes the images (base included) first: the time a first run takes
# Environment: EW2D_BASE_IMAGE (another base: skips debootstrap), EW2D_COMPOSE ("docker compose" or
# "docker-compose"; default: v2 when the docker CLI has it), EW2D_CHECK_TIMEOUT (s per wait, default 300).
set -euo pipefail
cd "$(dirname "$0")/.."
COLD=0
case "${1:-}" in --cold) COLD=1 ;; "") ;; *) echo "usage: $0 [--cold]" >&2; exit 2 ;; esac
BASE="${EW2D_BASE_IMAGE:-ew2d-base:bookworm}"
TIMEOUT="${EW2D_CHECK_TIMEOUT:-300}"
PROJECT="ew2dcheck"
IMAGES=(core: robot-sim:robot_sim inference:inference alignment:alignment teleop:teleop)  # image:EXTRAS
SERVICES=(router-host robot_sim-host inference-host alignment-host teleop-host)  # long-running, healthchecked
WORK="$(mktemp -d /tmp/ew2d-compose-check.XXXXXX)"
T0=$(date +%s)
DOCKERD_PID="" UP=0
declare -a RESULTS=() TIMES=()

log() { printf '%s [compose_check] %s\n' "$(date -u +%H:%M:%S)" "$*"; }
check() { RESULTS+=("$1 $2"); log "$1: $2"; [ "$1" = PASS ]; }
timed() {  # timed NAME CMD...: run CMD, note its duration
  local name=$1 t=$(date +%s) rc=0
  shift
  "$@" || rc=$?
  TIMES+=("$name $(( $(date +%s) - t ))s")
  return $rc
}
compose() { $COMPOSE -p "$PROJECT" --profile host "$@"; }

summary() {
  echo "================ compose_check summary ($COMPOSE, base $BASE) ================"
  printf '  %s\n' "${RESULTS[@]}"
  echo "  timings: ${TIMES[*]:-none} | total $(( $(date +%s) - T0 ))s"
  echo "  logs: $WORK"
}

teardown() {
  local rc=$?
  trap - EXIT
  trap '' INT TERM  # the teardown runs to its end
  if [ "$UP" = 1 ]; then
    if [ $rc -ne 0 ]; then compose logs --no-color --tail 40 > "$WORK/compose-logs.txt" 2>&1 || true; fi
    compose logs --no-color > "$WORK/compose-all-logs.txt" 2>&1 || true
    timed down compose down -v --remove-orphans -t 20 > "$WORK/down.log" 2>&1 || log "compose down failed"
  fi
  docker image prune -f > /dev/null 2>&1 || true  # the dangling layers of replaced images (vfs stores full copies)
  if [ -n "$DOCKERD_PID" ]; then
    log "stopping the dockerd this check started (pid $DOCKERD_PID)"
    kill "$DOCKERD_PID" 2>/dev/null || true
    for _ in $(seq 60); do kill -0 "$DOCKERD_PID" 2>/dev/null || break; sleep 0.5; done
  fi
  [ $rc -eq 0 ] && [ ${#RESULTS[@]} -gt 0 ] || RESULTS+=("FAIL the check stopped early (exit $rc)")
  summary
  if printf '%s\n' "${RESULTS[@]}" | grep -q '^FAIL'; then echo "RESULT: FAIL"; exit 1; fi
  echo "RESULT: PASS"
}
trap teardown EXIT
trap 'exit 130' INT TERM

install_missing() {
  local pkgs=()
  command -v dockerd > /dev/null || pkgs+=(docker.io)
  command -v debootstrap > /dev/null || [ -n "${EW2D_BASE_IMAGE:-}" ] || pkgs+=(debootstrap)
  docker compose version > /dev/null 2>&1 || command -v docker-compose > /dev/null || pkgs+=(docker-compose)
  [ ${#pkgs[@]} -eq 0 ] && return 0
  log "installing ${pkgs[*]}"
  apt-get update -q > "$WORK/apt.log" 2>&1
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${pkgs[@]}" >> "$WORK/apt.log" 2>&1
}

start_engine() {
  docker info > /dev/null 2>&1 && { log "a Docker engine answers: using it"; return 0; }
  log "no Docker engine answers: starting dockerd (log $WORK/dockerd.log)"
  dockerd --iptables=false --bridge=none --storage-driver=vfs > "$WORK/dockerd.log" 2>&1 &
  DOCKERD_PID=$!
  for _ in $(seq 120); do docker info > /dev/null 2>&1 && return 0; sleep 0.5; done
  log "dockerd did not answer within 60 s"; tail -20 "$WORK/dockerd.log"; return 1
}

base_image() {
  if docker image inspect "$BASE" > /dev/null 2>&1; then log "base image $BASE exists: kept"; return 0; fi
  [ "$BASE" = ew2d-base:bookworm ] || { log "EW2D_BASE_IMAGE=$BASE is not in the engine"; return 1; }
  local root="$WORK/rootfs"
  log "building $BASE with debootstrap (log $WORK/debootstrap.log)"
  debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates bookworm "$root" \
    > "$WORK/debootstrap.log" 2>&1
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
  tar -C "$root" -c . | docker import - "$BASE" > /dev/null
  rm -rf "$root"
}

local_build_inputs() {  # this machine's pip CA bundle and find-links wheels into the build context (git-ignored)
  local cert links dir
  cert="${PIP_CERT:-$(pip config get global.cert 2> /dev/null || true)}"
  [ -f "$cert" ] || cert=/etc/ssl/certs/ca-certificates.crt
  CA_ARG=""
  if [ -f "$cert" ]; then cp "$cert" docker/certs/extra-ca.pem; CA_ARG=docker/certs/extra-ca.pem; fi
  links="${PIP_FIND_LINKS:-$(pip config get global.find-links 2> /dev/null || true)}"
  for dir in $links; do
    [ -d "$dir" ] && find "$dir" -maxdepth 1 -name '*.whl' -exec cp -u {} docker/wheels/ \;
  done
  log "CA bundle: ${CA_ARG:-none}; local wheels: $(ls docker/wheels | grep -c '\.whl$' || true)"
}

build_images() {
  local spec name extras
  for spec in "${IMAGES[@]}"; do
    name="${spec%%:*}" extras="${spec#*:}"
    log "building ew2d-$name (EXTRAS=${extras:-none}; log $WORK/build-$name.log)"
    timed "build-$name" docker build --network host --build-arg BASE_IMAGE="$BASE" \
      --build-arg EXTRA_CA_CERT="$CA_ARG" --build-arg EXTRAS="$extras" -t "ew2d-$name:latest" . \
      > "$WORK/build-$name.log" 2>&1 || { tail -30 "$WORK/build-$name.log"; return 1; }
  done
}

free_ports() {  # EW2D_*_PORT for the host profile: free now, the inference's websocket (port + 1) included
  eval "$(python3 - << 'EOF'
import socket
def free(n):
    s = socket.socket(); s.bind(("127.0.0.1", n)); p = s.getsockname()[1]; s.close(); return p
names, got = ["ROUTER", "ROBOT", "INFER", "ALIGN", "TELEOP"], {}
for name in names:
    while True:
        p = free(0)
        try:
            if name == "INFER":
                free(p + 1)
            break
        except OSError:
            continue
    got[name] = p
print(" ".join(f"export EW2D_{k}_PORT={v};" for k, v in got.items()))
EOF
)"
  log "ports: router $EW2D_ROUTER_PORT, robot_sim $EW2D_ROBOT_PORT, inference $EW2D_INFER_PORT (+1 ws), alignment $EW2D_ALIGN_PORT, teleop $EW2D_TELEOP_PORT"
}

health() { docker inspect -f '{{if .State.Health}}{{.State.Health.Status}}{{else}}{{.State.Status}}{{end}}' "$1"; }

wait_healthy() {
  local deadline=$(( $(date +%s) + TIMEOUT )) svc cid st pending
  while :; do
    pending=()
    for svc in "${SERVICES[@]}"; do
      cid="$(compose ps -q "$svc" 2> /dev/null || true)"
      st="$([ -n "$cid" ] && health "$cid" 2> /dev/null || echo missing)"
      [ "$st" = healthy ] || pending+=("$svc=$st")
    done
    [ ${#pending[@]} -eq 0 ] && return 0
    [ "$(date +%s)" -ge "$deadline" ] && { log "not healthy after ${TIMEOUT}s: ${pending[*]}"; return 1; }
    sleep 3
  done
}

http_checks() {  # python3 (stdlib) against the services on 127.0.0.1; one "PASS|FAIL what" line per check
  python3 - "$TIMEOUT" << 'EOF'
import json, os, sys, time, urllib.request
timeout = float(sys.argv[1])
port = {k: os.environ[f"EW2D_{k}_PORT"] for k in ("ROBOT", "INFER", "ALIGN", "TELEOP")}
def get(p, path, body=None):
    req = urllib.request.Request(f"http://127.0.0.1:{port[p]}{path}", data=body,
                                 headers={"content-type": "application/json"} if body else {})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())
def report(ok, what):
    print(("PASS " if ok else "FAIL ") + what, flush=True)
def chunks():
    try:
        return get("ROBOT", "/v1/status")["counters"].get("chunks_accepted", 0)
    except Exception:
        return -1
t0, first = time.monotonic(), chunks()
while chunks() < max(first, 0) + 20 and time.monotonic() - t0 < timeout:
    time.sleep(1)
last = chunks()
st = get("ROBOT", "/v1/status") if last >= 0 else {}
report(last >= max(first, 0) + 20, f"chunks flow: robot_sim chunks_accepted {first} -> {last} in "
       f"{time.monotonic() - t0:.0f}s (mode {st.get('mode')}, tick {st.get('tick')})")
h, md = get("INFER", "/healthz"), get("INFER", "/v1/metadata")
report(h.get("status") == "ok" and md.get("policy_id"), f"inference /healthz {h.get('status')} (bus {h.get('bus')}), "
       f"/v1/metadata policy {md.get('policy_id')} trained {md.get('trained')}")
hh, ww = md["camera_hw"]
obs = {"state": [0.0] * 24, "prompt": "open the box",
       "images": {c: [[[0, 0, 0]] * ww] * hh for c in md["cameras"]}}
chunk = get("INFER", "/v1/act", json.dumps(obs).encode())
shape = (len(chunk.get("actions", [])), len((chunk.get("actions") or [[]])[0]))
report(shape[0] > 0 and shape[1] == 24, f"inference /v1/act: a chunk of {shape[0]}x{shape[1]} actions")
h, models = get("ALIGN", "/healthz"), get("ALIGN", "/v1/models")
report(h.get("status") == "ok" and bool(models.get("models")), f"alignment /healthz {h.get('status')} (bus "
       f"{h.get('bus')}), /v1/models: {len(models.get('models', []))} model(s), default {models.get('default')}")
t = get("TELEOP", "/healthz")
report(t.get("status") == "ok" and t.get("source") == "synthetic", f"teleop /healthz {t.get('status')}: source "
       f"{t.get('source')}, bus {t.get('bus')}, loop {json.dumps(t.get('loop'))[:80]}")
EOF
}

# ---------------------------------------------------------------------------------------------------------------
timed install install_missing
if [ -n "${EW2D_COMPOSE:-}" ]; then COMPOSE="$EW2D_COMPOSE"
elif docker compose version > /dev/null 2>&1; then COMPOSE="docker compose"
else COMPOSE="docker-compose"; fi
timed engine start_engine
cold_clean() {  # the service images first, then the base they were built on (a parent cannot go first)
  docker image rm -f $(docker images -q 'ew2d-*' | sort -u) > /dev/null 2>&1 || true
  docker image rm -f "$BASE" > /dev/null 2>&1 || true
  docker image prune -f > /dev/null 2>&1 || true
  docker builder prune -af > /dev/null 2>&1 || true
  ! docker image inspect "$BASE" > /dev/null 2>&1
}
if [ "$COLD" = 1 ]; then
  log "--cold: removing the ew2d images (base included) and the build cache; not counted in the total"
  timed clean cold_clean || { log "--cold: $BASE is still there"; exit 1; }
  T0=$(date +%s)
fi
timed base base_image
local_build_inputs
build_images
check PASS "images built: $(docker images --format '{{.Repository}} {{.Size}}' 'ew2d-*' | tr '\n' ',' )"
free_ports
UP=1
log "compose up (host profile, project $PROJECT; log $WORK/up.log)"
timed up compose up -d --no-build "${SERVICES[@]}" expert-host > "$WORK/up.log" 2>&1 \
  || { tail -30 "$WORK/up.log"; check FAIL "compose up"; exit 1; }
if timed healthy wait_healthy; then check PASS "every service healthy: ${SERVICES[*]}"
else check FAIL "healthchecks" || true; fi
cid="$(compose ps -a -q expert-host 2> /dev/null || compose ps -q expert-host)"
if [ -n "$cid" ] && [ "$(docker inspect -f '{{.State.ExitCode}}' "$cid")" = 0 ]; then
  check PASS "expert job: $(docker logs "$cid" 2>&1 | tail -1)"
else check FAIL "expert job: $([ -n "$cid" ] && docker logs "$cid" 2>&1 | tail -3 | tr '\n' ' ')" || true; fi
timed http http_checks > "$WORK/http.txt" 2>&1 || true
while read -r verdict what; do  # a traceback's lines count as failures
  case "$verdict" in PASS|FAIL) check "$verdict" "$what" || true ;; *) check FAIL "http checks: $verdict $what" || true ;; esac
done < "$WORK/http.txt"
