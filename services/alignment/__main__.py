"""``python -m services.alignment [--host H] [--port P] [--checkpoint PATH_OR_NAME,...|none] [--device D]``.

With no ``--checkpoint`` it serves the shipped ``models/geoformer-default.safetensors`` (``settings.py``); when
that file is absent it warns and serves no model (POST routes answer 503). A named checkpoint that is missing
is an error (exit 1).

Serves GeoFormer over HTTP (see ``app.py`` for the routes). Flags override ``EW2D_ALIGN_*`` env vars (``--help``
lists them; ``--checkpoint`` takes a comma-separated list). Prints ``READY http://HOST:PORT`` once the socket
listens; the bus (a liveliness token only) connects in the background; SIGTERM / Ctrl-C stop it (exit 0).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys

# OpenMP threads that sleep when idle instead of spinning: on a machine whose cores are shared with other
# processes, spinning workers turn every parallel region into a wait for a descheduled thread (measured
# here: 20x slower at 2 threads). Set before torch loads OpenMP; an OMP_WAIT_POLICY in the env wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

from services.alignment.app import create_app  # noqa: E402
from services.alignment.engine import DEFAULT_MODEL, AlignmentEngine  # noqa: E402
from services.alignment.settings import AlignmentSettings  # noqa: E402
from services.kit import serve_http  # noqa: E402
from shared.bus import BusConnection  # noqa: E402
from shared.kit import parse_settings  # noqa: E402

log = logging.getLogger("ew2d.alignment")


def build_settings(argv: list[str] | None = None) -> AlignmentSettings:
    return parse_settings(AlignmentSettings, argv, prog="python -m services.alignment",
                          description="EgoWild2Dex alignment service (GeoFormer)")


def run(s: AlignmentSettings) -> int:
    if s.torch_threads:
        torch.set_num_threads(s.torch_threads)
    engine = AlignmentEngine(s.device, s.fused, s.model_dir, s.max_image_side, s.max_batch)
    for spec in s.checkpoint:
        try:
            log.info("loaded model %s on %s", engine.load(spec), engine.device)
        except FileNotFoundError as e:
            if spec != DEFAULT_MODEL:
                raise
            log.warning("the default model is missing (%s): not served", e)
    if not engine.models:
        log.warning("no model loaded: POST routes answer 503 until restarted with --checkpoint")
    with contextlib.ExitStack() as stack:
        bus = stack.enter_context(BusConnection(service="alignment", instance=s.instance)) if s.zenoh else None
        app = create_app(engine, api_key=s.api_key, max_body_bytes=s.max_body_bytes, jpeg_quality=s.jpeg_quality,
                         bus_state=(lambda: bus.state) if bus is not None else None)
        return serve_http(app, s.host, s.port)


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run(build_settings(argv))


if __name__ == "__main__":
    sys.exit(main())
