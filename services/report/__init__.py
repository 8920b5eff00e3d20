"""The main job's run report (``python -m services.launcher --report DIR``).

    latency.py   obs -> chunk -> command latency from message stamps (transport-free)
    recorder.py  the bus subscriptions that feed it, camera frames, takeover events, mode changes
    takeover.py  one scripted takeover through teleop's HTTP API
    ego.py       an ego frame rendered with robot_sim's head camera, aligned by the alignment service's HTTP API
    http.py      stdlib HTTP helpers (JSON calls, one multipart POST)
    plots.py     the PNGs (matplotlib, Agg)
    writer.py    report.md + report.json
    run.py       ReportRun (gathers the parts while the launcher runs, writes at the end) and the launcher's finale
                 after the episodes (teleop restarted for the scripted takeover, the ego frame)
"""
