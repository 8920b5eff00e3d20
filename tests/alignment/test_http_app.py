"""The HTTP contract of the alignment service (FastAPI TestClient): schemas, status codes, `detail` on errors."""

import cv2
import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from services.alignment.app import create_app
from services.alignment.engine import AlignmentEngine
from training.geoformer.aligner import Aligner
from tests.alignment.helpers import jpeg, make_checkpoint, png, png_header_only, scene


@pytest.fixture(scope="module")
def ckpt_path(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("models") / "tiny-geo.safetensors")


@pytest.fixture(scope="module")
def client(ckpt_path):
    engine = AlignmentEngine("cpu", model_dir=ckpt_path.parent, max_image_side=2048, max_batch=4)
    engine.load("tiny-geo")  # by name, looked up in model_dir
    with TestClient(create_app(engine, max_body_bytes=4 << 20)) as c:
        yield c


EGO, ROB = scene(96, 128, 1), scene(96, 128, 2)


def post(client, route, files, data=None):
    return client.post(route, files=files, data=data or {})


def test_health_and_models(client, ckpt_path):
    health = client.get("/healthz").json()
    assert health == {"status": "ok", "models": ["tiny-geo"], "device": "cpu", "bus": "disabled"}
    body = client.get("/v1/models").json()
    assert body["default"] == "tiny-geo"
    (m,) = body["models"]
    assert m["input_size"] == [48, 64] and m["num_steps"] == 5 and m["reference_tasks"] == ["task0", "task1"]
    assert m["size_bytes"] > 0 and len(m["sha256"]) == 64 and m["meta"] == {"trained": False, "seed": 0}


def test_homography_schema_and_matrix_consistency(client):
    r = post(client, "/v1/homography", {"image": ("e.png", png(EGO), "image/png"),
                                        "robot_image": ("r.jpg", jpeg(ROB), "image/jpeg")})
    assert r.status_code == 200, r.text
    b = r.json()
    assert (b["model_id"], b["width"], b["height"], b["robot_view"]) == ("tiny-geo", 128, 96, "upload")
    H_re, H_er = np.array(b["robot_to_ego"]), np.array(b["ego_to_robot"])
    assert H_re.shape == H_er.shape == (3, 3)
    assert np.allclose(H_re @ H_er, np.eye(3), atol=1e-6)
    assert 0.0 <= b["coverage"] <= 1.0 and b["latency_ms"] > 0
    assert abs(np.linalg.det(np.array(b["normalized_T"])) - 1.0) < 1e-4


