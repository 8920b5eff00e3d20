"""The run report: ``report.md`` with its PNGs, and ``report.json`` with the same numbers, in one folder.

``write_report(folder, run)`` takes what the launcher gathered (see ``RunData``) and writes: episodes (score and
success), the obs -> chunk -> command latency (p50 / p95 / max per stage and a histogram), a strip of camera
frames, an ego frame next to its GeoFormer alignment, the scripted takeover and the robot's takeover events,
service restarts and errors. Missing parts are said, never left out silently.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.report import plots


@dataclass
class RunData:
    command: list[str]
    task: str
    duration_s: float
    stopped_by: str
    episodes_requested: int = 0
    episodes: list[dict] = field(default_factory=list)
    latency: dict = field(default_factory=dict)  # LatencyTracker.stats()
    stages: dict[str, np.ndarray] = field(default_factory=dict)  # the per-stage samples (ms)
    frames: list[dict] = field(default_factory=list)
    ego: dict | None = None  # ego.ego_alignment(...)
    ego_skipped: str = ""
    takeover: dict | None = None  # takeover.scripted_takeover(...)
    takeover_skipped: str = ""
    takeover_events: list[dict] = field(default_factory=list)
    modes: list[dict] = field(default_factory=list)
    services: dict[str, dict] = field(default_factory=dict)  # Supervisor.summary()
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    launcher_errors: list[str] = field(default_factory=list)
    robot_counters: dict[str, int] = field(default_factory=dict)
    bus_rejected: int = 0


def _ms(s: dict) -> str:
    return f"{s['p50']:.1f} | {s['p95']:.1f} | {s['max']:.1f} | {s['n']}" if s.get("n") else "– | – | – | 0"


def _episodes(run: RunData, out: Path, md: list[str]) -> None:
    md += ["## Episodes", ""]
    if not run.episodes_requested:
        md += ["No episodes were asked for (`--episodes 0`).", ""]
        return
    ok = sum(r["success"] for r in run.episodes)
    mean = np.mean([r["score"] for r in run.episodes]) if run.episodes else float("nan")
    md += [f"{len(run.episodes)} of {run.episodes_requested} episodes ran ({run.task}): {ok} succeeded, "
           f"mean score {mean:.2f} / 10.", "", "| seed | score | success | steps | wall s |", "|---|---|---|---|---|"]
    md += [f"| {r['seed']} | {r['score']} | {'yes' if r['success'] else 'no'} | {r['steps']} | "
           f"{r.get('wall_s', float('nan')):.1f} |" for r in run.episodes]
    if run.episodes:
        plots.episodes_png(run.episodes, out / "episodes.png")
        md += ["", "![episodes](episodes.png)"]
    md.append("")


def _latency(run: RunData, out: Path, md: list[str]) -> None:
    lat = run.latency
    md += ["## Latency: observation → chunk → command", "",
           "From message stamps (one wall clock): the observation's stamp, the chunk's stamp, and the stamp of "
           "the robot status of the control tick that applied the chunk (the tick whose `chunks_received` went up "
           "after it arrived; robot_sim publishes its status every tick while the launcher records, so this is "
           "exact to the tick). See `services/report/latency.py`.", "",
           "| stage | p50 ms | p95 ms | max ms | n |", "|---|---|---|---|---|"]
    md += [f"| {title} | {_ms(lat.get(name, {}))} |" for name, title in plots.STAGES]
    md += ["", f"{lat.get('chunks', 0)} chunks seen, {lat.get('applied', 0)} matched to the robot tick that applied "
           f"them, {lat.get('superseded', 0)} dropped by the robot for a newer one on the same tick, "
           f"{lat.get('missed', 0)} taken by the robot but not seen here; {lat.get('matched_obs', 0)} matched to the "
           f"observation they answer ({lat.get('obs_seen', 0)} observations seen).", ""]
    plots.latency_png(run.stages, out / "latency.png")
    md += ["![latency](latency.png)", ""]


def _frames_and_ego(run: RunData, out: Path, md: list[str]) -> None:
    md += ["## Camera frames", ""]
    if run.frames:
        plots.frames_png(run.frames, out / "frames.png")
        md += [f"{len(run.frames)} frames from the robot's observations, evenly spread over the run.", "",
               "![frames](frames.png)", ""]
    else:
        md += ["No observation with images arrived.", ""]
    md += ["## Ego frame and its GeoFormer alignment", ""]
    if run.ego is None:
        md += [run.ego_skipped or "Not made.", ""]
        return
    md += [run.ego.get("note", ""), ""]
    if "ego" in run.ego:
        plots.ego_png(run.ego, out / "ego_alignment.png")
        md += ["![ego and alignment](ego_alignment.png)", ""]


def _takeover(run: RunData, md: list[str]) -> None:
    md += ["## Scripted takeover", ""]
    t = run.takeover
    if t is None:
        md += [run.takeover_skipped or "Not performed.", ""]
    else:
        md += ["teleop is restarted for it with `--auto-request`, so that its synthetic operator (the expert "
               "store's episode 0 replayed as a tracked person) starts anew from the robot's current command and, "
               "having no buttons, lines up with the robot (hands included) before engaging; the launcher asks "
               "with `POST /v1/takeover`, holds, and releases with `POST /v1/release` (after which that operator "
               "may take over again on its own until the loop stops).", ""]
        md += [f"- attempt {i + 1}: {e['outcome']}: {e['reason']}" for i, e in enumerate(t.get("earlier", []))]
        md += [f"Outcome (attempt {t.get('attempts', 1)}): **{t['outcome']}**"
               f"{': ' + t['reason'] if t.get('reason') else ''} (teleop {t['url']}).",
               "", "| t s | step |", "|---|---|"] + [f"| {s['t']:.2f} | {s['what']} |" for s in t["timeline"]] + [""]
    if run.takeover_events:
        md += ["Takeover events on the bus:", "", "| t s | kind | from | operator | reason |", "|---|---|---|---|---|"]
        md += [f"| {e['t']:.2f} | {e['kind']} | {e['source']} | {e['operator']} | {e['reason']} |"
               for e in run.takeover_events] + [""]
    if run.modes:
        md += ["Robot modes: " + ", ".join(f"{m['mode']} at {m['t']:.1f} s" for m in run.modes[:40]), ""]


def _services(run: RunData, md: list[str]) -> None:
    md += ["## Services: restarts and errors", "", "| service | restarts | exits (code after s up) | warnings | "
           "errors | final exit |", "|---|---|---|---|---|---|"]
    for name, s in run.services.items():
        exits = ", ".join(f"{e['code']} after {e['uptime_s']:.0f} s" for e in s["exits"]) or "–"
        planned = f" (+{s['planned_restarts']} planned)" if s.get("planned_restarts") else ""
        md.append(f"| {name}{' (gave up)' if s['gave_up'] else ''} | {s['restarts']}{planned} | {exits} | "
                  f"{s['warnings']} | {s['errors']} | {run.exit_codes.get(name, '–')} |")
    lines = [f"- `{name}`: `{line}`" for name, s in run.services.items() for line in s["last_lines"][-5:]]
    lines += [f"- `launcher`: `{line}`" for line in run.launcher_errors[-10:]]
    md += ["", "Last warning / error lines:" if lines else "No warning or error lines.", "", *lines, ""]
    interesting = {k: v for k, v in sorted(run.robot_counters.items())
                   if v and any(w in k for w in ("reject", "safety", "stale", "unknown", "stop", "takeover"))}
    md += ["Robot counters (non-zero, last status): " + (", ".join(f"{k}={v}" for k, v in interesting.items())
                                                           or "none"), "",
           f"Bus samples dropped as invalid by the report's subscribers: {run.bus_rejected}.", ""]


def write_report(folder: str | Path, run: RunData) -> Path:
    """Writes ``report.md``, ``report.json`` and the PNGs into ``folder`` (made if needed); the report's path."""
    t0 = time.perf_counter()
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    md = ["# EgoWild2Dex loop run report", "",
          f"`{' '.join(run.command)}` — {run.duration_s:.0f} s, stopped by {run.stopped_by}; written "
          f"{time.strftime('%Y-%m-%d %H:%M:%S %Z')}.", ""]
    _episodes(run, out, md)
    _latency(run, out, md)
    _frames_and_ego(run, out, md)
    _takeover(run, md)
    _services(run, md)
    seconds = time.perf_counter() - t0
    md += [f"_Report written in {seconds:.2f} s._", ""]
    (out / "report.md").write_text("\n".join(md))
    numbers = {"command": run.command, "task": run.task, "duration_s": run.duration_s, "stopped_by": run.stopped_by,
               "episodes_requested": run.episodes_requested, "episodes": run.episodes, "latency": run.latency,
               "takeover": run.takeover, "takeover_skipped": run.takeover_skipped,
               "takeover_events": run.takeover_events, "modes": run.modes,
               "ego": {k: v for k, v in (run.ego or {}).items() if not isinstance(v, np.ndarray)},
               "services": run.services, "exit_codes": run.exit_codes, "launcher_errors": run.launcher_errors,
               "report_seconds": round(seconds, 3)}
    (out / "report.json").write_text(json.dumps(numbers, indent=1, default=str))
    return out / "report.md"
