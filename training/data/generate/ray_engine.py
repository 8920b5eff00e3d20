"""Shards as Ray tasks: across the machines of a Ray cluster (or a local one), every worker writing into one store
on a shared filesystem (collision-free: see ``shards``). Each task runs the shard's command line
(``shards.shard_argv``), so a worker needs this project and its venv, and the arguments cross as plain strings
(Ray itself serialises the task function with cloudpickle; no project data goes through it).

    python -m training.data.generate --source HT --task open_box --episodes 1000 --out /shared/store \\
        --engine ray --shards 64 [--ray-address auto]
"""

from __future__ import annotations

import subprocess

import ray

from shared.episodes import EpisodeStore
from training.data.generate.shards import Shard, shard_argv
from training.data.generate.sources import GenConfig


@ray.remote(num_cpus=1)
def _run(argv: list[str]) -> dict:
    proc = subprocess.run(argv, capture_output=True, text=True)
    return {"argv": argv, "returncode": proc.returncode, "stderr_tail": proc.stderr[-2000:],
            "node": ray.get_runtime_context().get_node_id()}


def run_ray(root, source: str, task: str, episodes: int, shards: int, cfg: GenConfig = GenConfig(),
            address: str | None = None, num_cpus: int | None = None) -> list[dict]:
    """One Ray task per shard; ``address``: an existing cluster (None: start a local one of ``num_cpus``)."""
    EpisodeStore(root)  # created once by the driver (concurrent creators race on dataset.json's temporary file)
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    try:
        refs = [_run.remote(shard_argv(root, source, task, episodes, Shard(i, shards), cfg, progress=False))
                for i in range(shards)]
        return ray.get(refs)
    finally:
        if started:
            ray.shutdown()
