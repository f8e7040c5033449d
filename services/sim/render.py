"""Offscreen pictures of the world: top-down, the head camera, a follow view (MuJoCo's renderer, headless).

``MUJOCO_GL=egl`` (set by ``teleolearn.sim`` unless already set) renders
without a display (Mesa llvmpipe here, ~60 ms per 320 x 240 frame).

- :func:`render_world` — an RGB array from a :class:`NaoWorld`.
- :func:`render_png` — the same as PNG bytes.
- :func:`handle_render` — the sim service's handler for a ``RenderRequest``:
  the dynamic fidelity renders its own world; the kinematic fidelity (no
  physics) is drawn by posing a standing NAO at its pose, and says so.
- ``python -m teleolearn.sim.render --live`` watches a walk on a desktop (``mujoco.viewer``).
"""

from __future__ import annotations

import io
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from teleolearn.sim.world import NaoWorld  # noqa: E402

CAMERAS = ("top", "head", "follow")
_renderers: dict[tuple[int, int, int], mujoco.Renderer] = {}
_pose_world: NaoWorld | None = None


def _renderer(world: NaoWorld, width: int, height: int) -> mujoco.Renderer:
    key = (id(world.model), width, height)
    r = _renderers.get(key)
    if r is None:
        r = _renderers[key] = mujoco.Renderer(world.model, height=height, width=width)
    return r


def _top_camera(world: NaoWorld, fovy: float = 45.0) -> mujoco.MjvCamera:
    """Straight down over the robot and the ball, far enough to see both."""
    x, y, _ = world.pose()
    bx, by = world.ball
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = ((x + bx) / 2, (y + by) / 2, 0.0)
    span = max(1.0, math.hypot(bx - x, by - y) + 0.8)
    cam.distance = span / 2 / math.tan(math.radians(fovy / 2))
    cam.elevation = -90.0
    cam.azimuth = 90.0  # +x to the right, +y up in the picture
    return cam


def _follow_camera(world: NaoWorld) -> mujoco.MjvCamera:
    """From the front-left of the robot, a little above, looking at its torso."""
    x, y, th = world.torso_pose()
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (x, y, 0.2)
    cam.distance = 0.95
    cam.elevation = -10.0
    cam.azimuth = math.degrees(th) + 125.0
    return cam


def render_world(world: NaoWorld, camera: str = "top", width: int = 320, height: int = 240,
                 live: bool = False) -> np.ndarray:
    """``live``: a frame of a moving picture, without shadows and the floor's reflection (about 4x cheaper on a
    software renderer such as llvmpipe)."""
    if camera not in CAMERAS:
        raise ValueError(f"camera {camera!r}: one of {CAMERAS}")
    r = _renderer(world, width, height)
    if camera == "top":
        r.update_scene(world.data, camera=_top_camera(world))
    elif camera == "head":
        r.update_scene(world.data, camera="head_camera")
    else:
        r.update_scene(world.data, camera=_follow_camera(world))
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
        r.scene.flags[flag] = not live
    return r.render().copy()


def render_view(world: NaoWorld, lookat: tuple[float, float, float], azimuth_deg: float, elevation_deg: float = -12.0,
                distance: float = 0.9, width: int = 320, height: int = 240) -> np.ndarray:
    """An RGB array from a free camera looking at ``lookat`` (the docs' pictures)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.azimuth, cam.elevation, cam.distance = azimuth_deg, elevation_deg, distance
    r = _renderer(world, width, height)
    r.update_scene(world.data, camera=cam)
    return r.render().copy()


def to_png(rgb: np.ndarray, compress_level: int = 6) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def render_png(world: NaoWorld, camera: str = "top", width: int = 320, height: int = 240,
               live: bool = False) -> bytes:
    return to_png(render_world(world, camera, width, height, live), 1 if live else 6)  # live: 3x faster, 20 % bigger


def world_of(fidelity) -> tuple[NaoWorld, bool]:
    """The world to draw for a fidelity, and whether it is physics."""
    global _pose_world
    w = getattr(fidelity, "world", None)
    if isinstance(w, NaoWorld):
        return w, True
    if _pose_world is None:
        _pose_world = NaoWorld()
    _pose_world.reset(fidelity.pose, fidelity.ball)  # not physics: a standing NAO put at the pose
    return _pose_world, False


def handle_render(fidelity, request):
    """Answer a ``RenderRequest`` for one robot's fidelity with a ``RenderReply``."""
    from teleolearn.contract import RenderReply

    world, physics = world_of(fidelity)
    png = render_png(world, request.camera, request.width, request.height, getattr(request, "live", False))
    return RenderReply(camera=request.camera, width=request.width, height=request.height, image=png,
                       t=float(world.time), physics=physics, fidelity=getattr(fidelity, "name", ""))


def live(move=(0.25, 0.0, 0.0), repeat: int = 8) -> None:  # pragma: no cover - needs a desktop
    """Watch the NAO walk in ``mujoco.viewer`` (desktop only)."""
    import time

    import mujoco.viewer

    from teleolearn.config import SimConfig
    from teleolearn.sim.dynamic import DynamicFidelity

    f = DynamicFidelity(SimConfig(fidelity="dynamic", physics_dt=0.005))
    with mujoco.viewer.launch_passive(f.world.model, f.world.data) as v:
        wall0, sim0 = time.perf_counter(), f.world.time

        def tick(_t):
            v.sync()
            lag = (f.world.time - sim0) - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)

        for _ in range(repeat):
            f.act(move, on_tick=tick)


if __name__ == "__main__":  # pragma: no cover
    import argparse

    ap = argparse.ArgumentParser(description="render the NAO (offscreen PNG) or watch it walk (--live)")
    ap.add_argument("--live", action="store_true")
    ap.add_argument("--camera", default="follow", choices=CAMERAS)
    ap.add_argument("--out", default="nao.png")
    a = ap.parse_args()
    if a.live:
        live()
    else:
        w = NaoWorld()
        w.step(50)
        open(a.out, "wb").write(render_png(w, a.camera, 640, 480))
        print("wrote", a.out)
