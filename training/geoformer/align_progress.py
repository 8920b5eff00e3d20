"""Progress of a dataset alignment run on stderr: a tqdm bar when tqdm is installed and ``bar`` is on, else one plain
line at most every ``every_s`` seconds (frames done / total, episodes, frames per second) and a last line at the end
(``--no-progress``: plain lines every 30 s, for logs)."""

from __future__ import annotations

import sys
import time

try:
    from tqdm import tqdm
except ImportError:  # optional: the plain line below does the same job
    tqdm = None


class Progress:
    def __init__(self, frames: int, episodes: int, every_s: float = 2.0, stream=None, bar: bool = True):
        self.total, self.episodes, self.every_s = frames, episodes, every_s
        self.stream = stream or sys.stderr
        self.frames = self.episodes_done = 0
        self.t0 = self.last = time.monotonic()
        use_bar = bar and tqdm is not None
        self.bar = tqdm(total=frames, unit="frame", file=self.stream, desc="align") if use_bar else None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            self._line()

    def update(self, frames: int) -> None:
        self.frames += frames
        if self.bar is not None:
            self.bar.update(frames)
        elif time.monotonic() - self.last >= self.every_s:
            self._line()

    def episode_done(self) -> None:
        self.episodes_done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.episodes_done}/{self.episodes} episodes")

    def _line(self) -> None:
        self.last = time.monotonic()
        rate = self.frames / max(self.last - self.t0, 1e-9)
        pct = 100.0 * self.frames / self.total if self.total else 100.0
        print(f"align: {self.frames}/{self.total} frames ({pct:.0f}%), {self.episodes_done}/{self.episodes} "
              f"episodes, {rate:.1f} frames/s", file=self.stream, flush=True)
