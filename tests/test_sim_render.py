"""Offscreen pictures (MuJoCo renderer, headless EGL): top-down and head camera, through the render handler."""

import numpy as np
import pytest

from teleolearn.config import SimConfig
from teleolearn.contract import RenderReply, RenderRequest, decode, encode
from teleolearn.sim.fidelity import KinematicFidelity


@pytest.fixture(scope="module")
def render():
    from teleolearn.sim import render as r
    from teleolearn.sim.world import NaoWorld

    try:
        r.render_world(NaoWorld(), "top", 64, 48)
    except Exception as e:  # no EGL on this machine: make test installs libegl1 + Mesa where missing
        pytest.fail(f"no offscreen GL (apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri): {e}")
    return r


def test_top_and_head_images(render):
    from teleolearn.sim.world import NaoWorld

    w = NaoWorld()
    w.reset((0.0, 0.0, 0.0), (1.0, 0.0))
    top = render.render_world(w, "top", 160, 120)
    head = render.render_world(w, "head", 160, 120)
    assert top.shape == (120, 160, 3) and head.shape == (120, 160, 3)
    assert top.std() > 5 and head.std() > 5  # not blank
    # the orange ball is in the top view, and straight ahead in the head camera's lower half
    def orange(img):
        r, g, b = img[..., 0].astype(int), img[..., 1].astype(int), img[..., 2].astype(int)
        return (r > 180) & (g > 60) & (g < 170) & (b < 80)
    assert orange(top).sum() > 3
    ys, xs = np.nonzero(orange(head))
    assert len(xs) > 3 and abs(xs.mean() - 80) < 20 and ys.mean() > 60


def test_render_handler_dynamic_and_kinematic(render):
    from teleolearn.sim.dynamic import DynamicFidelity

    dyn = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=0)
    rep = render.handle_render(dyn, RenderRequest(camera="top", width=96, height=64))
    rep = decode(encode(rep), RenderReply)
    assert rep.image[:8] == b"\x89PNG\r\n\x1a\n" and rep.physics and rep.fidelity == "dynamic"
    kin = KinematicFidelity(SimConfig(), seed=0)
    kin.reset((1.0, 1.0, 0.5), (2.0, 2.0))
    rep = render.handle_render(kin, RenderRequest(camera="head", width=96, height=64))
    assert rep.image[:4] == b"\x89PNG" and not rep.physics  # drawn, not simulated: says so
