"""Render the pictures of the built-in simulator scenes used in ``docs/simulator.md``.

Run from the repository root::

    .venv/bin/python docs/make_pictures.py

Writes ``docs/img/<scene>.jpg`` (overview, sharp, 1024×768, 65° horizontal field) and
``docs/img/<scene>-marker.jpg`` (a close view of the Nestmarker next to the object), JPEG
quality 85 (each under 100 KB).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from edge import geometry  # noqa: E402
from edge.host.registry import PluginContext, PluginHost  # noqa: E402
from plugins.sim.camera import SimCamera  # noqa: E402
from plugins.sim.scene import builtin_scenes  # noqa: E402

VIEWS = {  # (camera position offset from the reference point, metres)
    "pump-room": np.array([1.35, -1.55, 0.95]),
    "pump-plinth": np.array([1.35, -1.55, 0.95]),
    "narrow-bay": np.array([2.2, -0.45, 1.05]),
}


def main() -> None:
    host = PluginHost()
    out = ROOT / "docs" / "img"
    out.mkdir(parents=True, exist_ok=True)
    for name in builtin_scenes():
        cam = SimCamera(
            PluginContext(host=host),
            scene=name,
            trajectory="random",
            frames=1,
            noise=False,
            motion_blur=False,
            auto_exposure=False,
        )
        cam.open()
        ref = cam.scene.reference_m
        offset = VIEWS.get(name, np.array([1.5, -1.5, 1.0]))
        for suffix, eye, look in (
            ("", ref + offset, ref),
            (
                "-marker",
                cam.scene.primary.t_world_mcs + np.array([0.25, -0.35, 0.55]),
                0.6 * cam.scene.primary.t_world_mcs + 0.4 * ref,
            ),
        ):
            view = cam.renderer.render(geometry.look_at(eye, look), eye)
            path = out / f"{name}{suffix}.jpg"
            cv2.imwrite(str(path), view.image, [cv2.IMWRITE_JPEG_QUALITY, 85])
            print("wrote", path.relative_to(ROOT))
        cam.close()


if __name__ == "__main__":
    main()
