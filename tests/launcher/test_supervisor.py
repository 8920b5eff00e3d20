"""The launcher's supervisor on real child processes: a crash is logged with its exit code and restarted with
exponential backoff, crashes in a row give the service up, a planned restart is no crash, and nothing restarts
once the launcher stops."""

from __future__ import annotations

import logging
import sys

import pytest

from services.supervisor import Backoff, Supervisor
from tests.conftest import eventually

FAST = Backoff(initial_s=0.05, factor=2.0, max_s=0.2, reset_after_s=30.0)
CRASH = [sys.executable, "-c", "import sys; print('READY'); sys.exit(3)"]
SLEEP = [sys.executable, "-c", "import time; print('READY http://127.0.0.1:1', flush=True); time.sleep(60)"]


def test_backoff_doubles_from_half_a_second_up_to_ten_seconds():
    b = Backoff()
    assert [b.delay(n) for n in range(1, 8)] == [0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 10.0]
    with pytest.raises(ValueError, match="crashes_in_a_row"):
        b.delay(0)


def test_a_crashing_service_is_logged_restarted_with_backoff_and_given_up(caplog):
    caplog.set_level(logging.INFO, "ew2d.launcher")
    sup = Supervisor(FAST, max_crashes=3)
    sup.start("crashy", CRASH, {})
    try:
        eventually(lambda: (sup.poll(), sup.gave_up)[1], 20.0, "the supervisor giving up on crashy")
        s = sup.summary()["crashy"]
        assert s["restarts"] == 3 and [e["code"] for e in s["exits"]] == [3, 3, 3, 3] and s["gave_up"]
        assert "service crashy exited with code 3" in caplog.text
        assert "restarting in 0.1 s (crash 2 in a row)" in caplog.text  # 0.05 doubled
        assert "4 crashes in a row, giving up" in caplog.text
    finally:
        sup.stop()


def test_a_planned_restart_is_not_a_crash_and_stop_restarts_nothing(caplog):
    caplog.set_level(logging.INFO, "ew2d.launcher")
    sup = Supervisor(FAST)
    child = sup.start("sleepy", SLEEP, {})
    eventually(lambda: child.url, 20.0, "the READY line")
    first = child.proc.pid
    sup.restart("sleepy", ("--extra",))
    assert child.proc.pid != first and child.argv[-1] == "--extra"
    assert "restarting sleepy on request" in caplog.text
    codes = sup.stop()
    sup.poll()  # after stop: nothing comes back
    s = sup.summary()["sleepy"]
    assert codes == {"sleepy": -15} and s["restarts"] == 0 and s["planned_restarts"] == 1 and not s["running"]


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="max_crashes"):
        Supervisor(max_crashes=0)


class ManualClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_service_that_stayed_up_long_enough_starts_its_backoff_over(caplog):
    caplog.set_level(logging.INFO, "ew2d.launcher")
    clock = ManualClock()
    sup = Supervisor(Backoff(initial_s=0.5, max_s=10.0, reset_after_s=30.0), max_crashes=2, clock=clock)
    child = sup.start("crashy", CRASH, {})
    try:
        for _ in range(3):
            child.proc.wait(10)
            clock.t += 31.0  # it "stayed up" 31 s before each crash
            sup.poll()
            assert child.in_a_row == 1 and child.restart_at == clock.t + 0.5
            clock.t += 0.5
            sup.poll()  # due: started again
        assert child.restarts == 3 and not sup.gave_up
        assert caplog.text.count("restarting in 0.5 s (crash 1 in a row)") == 3
    finally:
        sup.stop()
