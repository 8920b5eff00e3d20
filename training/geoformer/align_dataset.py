"""Align every ego frame of an episode store into a new store (stage 2 of policy training reads the result).

    python -m training.geoformer.align_dataset SRC DST [--checkpoint CKPT | --url http://host:8010 [--model ID]]
        [--camera ego] [--output-camera NAME] [--batch 8] [--device auto] [--threads N] [--robot-image PNG]
        [--fill none|reference]

Each frame of ``--camera`` becomes I_ego^align = Warp(M_T * I_ego; T^-1) (paper eq. (5) = eq. (14), Appendix A)
at its own resolution, with T predicted by GeoFormer from the frame and the robot view (``align_sources``).
``--fill reference`` puts the robot view where the warped frame has no pixel (eq. (4)'s composite; default: black).
DST gets the same episodes in the same order (indices 0..n-1 in SRC's order, so equal to SRC's when those are
contiguous; each DST episode's meta names its source episode): metadata, actions, q/dq, stamps, instructions and
the other cameras' frames (their files copied byte for byte). By default the aligned frames **replace** the camera's
frames under the same name; with ``--output-camera NAME`` (another name) they are **added** as camera NAME and
the original frames are kept. Episodes without the camera are copied unchanged. Every DST episode's meta holds
``alignment``: source store, source episode index, camera, output camera, model id and sha256 (and url).

T comes from ``--checkpoint`` (default: the shipped models/geoformer-default.safetensors) run locally, or, with
``--url``, from a running alignment service's ``POST /v1/homography/batch`` (only homographies travel back; the
warp is applied here). Frames go in batches of ``--batch`` within one episode, so a frame's result never
depends on which run or batch position it had.

Crash safety and resume: each episode is written by ``EpisodeWriter`` into a partial folder and appears in DST by
one atomic rename, so a kill at any moment leaves only whole episodes. A rerun discards the partial folders,
skips the source episodes DST already holds (read from their ``alignment`` meta) and goes on: every episode ends
up exactly once, with the frames a clean run writes. One run per DST at a time (a lock file says so).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import sys
import time
from pathlib import Path

# OpenMP threads that sleep when idle instead of spinning: on a machine whose cores are shared with other
# processes, spinning workers turn every parallel region into a wait for a descheduled thread (measured
# here: 20x slower at 2 threads). Set before torch loads OpenMP; an OMP_WAIT_POLICY in the env wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from shared.episodes import Episode, EpisodeFormatError, EpisodeStore  # noqa: E402
from shared.images import EncodedImage, ImageSet, image_header_shape  # noqa: E402
from training.device import select_device  # noqa: E402
from training.geoformer.align_progress import Progress  # noqa: E402
from training.geoformer.align_sources import Frame, LocalWarps, RemoteError, RemoteWarps, view_at  # noqa: E402
from training.digest import file_digest  # noqa: E402
from training.geoformer.aligner import DEFAULT_CHECKPOINT, Aligner  # noqa: E402
from training.threads import set_torch_threads, thread_count  # noqa: E402

WRITER_KEYS = ("num_steps", "cameras", "has_dq", "finished_ns", "source", "instruction", "task", "image_format")
IDENTITY = ("source_store", "camera", "output_camera", "sha256", "fill")  # what a resumed run must share


def encoded_frame(ep: Episode, camera: str, t: int) -> EncodedImage:
    """A stored frame as its file bytes (copied to DST unchanged); the header is checked, nothing is decoded."""
    path = ep.frame_path(camera, t)
    data, fmt = path.read_bytes(), "png" if path.suffix == ".png" else "jpeg"
    shape = image_header_shape(data, fmt)
    if shape is None:
        raise EpisodeFormatError(f"unreadable frame {path}")
    return EncodedImage(data, fmt, (shape[0], shape[1], 3), field=str(path))


def ego_frame(enc: EncodedImage) -> Frame:
    bgr = cv2.imdecode(np.frombuffer(enc.data, np.uint8), cv2.IMREAD_COLOR)  # as Episode.frame decodes
    if bgr is None:
        raise EpisodeFormatError(f"unreadable frame {enc}")
    return Frame(enc.data, f"image/{enc.format}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def done_episodes(dst: EpisodeStore, identity: dict) -> set[int]:
    """Source indices DST already holds; a DST written with another model, camera or source is an error."""
    done: set[int] = set()
    for ep in dst:
        a = ep.meta.get("alignment")
        if not isinstance(a, dict) or "source_episode" not in a:
            raise ValueError(f"DST: {ep.path} was not written by align_dataset (no 'alignment' meta)")
        for key in IDENTITY:
            if a.get(key) != identity.get(key):
                raise ValueError(f"DST: {ep.path} has alignment.{key}={a.get(key)!r}, this run {identity.get(key)!r}; "
                                 "use a new DST")
        if a["source_episode"] in done:
            raise ValueError(f"DST: source episode {a['source_episode']} appears twice")
        done.add(a["source_episode"])
    return done


def align_episode(ep: Episode, dst: EpisodeStore, warps, identity: dict, batch: int, jpeg_quality: int,
                  progress: Progress, fill_view=None) -> Path:
    camera, out_cam = identity["camera"], identity["output_camera"]
    aligned = camera in ep.cameras
    if aligned and out_cam != camera and out_cam in ep.cameras:
        raise ValueError(f"--output-camera: episode {ep.index} already has a camera {out_cam!r}")
    meta = {k: v for k, v in ep.meta.items() if k not in WRITER_KEYS}
    meta["alignment"] = identity | {"source_episode": ep.index, "aligned": aligned}
    fmt = ep.meta.get("image_format", "jpeg")
    task = ep.meta.get("task", "")
    with dst.begin_episode(source=ep.source, instruction=ep.meta.get("instruction", ""), task=task,
                           image_format=fmt, jpeg_quality=jpeg_quality, **meta) as writer:
        for start in range(0, len(ep), batch):
            steps = range(start, min(start + batch, len(ep)))
            frames = {c: [encoded_frame(ep, c, t) for t in steps] for c in ep.cameras}
            out = None
            if aligned:
                egos = [ego_frame(enc) for enc in frames[camera]]
                T = warps.warps(egos, task)
                out = Aligner.apply_many(np.stack([f.rgb for f in egos]), T)
                if identity.get("fill") == "reference":  # eq. (4)'s composite: empty pixels from the robot view
                    out = Aligner.fill_many(out, T, fill_view(task, out.shape[1:3]))
                if out_cam == camera:
                    del frames[camera]  # replaced
            for j, t in enumerate(steps):
                images: dict = {c: encs[j] for c, encs in frames.items()}
                if out is not None:
                    images[out_cam] = out[j]
                writer.add_step(q=ep.q[t], action=ep.action[t], dq=None if ep.dq is None else ep.dq[t],
                                intervention=bool(ep.intervention[t]), instruction=ep.instruction[t],
                                stamp_ns=int(ep.stamp_ns[t]), images=ImageSet.adopt(images))
            progress.update(len(steps))
    return writer.committed_path


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m training.geoformer.align_dataset", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", type=Path, help="source episode store")
    ap.add_argument("dst", type=Path, help="destination episode store (created; resumed when it exists)")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT, help="GeoFormer model checkpoint")
    where.add_argument("--url", help="alignment service base URL (POST /v1/homography/batch) instead of a model")
    ap.add_argument("--model", help="with --url: the service's model id (default: its default model)")
    ap.add_argument("--api-key", help="with --url: the service's API key")
    ap.add_argument("--camera", default="ego", help="camera whose frames are aligned")
    ap.add_argument("--output-camera", help="camera name of the aligned frames (default: --camera, replacing)")
    ap.add_argument("--batch", type=int, default=8, help="frames per forward pass (within one episode)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N (local model)")
    ap.add_argument("--threads", type=thread_count, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--robot-image", type=Path, help="one robot view for every frame (default: the model's "
                    "reference view for the episode's task)")
    ap.add_argument("--jpeg-quality", type=int, default=95, help="quality of re-encoded aligned JPEG frames")
    ap.add_argument("--fill", choices=("none", "reference"), default="none",
                    help="what goes where the warped ego frame has no pixel: none (black, eq. (5) as it is) or "
                         "reference (the robot view it was aligned to, composited as in eq. (4); with --url only "
                         "with --robot-image)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar: a plain line every 30 s (for logs)")
    return ap


def robot_rgb(args) -> np.ndarray | None:
    """``--robot-image`` decoded to RGB uint8 (None when not given)."""
    if args.robot_image is None:
        return None
    bgr = cv2.imdecode(np.frombuffer(args.robot_image.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"--robot-image: {args.robot_image} is not a decodable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def make_warps(args) -> LocalWarps | RemoteWarps:
    if not args.url and (args.model or args.api_key):
        raise ValueError("--model / --api-key: only with --url")
    if args.url:
        return RemoteWarps(args.url, args.model, args.api_key,
                           args.robot_image.read_bytes() if args.robot_image else None)
    if not args.checkpoint.is_file():
        raise ValueError(f"--checkpoint: no file {args.checkpoint}")
    aligner = Aligner.from_checkpoint(args.checkpoint, select_device(args.device))
    return LocalWarps(aligner, args.checkpoint.stem, file_digest(args.checkpoint)[1], robot_rgb(args))


def make_fill_view(args, warps):
    """task, (h, w) -> the RGB robot view ``--fill reference`` composites: the one each frame was aligned to
    (``--robot-image``, else the local model's reference view of the task)."""
    if isinstance(warps, LocalWarps):
        return warps.fill_view
    rgb = robot_rgb(args)  # remote: run() has checked that --robot-image is given
    return lambda task, hw: view_at(rgb, hw)


def run(args) -> dict:
    if args.batch < 1:
        raise ValueError(f"--batch must be >= 1, got {args.batch}")
    set_torch_threads(args.threads)
    src = EpisodeStore(args.src, create=False)
    if args.dst.resolve() == args.src.resolve():
        raise ValueError("DST: must differ from SRC")
    dst = EpisodeStore(args.dst, fps=src.info.get("fps", 30.0))
    lock = open(dst.root / ".align.lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ValueError(f"DST: another align_dataset run is writing {dst.root}") from None
    if args.fill == "reference" and args.url and args.robot_image is None:
        raise ValueError("--fill reference: with --url it needs --robot-image (the service's reference views "
                         "do not travel)")
    warps = make_warps(args)
    identity = {"source_store": str(src.root.resolve()), "camera": args.camera,
                "output_camera": args.output_camera or args.camera} | warps.describe()
    fill_view = None
    if args.fill == "reference":
        identity["fill"] = "reference"  # recorded only when on: stores written before --fill resume as they were
        fill_view = make_fill_view(args, warps)
    discarded = dst.discard_partials()  # left by a killed run: never episodes
    done = done_episodes(dst, identity)
    todo = [ep for ep in src if ep.index not in done]
    t0, frames = time.perf_counter(), 0
    quiet = args.no_progress
    with Progress(sum(len(ep) for ep in todo), len(todo), every_s=30.0 if quiet else 2.0, bar=not quiet) as progress:
        for ep in todo:
            path = align_episode(ep, dst, warps, identity, args.batch, args.jpeg_quality, progress, fill_view)
            frames += len(ep)
            progress.episode_done()
            if not quiet:
                print(f"episode {ep.index} -> {path.name} ({len(ep)} frames)", flush=True)
    lock.close()
    return {"episodes": len(src), "written": len(todo), "skipped": len(done), "partials_discarded": discarded,
            "frames": frames, "seconds": round(time.perf_counter() - t0, 3)} | warps.describe()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = run(args)
    except (ValueError, FileNotFoundError, EpisodeFormatError, RemoteError) as e:
        print(f"align_dataset: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
