"""One scripted takeover through teleop's HTTP API, as an operator would do it with curl:

    wait for a preview (GET /v1/takeover: phase no longer idle) -> POST /v1/takeover -> wait for engaged (or the
    robot's rejection) -> hold ``hold_s`` -> POST /v1/release -> wait until the robot is handed back

While the phase stays ``preview`` (teleop dropped the wish on a tick whose input its hygiene held, or the robot
rejected it: not aligned) the request is posted again every ``retry_s``, as an operator presses again; a 409
(teleop asked already, with ``--auto-request``) is noted, not an error.

The teleop service decides and the robot judges (its TakeoverEvents on the bus are what the report shows next to
this timeline). Returns {"outcome", "timeline": [{"t", "what"}], "reason"}; never raises for a refused takeover.
"""

from __future__ import annotations

import threading
import time

from services.report.http import HttpError, call_json

HELD = ("requested", "anchoring", "engaged")


def scripted_takeover(url: str, hold_s: float = 3.0, timeout_s: float = 30.0, retry_s: float = 2.0,
                      stop: threading.Event | None = None) -> dict:
    stop = stop or threading.Event()
    t0, timeline = time.monotonic(), []

    def note(what: str) -> None:
        timeline.append({"t": round(time.monotonic() - t0, 2), "what": what})

    def state() -> dict:
        return call_json(url + "/v1/takeover")

    def ask(what: str) -> None:
        try:
            call_json(url + "/v1/takeover", "POST")
            note(what)
        except HttpError as e:  # 409: teleop asked already (auto-request) or holds the robot
            if e.status != 409:
                raise
            note(f"{what}: {e.detail}")

    def wait(pred, what: str) -> dict | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not stop.is_set():
            s = state()
            if pred(s):
                return s
            stop.wait(0.1)
        note(f"gave up waiting for {what} after {timeout_s:.0f} s (phase {state()['phase']})")
        return None

    def result(outcome: str, reason: str = "") -> dict:
        return {"outcome": outcome, "reason": reason, "timeline": timeline, "url": url}

    try:
        if wait(lambda s: s["phase"] != "idle", "a preview") is None:
            return result("not performed", "teleop showed no preview (no robot observation or operator input)")
        note("preview: the synthetic operator's motion is anchored at the robot's command")
        s = state()
        rejected, asked, deadline = s.get("robot_rejected", 0), time.monotonic(), time.monotonic() + timeout_s
        any_rejected = False
        ask("POST /v1/takeover")
        while s["phase"] != "engaged" and time.monotonic() < deadline and not stop.is_set():
            stop.wait(0.1)
            s = state()
            if s.get("robot_rejected", 0) > rejected:
                rejected, any_rejected = s["robot_rejected"], True
                note(f"the robot rejected a request: {s['last_reason']}")
            if s["phase"] == "preview" and time.monotonic() - asked >= retry_s:
                asked = time.monotonic()
                ask("POST /v1/takeover again")
        if s["phase"] != "engaged":
            note(f"not engaged after {timeout_s:.0f} s (phase {s['phase']})")
            return result("rejected" if any_rejected else "timed out", s.get("last_reason", ""))
        note("engaged: the operator drives the robot (Anchored Delta-Cmd, paper eq. (20), Appendix A)")
        stop.wait(hold_s)
        call_json(url + "/v1/release", "POST")
        note("POST /v1/release")
        if wait(lambda s: s["phase"] not in HELD, "the release") is None:
            return result("engaged, release unconfirmed")
        note(f"released (phase {state()['phase']})")
        return result("engaged and released")
    except (HttpError, OSError, KeyError, ValueError) as e:
        note(f"error: {e}")
        return result("failed", str(e))
