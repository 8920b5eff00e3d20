"""The teleop service as an OS process on a real router with the robot_sim service (FakeRobot backend): the
synthetic operator takes over and the robot executes its commands with no per-tick change above the safety rate
limit; a takeover from a (stand-in) policy mid-run and the release back to it; release over HTTP hands control
back and the intervention is recorded; a rejection's reason reaches /healthz; killing teleop while it holds
the robot leads to hold, then safe stop (the robot's watchdog); SIGTERM releases the robot and exits 0."""

from __future__ import annotations

import signal
import threading

import numpy as np
import pytest

from shared import action_layout as al
from shared.bus import Publisher
from shared.episodes import EpisodeStore
from shared.messages import ActionChunk, TakeoverEvent
from tests.conftest import eventually, spawn, stop, wait_line
from tests.robot_sim.bus_client import KEYS
from tests.teleop.loop_rig import ROBOT, http, make_expert_store, per_tick_steps, running_loop

RATE_LIMIT = al.MAX_RATE * al.CONTROL_DT  # the robot's safety layer, per tick (rate_scale 1)


@pytest.fixture(scope="module")
def expert_store(tmp_path_factory):
    return make_expert_store(tmp_path_factory.mktemp("expert"))


def synthetic(store: str, *extra: str) -> tuple[str, ...]:
    return ("--source", "synthetic", "--expert-store", store, "--synthetic", "clean", "--auto-request", *extra)


def rarely_rate_limited(counters: dict) -> bool:
    """Teleop limits its own commands, so the robot's rate limiter should not act; but with real processes a teleop
    command that arrives a tick late is one double step, which the robot's safety layer rightly clips (seen on fresh
    clones: 1 and 2 clipped ticks while the whole suite ran; more when other jobs load the cores). At most 3 ticks
    or 10 % of the commands received, whichever is more."""
    clipped, received = counters["safety_rate_limited"], counters["teleop_received"]
    assert clipped <= max(3, 0.1 * received), f"rate limiter clipped {clipped} of {received} teleop commands"
    return True


def engaged(loop) -> None:
    loop.col.wait(lambda c: loop.robot_events("engaged"), 30.0, "the robot engaging the operator")
    loop.col.wait(lambda c: len(loop.teleop_obs()) >= 45, 10.0, "1.5 s of teleop control")


def test_a_takeover_engages_and_the_robot_executes_teleop_commands_within_the_rate_limit(expert_store):
    with running_loop(*synthetic(expert_store)) as loop:
        engaged(loop)
        with loop.col.lock:
            obs, status = list(loop.col.obs), list(loop.col.status)
        steps = per_tick_steps(obs)  # across the switch from idle to teleop too
        assert len(steps) > 40 and np.all(steps <= RATE_LIMIT + 1e-5), (steps.max(axis=0) - RATE_LIMIT).max()
        teleop = [o for o in obs if o.mode == "teleop"]
        moved = np.abs(np.asarray(teleop[-1].last_command) - np.asarray(teleop[0].last_command)).max()
        assert moved > 0.02  # the robot follows the operator, not a held command
        assert status[-1].counters["teleop_received"] > 0 and status[-1].counters["takeover_engaged"] == 1
        assert rarely_rate_limited(status[-1].counters)  # teleop's own limit: the robot's acts only on a late tick
        h = loop.health()
        assert h["bus"] == "connected" and h["takeover"]["phase"] == "engaged" and h["takeover"]["engagements"] == 1
        assert h["hygiene"]["state"] in ("live", "bridging") and h["counters"]["commands_sent"] > 0


def test_release_over_http_hands_control_back_and_the_intervention_is_recorded(expert_store, tmp_path):
    with running_loop(*synthetic(expert_store, "--retry-after-s", "60", "--record", str(tmp_path))) as loop:
        engaged(loop)
        code, body = http(loop.url + "/v1/release", "POST")
        assert code == 202 and body["released"]
        loop.col.wait(lambda c: c.status and c.status[-1].mode != "teleop" and c.status[-1].counters[
            "takeover_released"] == 1, 5.0, "the robot leaving teleop")
        eventually(lambda: loop.health()["takeover"]["phase"] == "preview", 5.0, "phase preview")
        code, body = http(loop.url + "/v1/release", "POST")
        assert code == 409 and "not held" in body["detail"]
        store = eventually(lambda: (s := EpisodeStore(tmp_path, create=False)) and len(s) == 1 and s, 5.0,
                           "one DAgger episode")
        ep = store.load(0)
        assert ep.meta["intervention"] and ep.meta["operator_id"] == "operator0" and len(ep) >= 30


