"""Dataset alignment as real processes: SIGKILL mid-run then resume gives every episode exactly once with the
frames of a clean run; the same through a real alignment server (--url, POST /v1/homography/batch)."""

import signal
import subprocess
import sys

import pytest

from shared.episodes import EpisodeStore
from tests.alignment.helpers import make_checkpoint
from tests.alignment.test_align_dataset import make_store, run_cli
from tests.conftest import REPO, free_port, spawn, stop, wait_line

EPISODES = 8  # + one robot episode (no ego camera), copied unchanged


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("align")
    model = make_checkpoint(root / "models" / "geo.safetensors")
    src = make_store(root / "src", episodes=EPISODES, steps=10, image_format="jpeg")
    rc, clean = run_cli(src.root, root / "clean", "--checkpoint", model, "--batch", "3", "--threads", "1")
    assert rc == 0 and clean["written"] == EPISODES + 1, clean
    return root, model, src, EpisodeStore(root / "clean", create=False)


def frame_files(store: EpisodeStore) -> dict[int, dict[str, bytes]]:
    """source episode -> {camera/frame file name: bytes}, for every episode of an aligned store."""
    out = {}
    for ep in store:
        src_index = ep.meta["alignment"]["source_episode"]
        assert src_index not in out, f"source episode {src_index} twice"
        out[src_index] = {f"{c}/{t}": ep.frame_path(c, t).read_bytes() for c in ep.cameras for t in range(len(ep))}
    return out


def test_killed_mid_run_then_resumed_gives_every_episode_once_with_clean_frames(setup):
    root, model, src, clean = setup
    dst = root / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "training.geoformer.align_dataset", str(src.root), str(dst),
                             "--checkpoint", str(model), "--batch", "3", "--threads", "1"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        wait_line(proc, "episode 1 ->")  # two episodes committed, the third under way
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL
    finally:
        stop(proc)
    partial = EpisodeStore(dst, create=False)
    done = len(partial)
    assert 2 <= done < EPISODES + 1  # killed mid-run: only whole episodes are visible
    rc, resumed = run_cli(src.root, dst, "--checkpoint", model, "--batch", "3", "--threads", "1")
    assert rc == 0, resumed
    assert resumed["skipped"] == done and resumed["written"] == EPISODES + 1 - done
    final = EpisodeStore(dst, create=False)
    assert final.partial_episodes() == []
    assert [ep.meta["alignment"]["source_episode"] for ep in final] == src.episode_indices()
    assert final.episode_indices() == src.episode_indices()
    assert frame_files(final) == frame_files(clean)  # byte for byte, every camera, every frame
    for a, b in zip(clean, final):
        assert (a.q == b.q).all() and (a.action == b.action).all() and a.instruction == b.instruction


def test_remote_alignment_through_a_real_server_equals_the_local_run(setup):
    root, model, src, clean = setup
    port = free_port()
    server = spawn("services.alignment", "--port", str(port), "--device", "cpu", "--no-zenoh",
                   "--checkpoint", str(model), "--torch-threads", "1")
    try:
        wait_line(server, "READY")
        url = f"http://127.0.0.1:{port}"
        rc, summary = run_cli(src.root, root / "remote", "--url", url, "--batch", "3")
        assert rc == 0, summary
        assert summary["url"] == url and summary["model"] == "geo" and summary["written"] == EPISODES + 1
        remote = EpisodeStore(root / "remote", create=False)
        assert frame_files(remote) == frame_files(clean)  # the same model: the same frames as the local run
        assert next(iter(remote)).meta["alignment"]["sha256"] == next(iter(clean)).meta["alignment"]["sha256"]
        rc, out = run_cli(src.root, root / "remote2", "--url", url, "--model", "ghost")
        assert rc == 2 and "model: " in out["stderr"] and "ghost" in out["stderr"]
        rc, out = run_cli(src.root, root / "remote3", "--url", url, "--batch", "64")  # over the server's limit
        assert rc == 2 and "413" in out["stderr"] and "images:" in out["stderr"]
        assert server.poll() is None
    finally:
        stop(server)
