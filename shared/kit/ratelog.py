"""A logger for repeated failures: the first few occurrences, then one in every ``every``, with the count."""

from __future__ import annotations

import logging
import threading


class RateLimitedLog:
    """``log_bad = RateLimitedLog(log); log_bad(logging.WARNING, "dropped %s", key)``; ``.count`` is the total."""

    def __init__(self, logger: logging.Logger, first: int = 5, every: int = 100):
        self.logger, self.first, self.every = logger, first, every
        self.count = 0
        self._lock = threading.Lock()

    def should_log(self) -> tuple[bool, int]:
        """Count one occurrence; (log it?, the count so far)."""
        with self._lock:
            self.count += 1
            n = self.count
        return n <= self.first or n % self.every == 0, n

    def __call__(self, level: int, text: str, *args, exc_info: bool = False) -> None:
        ok, n = self.should_log()
        if ok:
            self.logger.log(level, text + (f" [{n} so far]" if n > self.first else ""), *args, exc_info=exc_info)