class Policy:
    """A stand-in policy: every 0.3 s a 50-step chunk from the newest observation, the left shoulder swaying
    0.05 rad about REST (the robot moves; the operator's preview stays within the takeover tolerance)."""

    def __init__(self, session, col):
        self.col, self.stop = col, threading.Event()
        self.pub = Publisher(session, KEYS.robot_chunk(ROBOT), ActionChunk)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        seq = 0
        while not self.stop.wait(0.3):
            with self.col.lock:
                obs = self.col.obs[-1]
            t = (obs.header.seq + 1 + np.arange(50)) * al.CONTROL_DT
            actions = np.tile(al.REST, (50, 1))
            actions[:, al.LEFT_ARM.start + 1] += 0.05 * np.sin(2 * np.pi * 0.3 * t)
            seq += 1
            self.pub.put(ActionChunk.create(seq=seq, source="test-policy", robot_id=ROBOT, obs_seq=obs.header.seq,
                                            obs_stamp_ns=obs.header.stamp_ns, actions=actions))

    def close(self) -> None:  # idempotent; must run before the session closes
        if self.stop.is_set():
            return
        self.stop.set()
        self.thread.join(5)
        self.pub.close()


def test_a_takeover_mid_policy_and_the_release_hands_control_back_to_the_policy(expert_store):
    policies = []

    def policy_drives(session, col):
        policies.append(Policy(session, col))
        col.wait(lambda c: c.status and c.status[-1].mode == "policy", 10.0, "the policy driving")

    try:
        with running_loop(*synthetic(expert_store, "--retry-after-s", "60"), before_teleop=policy_drives) as loop:
            engaged(loop)
            loop.col.wait(lambda c: c.status[-1].counters["chunks_ignored_teleop"] > 0, 5.0, "chunks ignored")
            with loop.col.lock:
                steps = per_tick_steps(list(loop.col.obs))  # policy, the switch, teleop
            assert np.all(steps <= RATE_LIMIT + 1e-5)
            assert http(loop.url + "/v1/release", "POST")[0] == 202
            loop.col.wait(lambda c: c.status[-1].mode == "policy" and c.status[-1].counters["takeover_released"]
                          == 1, 5.0, "the policy driving again")
            assert rarely_rate_limited(loop.col.status[-1].counters)
            for p in policies:  # stop publishing while the session is still open
                p.close()
    finally:
        for p in policies:
            p.close()


def test_a_rejected_request_reports_the_reason(expert_store):
    def someone_else_holds_the_robot(session, col):
        with Publisher(session, KEYS.robot_takeover(ROBOT), TakeoverEvent) as pub:
            pub.put(TakeoverEvent.create(source="test", robot_id=ROBOT, kind="request", operator_id="other"))
            col.wait(lambda c: any(e.kind == "engaged" and e.operator_id == "other" for e in c.events), 10.0,
                     "the robot engaging operator 'other'")

    with running_loop(*synthetic(expert_store), before_teleop=someone_else_holds_the_robot) as loop:
        eventually(lambda: "held by operator 'other'" in loop.health()["takeover"]["last_reason"], 30.0,
                   "the rejection reason on /healthz")
        h = loop.health()
        assert h["takeover"]["robot_rejected"] >= 1 and h["takeover"]["phase"] in ("preview", "requested")


def test_killing_teleop_while_it_holds_the_robot_leads_to_hold_then_safe_stop(expert_store):
    with running_loop(*synthetic(expert_store)) as loop:
        engaged(loop)
        loop.teleop.send_signal(signal.SIGKILL)
        loop.teleop.wait(5)
        loop.col.wait(lambda c: any(s.mode == "stopped" for s in c.status), 5.0, "a safe stop")
        with loop.col.lock:
            modes = [s.mode for s in loop.col.status]
        after = modes[len(modes) - 1 - modes[::-1].index("teleop"):]  # from the last teleop status on
        assert after.index("hold") < after.index("stopped")
        assert loop.col.status[-1].counters["takeover_released"] == 0  # nobody released it: the watchdog acted


def test_sigterm_releases_the_robot_and_exits_0(expert_store):
    with running_loop(*synthetic(expert_store)) as loop:
        engaged(loop)
        loop.teleop.send_signal(signal.SIGTERM)
        assert loop.teleop.wait(10) == 0
        loop.col.wait(lambda c: c.status and c.status[-1].counters["takeover_released"] == 1, 5.0,
                      "the release sent on the way out")


def test_serves_http_without_a_router_and_names_the_phase_on_a_takeover_too_early():
    env = {"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": "tcp/127.0.0.1:1", "EW2D_ZENOH_MULTICAST": "false"}
    proc = spawn("services.teleop", "--port", "0", env=env)
    try:
        url = wait_line(proc, "READY", timeout=60).split()[1]
        code, h = http(url + "/healthz")
        assert code == 200 and h["bus"] == "connecting" and h["loop"] == "waiting_for_bus"
        code, body = http(url + "/v1/takeover", "POST")
        assert code == 409 and "phase idle" in body["detail"]
    finally:
        assert stop(proc) == 0