def test_align_matches_the_returned_pixel_homography(client):
    for h, w in ((96, 128), (150, 200)):
        ego = scene(h, w, 5)
        files = {"image": ("e.png", png(ego), "image/png"), "robot_image": ("r.png", png(ROB), "image/png")}
        H = np.array(post(client, "/v1/homography", files).json()["ego_to_robot"])
        r = post(client, "/v1/align", {"image": ("e.png", png(ego), "image/png"),
                                       "robot_image": ("r.png", png(ROB), "image/png")})
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        assert r.headers["x-model-id"] == "tiny-geo" and float(r.headers["x-latency-ms"]) > 0
        aligned = cv2.cvtColor(cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert aligned.shape == ego.shape
        ref = cv2.warpPerspective(ego, H, (w, h), flags=cv2.INTER_LINEAR)
        inner = cv2.erode((ref.max(-1) > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        inner &= cv2.erode((aligned.max(-1) > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        assert inner.mean() > 0.2
        assert np.abs(aligned.astype(float) - ref.astype(float))[inner].mean() < 2.0


def test_align_jpeg_and_reference_views(client):
    r = post(client, "/v1/align", {"image": ("e.png", png(EGO), "image/png")}, {"task": "task1", "format": "jpeg"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.headers["x-robot-view"] == "reference:task1"
    b = post(client, "/v1/homography", {"image": ("e.png", png(EGO), "image/png")}, {"task": "task0"}).json()
    assert b["robot_view"] == "reference:task0" and b["task"] == "task0"


def test_batch_equals_single_calls(client):
    egos = [scene(96, 128, s) for s in (1, 3, 4)]
    files = [("images", (f"{i}.png", png(e), "image/png")) for i, e in enumerate(egos)]
    files.append(("robot_images", ("r.png", png(ROB), "image/png")))
    r = client.post("/v1/homography/batch", files=files)
    assert r.status_code == 200, r.text
    results = r.json()["results"]
    assert len(results) == 3
    for e, res in zip(egos, results):
        single = post(client, "/v1/homography", {"image": ("e.png", png(e), "image/png"),
                                                 "robot_image": ("r.png", png(ROB), "image/png")}).json()
        assert np.allclose(res["ego_to_robot"], single["ego_to_robot"], atol=1e-4)


@pytest.mark.parametrize("files,data,status,field", [
    ({"image": ("x.png", b"not an image at all", "image/png")}, {"task": "task0"}, 422, "image:"),
    ({"image": ("x.png", b"", "image/png")}, {"task": "task0"}, 422, "image: empty"),
    ({"image": ("x.txt", b"hello", "text/plain")}, {"task": "task0"}, 415, "image: content type"),
    ({"image": ("x.png", png_header_only(50000, 50000), "image/png")}, {"task": "task0"}, 413, "image:"),
    ({"image": ("x.png", png_header_only(0, 64), "image/png")}, {"task": "task0"}, 422, "zero dimension"),
    ({"image": ("x.png", png(scene(4, 4)), "image/png")}, {"task": "task0"}, 422, "too small"),
    ({"image": ("e.png", png(EGO), "image/png")}, {"task": "nope"}, 422, "task:"),
    ({"image": ("e.png", png(EGO), "image/png")}, {}, 422, "robot_image:"),
    ({"image": ("e.png", png(EGO), "image/png")}, {"task": "task0", "model": "ghost"}, 404, "model:"),
    ({"robot_image": ("r.png", png(ROB), "image/png")}, {"task": "task0"}, 422, "image:"),
    ({"image": ("e.png", png(EGO), "image/png"), "robot_image": ("r.png", b"junk", "image/png")}, {}, 422,
     "robot_image:"),
])
def test_bad_homography_requests(client, files, data, status, field):
    r = post(client, "/v1/homography", files, data)
    assert r.status_code == status, r.text
    assert isinstance(r.json()["detail"], str) and field in r.json()["detail"]


def test_bad_align_batch_and_body_requests(client):
    r = post(client, "/v1/align", {"image": ("e.png", png(EGO), "image/png")}, {"task": "task0", "format": "gif"})
    assert r.status_code == 422 and r.json()["detail"].startswith("format:")
    r = client.post("/v1/homography", json={"image": "abc"})
    assert r.status_code == 415 and r.json()["detail"].startswith("content-type:")
    r = client.post("/v1/homography/batch", files=[("images", ("e.png", png(EGO), "image/png"))] * 5,
                    data={"task": "task0"})
    assert r.status_code == 413 and "batch limit" in r.json()["detail"]
    files = [("images", ("e.png", png(EGO), "image/png"))] * 3
    files += [("robot_images", ("r.png", png(ROB), "image/png"))] * 2
    r = client.post("/v1/homography/batch", files=files)
    assert r.status_code == 422 and r.json()["detail"].startswith("robot_images:")
    big = np.random.default_rng(0).integers(0, 255, (1500, 1500, 3), np.uint8)
    r = post(client, "/v1/homography", {"image": ("big.png", png(big), "image/png")}, {"task": "task0"})
    assert r.status_code == 413 and r.json()["detail"].startswith("body:")
    assert client.get("/healthz").status_code == 200  # still serving


def test_metrics_count_requests(client):
    post(client, "/v1/homography", {"image": ("e.png", png(EGO), "image/png")}, {"task": "task0"})
    text = client.get("/metrics").text
    assert 'ew2d_align_requests_total{route="/v1/homography",status="200"}' in text
    assert "ew2d_align_inference_seconds_bucket" in text and "ew2d_align_models_loaded 1.0" in text


def test_auth_and_no_model(ckpt_path):
    engine = AlignmentEngine("cpu")
    with TestClient(create_app(engine, api_key="s3cret")) as c:
        assert c.get("/v1/models").status_code == 401
        assert c.get("/v1/models", headers={"Authorization": "Bearer s3cret"}).json()["models"] == []
        r = c.post("/v1/homography", files={"image": ("e.png", png(EGO), "image/png")},
                   headers={"Authorization": "Bearer s3cret"})
        assert r.status_code == 503 and r.json()["detail"].startswith("model:")
        assert c.get("/healthz").status_code == 200
    with pytest.raises(FileNotFoundError):
        engine.load("missing-model")


def test_align_fill_reference_composites_the_robot_view(client):
    """fill=reference: where the warp has full support the plain output, elsewhere the uploaded robot view
    (eq. (4)'s composite); a bad fill names the field."""
    files = {"image": ("e.png", png(EGO), "image/png"), "robot_image": ("r.png", png(ROB), "image/png")}
    dec = lambda r: cv2.cvtColor(cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR),  # noqa: E731
                                 cv2.COLOR_BGR2RGB).astype(float)
    plain = dec(post(client, "/v1/align", files))
    r = post(client, "/v1/align", files, {"fill": "reference"})
    assert r.status_code == 200, r.text
    filled = dec(r)
    T = torch.tensor(post(client, "/v1/homography", files).json()["normalized_T"], dtype=torch.float32)[None]
    support = Aligner.apply(np.full_like(EGO, 255), T).astype(float) / 255.0
    assert (support < 0.99).mean() > 0.01  # some pixels get some of the robot view: the check is not vacuous
    assert np.abs(filled - np.clip(plain + (1.0 - support) * ROB, 0, 255)).max() <= 1.5
    r = post(client, "/v1/align", files, {"fill": "inpaint"})
    assert r.status_code == 422 and r.json()["detail"].startswith("fill:")
