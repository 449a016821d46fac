"""The shipped model (``models/registry/pump-room``): small, with its provenance in the
metadata, and as good on 200 unseen simulated views as its card says (re-rendered here,
run through onnxruntime as on the device), at least 5× better than the mean-pose baseline."""

from __future__ import annotations

import hashlib
import json

import pytest

from edge.host.registry import PluginHost
from edge.localization import shipped_registry

FOLDER = shipped_registry() / "pump-room"
pytestmark = pytest.mark.skipif(not (FOLDER / "card.json").exists(), reason="no shipped model")


@pytest.fixture(scope="module")
def card() -> dict:
    return json.loads((FOLDER / "card.json").read_text())


def test_the_shipped_model_is_small_and_says_where_it_came_from(card) -> None:
    from plugins.onnx_pose.model import OnnxPoseModel

    path = FOLDER / card["model"]
    assert path.stat().st_size <= 20 * 1024 * 1024
    assert hashlib.sha256(path.read_bytes()).hexdigest() == card["model_sha256"]
    c = OnnxPoseModel(path).contract
    assert c.object_id == "pump-room" and c.command.startswith("python -m models.build_shipped")
    assert c.training_data_sha256 == card["training_data_sha256"] and len(c.mean_pose) == 7
    assert card["rigs"] == ["nestmarker"] and card["rig"]["name"] == "nestmarker"


def test_the_card_s_figures_hold_on_the_unseen_views(card) -> None:
    from models.build_shipped import TEST_VIEWS, evaluate, test_views
    from plugins.onnx_pose.model import OnnxPoseModel

    model = OnnxPoseModel(FOLDER / card["model"])
    views = test_views(PluginHost(), model.contract.input)
    assert len(views.clean) == TEST_VIEWS == card["evaluation"]["test_set"]["views"]
    got = evaluate(FOLDER / card["model"], views, model.contract.mean_pose)
    for name in ("without_marker", "with_marker"):
        want = card["evaluation"][name]
        for key in ("position_mm", "rotation_deg"):
            for stat in ("mean", "median"):
                assert got[name]["model"][key][stat] == pytest.approx(
                    want["model"][key][stat], rel=0.10
                ), (name, key, stat)
        better = got[name]["better_than_baseline"]
        assert better["position_mean"] >= 5.0 and better["rotation_mean"] >= 5.0, better


def test_either_gives_one_image_per_view_the_marker_on_about_half() -> None:
    """``--marker either``: as many images as views, each view's own label, the image of
    a random half with the marker and of the other half without (``both``: twice)."""
    import numpy as np

    from models.build_shipped import training_images
    from models.data import TrainData
    from models.simdata import RenderedViews

    n = 64
    poses = np.random.default_rng(0).normal(size=(n, 7))
    marker = TrainData(np.full((n, 4, 4, 3), 200, np.uint8), poses, "o", "mcs", sources=[{}])
    clean = TrainData(np.full((n, 4, 4, 3), 10, np.uint8), poses.copy(), "o", "mcs")
    views = RenderedViews(marker, clean, 0.0)
    one = training_images(views, "either")
    assert len(one) == n and np.array_equal(one.poses, poses)
    shown = one.images[:, 0, 0, 0] == 200
    assert set(one.images[:, 0, 0, 0].tolist()) == {10, 200} and 20 < shown.sum() < 44
    assert np.all(views.marker.images == 200)  # the rendered set itself is left alone
    assert len(training_images(views, "both")) == 2 * n
