"""Make the docs' pictures of the walking NAO: ``python -m teleolearn.sim.pictures`` -> docs/img/nao_*.png."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from teleolearn.config import SimConfig
from teleolearn.sim import render
from teleolearn.sim.dynamic import DynamicFidelity

DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"


def main(out: Path = DOCS_IMG) -> None:
    out.mkdir(parents=True, exist_ok=True)
    f = DynamicFidelity(SimConfig(fidelity="dynamic"), seed=0)
    f.reset((0.0, 0.0, 0.0), (1.2, 0.5))
    shots: dict[str, bytes] = {}

    def tick(t: float) -> None:
        # the middle of the third step's single support: the swing foot is at its highest
        if t >= 1.38 and "mid" not in shots:
            shots["mid"] = render.render_png(f.world, "follow", 640, 480)

    f.act((0.25, 0.0, 0.0), on_tick=tick)
    (out / "nao_midstep.png").write_bytes(shots["mid"])
    (out / "nao_top.png").write_bytes(render.render_png(f.world, "top", 480, 360))
    (out / "nao_head_camera.png").write_bytes(render.render_png(f.world, "head", 320, 240))
    getup_strip(out / "nao_getup.png")
    print("wrote", ", ".join(str(out / n) for n in ("nao_midstep.png", "nao_top.png", "nao_head_camera.png",
                                                    "nao_getup.png")))


def getup_strip(path: Path, every_s: float = 1.0, frames: int = 11) -> None:
    """Two rows of frames, every ``every_s`` sim seconds: getting up from the front, then from the back."""
    from PIL import Image, ImageDraw

    rows = []
    for towards in (0.0, math.pi):  # shoved from behind: on its front; from the front: on its back
        cfg = replace(SimConfig(fidelity="dynamic", friction=(1.0, 1.0), slope_deg_max=0.0), display_hz=1.0 / every_s)
        f = DynamicFidelity(cfg, seed=0)
        f.reset((0.0, 0.0, 0.0), (2.0, 0.0))
        f.push((60.0 * math.cos(towards), 60.0 * math.sin(towards), 0.0), 0.3)
        for _ in range(100):  # 1 s: the fall ends, it lies still
            f.controller.tick()

        def view() -> np.ndarray:
            x, y, _ = f.world.com()  # from its left, following it
            return render.render_view(f.world, (x, y, 0.2), 90.0, elevation_deg=-8.0, distance=1.0, width=240, height=200)

        shots, times = [view()], [0.0]

        def shot(_pose, t: float) -> None:
            if len(shots) < frames:
                shots.append(view())
                times.append(t)

        assert f.check_fall(on_pose=shot) and f.last_recovery == "get_up"
        while len(shots) < frames:  # standing, the strips as long as each other
            f.controller.stand_for(every_s)
            shot(None, times[-1] + every_s)
        strip = Image.fromarray(np.concatenate(shots, axis=1))
        draw = ImageDraw.Draw(strip)
        for i, t in enumerate(times):
            draw.text((240 * i + 6, 4), f"{t:.1f} s", fill=(255, 255, 255))
        draw.text((6, 186), ("from the front" if towards == 0.0 else "from the back") + f": {f.last_getup_s:.1f} s",
                  fill=(255, 255, 255))
        rows.append(np.asarray(strip))
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)


if __name__ == "__main__":
    main()
