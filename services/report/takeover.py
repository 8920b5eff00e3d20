"""One scripted takeover through teleop's HTTP API, as an operator would do it with curl:

    wait for a preview (GET /v1/takeover: phase no longer idle) -> POST /v1/takeover -> wait for engaged (or the
    robot's rejection) -> hold ``hold_s`` -> POST /v1/release -> wait until the robot is handed back

A request that teleop does not act on within ``retry_s`` (the phase still ``preview``: teleop drops the wish on a
tick whose operator input is held by its hygiene) is posted again, as an operator presses again.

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

    def wait(pred, what: str, retry=None) -> dict | None:
        deadline = time.monotonic() + timeout_s
        retry_at = time.monotonic() + retry_s
        while time.monotonic() < deadline and not stop.is_set():
            s = state()
            if pred(s):
                return s
            if retry is not None and time.monotonic() >= retry_at:
                retry(s)
                retry_at = time.monotonic() + retry_s
            stop.wait(0.1)
        note(f"gave up waiting for {what} after {timeout_s:.0f} s (phase {state()['phase']})")
        return None

    def ask_again(s: dict) -> None:
        if s["phase"] == "preview":
            call_json(url + "/v1/takeover", "POST")
            note("POST /v1/takeover again (teleop had not acted on the request)")

    def result(outcome: str, reason: str = "") -> dict:
        return {"outcome": outcome, "reason": reason, "timeline": timeline, "url": url}

    try:
        if wait(lambda s: s["phase"] != "idle", "a preview") is None:
            return result("not performed", "teleop showed no preview (no robot observation or operator input)")
        note("preview: the synthetic operator's motion is anchored at the robot's command")
        before = state().get("robot_rejected", 0)
        call_json(url + "/v1/takeover", "POST")
        note("POST /v1/takeover")
        s = wait(lambda s: s["phase"] == "engaged" or s.get("robot_rejected", 0) > before, "engaged", ask_again)
        if s is None:
            return result("timed out", "no decision from the robot")
        if s["phase"] != "engaged":
            note(f"robot rejected the takeover: {s['last_reason']}")
            return result("rejected", s["last_reason"])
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
