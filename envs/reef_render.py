"""Pictures of ``ReefAUV-v0``: a top-down image drawn with PIL, and PyBullet's GUI.

Nothing here runs unless the env was made with a ``render_mode``.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw

if TYPE_CHECKING:
    from reef_sb3.envs.reef_auv import ReefAUVEnv

TYPE_RGB: tuple[tuple[int, int, int], ...] = (
    (220, 40, 40),  # red
    (40, 90, 230),  # blue
    (30, 170, 60),  # green
    (20, 20, 20),  # black
)
_SAND = (226, 213, 170)
_OUTSIDE = (196, 184, 146)


def draw_top_down(env: ReefAUVEnv, size: int) -> np.ndarray:
    """Top-down view, world x to the right and y up: the search disc, each type's area,
    the organisms (found ones white, ringed in their type's colour; types of interest drawn
    larger), the track,
    the vehicle and its heading, the detection radius and the current.

    :return: (size, size, 3) uint8 image.
    """
    half = env.failure_distance * 1.15  # [m] shown from the start to each edge
    scale = size / (2.0 * half)  # [px/m]
    ox, oy = env.start

    def px(x: float, y: float) -> tuple[float, float]:
        return (x - ox + half) * scale, (half - (y - oy)) * scale

    image = Image.new("RGB", (size, size), _OUTSIDE)
    draw = ImageDraw.Draw(image)
    r_fail = env.failure_distance * scale
    cx, cy = px(ox, oy)
    draw.ellipse(
        (cx - r_fail, cy - r_fail, cx + r_fail, cy + r_fail),
        fill=_SAND,
        outline=(90, 80, 60),
        width=2,
    )

    field = env.organisms
    r_area = field.area_radius * scale
    for centre, rgb in zip(field.area_centres, TYPE_RGB, strict=False):
        ax, ay = px(ox + centre[0], oy + centre[1])
        faint = tuple(int(0.75 * s + 0.25 * c) for s, c in zip(_SAND, rgb, strict=True))
        draw.ellipse((ax - r_area, ay - r_area, ax + r_area, ay + r_area), outline=faint, width=2)

    mask = env.context[3:] > 0
    for (x, y), kind, found in zip(field.positions, field.types, field.found, strict=True):
        rad = max(1.5, size / 240) * (1.6 if mask[kind] else 1.0)
        qx, qy = px(x, y)
        box = (qx - rad, qy - rad, qx + rad, qy + rad)
        if found:  # found ones are drawn as white discs ringed in their type's colour
            draw.ellipse(box, fill=(255, 255, 255), outline=TYPE_RGB[kind], width=2)
        else:
            draw.ellipse(box, fill=TYPE_RGB[kind])

    if len(env._track) > 1:
        draw.line([px(x, y) for x, y in env._track], fill=(255, 140, 0), width=2)
    pos, heading, _, _ = env.vehicle.state()
    vx, vy = px(pos[0], pos[1])
    r_det = field.detection_radius * scale
    draw.ellipse((vx - r_det, vy - r_det, vx + r_det, vy + r_det), outline=(255, 255, 255), width=1)
    hull = env.vehicle.params.length * scale
    c, s = math.cos(heading), math.sin(heading)
    nose = (vx + c * hull * 0.6, vy - s * hull * 0.6)
    tail_l = (vx - c * hull * 0.4 - s * hull * 0.15, vy + s * hull * 0.4 - c * hull * 0.15)
    tail_r = (vx - c * hull * 0.4 + s * hull * 0.15, vy + s * hull * 0.4 + c * hull * 0.15)
    draw.polygon([nose, tail_l, tail_r], fill=(255, 200, 0), outline=(0, 0, 0))

    current = env.context[:2]
    arrow_len = size * 0.06 * float(np.linalg.norm(current)) / 0.5
    if arrow_len > 0:
        ux, uy = current / np.linalg.norm(current)
        start = (size * 0.1, size * 0.1)
        end = (start[0] + ux * arrow_len, start[1] - uy * arrow_len)
        draw.line([start, end], fill=(0, 60, 160), width=3)
        draw.ellipse((end[0] - 3, end[1] - 3, end[0] + 3, end[1] + 3), fill=(0, 60, 160))
    draw.text(
        (size * 0.02, size * 0.94),
        f"t={env._steps / env.ctrl_freq:.1f}s  found {int(field.found_per_type[mask].sum())}"
        f"/{int(field.counts[mask].sum())} of interest  current "
        f"({', '.join(f'{c:.2f}' for c in env.context[:3])}) m/s",
        fill=(0, 0, 0),
    )
    return np.asarray(image)


def update_gui(env: ReefAUVEnv, viewer: dict[str, Any] | None) -> dict[str, Any]:
    """Show the episode in PyBullet's GUI: organisms as visual-only markers (made at the
    first call of each episode), found ones turned white; the camera follows the vehicle.
    Sleeps to play at ``ctrl_freq``. Returns the viewer state to pass back next time."""
    client = env._client
    assert client is not None
    episode = id(field := env.organisms.positions)
    if viewer is None or viewer["episode"] != episode:
        if viewer is not None:
            for body in viewer["bodies"]:
                client.removeBody(body)
        shapes = [
            client.createVisualShape(
                client.GEOM_SPHERE, radius=0.08, rgbaColor=(*np.array(rgb) / 255, 1)
            )
            for rgb in TYPE_RGB
        ]
        bodies = [
            client.createMultiBody(baseVisualShapeIndex=shapes[kind], basePosition=(x, y, 0.0))
            for (x, y), kind in zip(field, env.organisms.types, strict=True)
        ]
        viewer = {"episode": episode, "bodies": bodies, "white": set(), "last": time.time()}
    for index in np.flatnonzero(env.organisms.found):
        if index not in viewer["white"]:
            client.changeVisualShape(viewer["bodies"][index], -1, rgbaColor=(1, 1, 1, 1))
            viewer["white"].add(index)
    pos, heading, _, _ = env.vehicle.state()
    client.resetDebugVisualizerCamera(6.0, math.degrees(heading) - 90.0, -35.0, pos)
    wait = 1.0 / env.ctrl_freq - (time.time() - viewer["last"])
    if wait > 0:
        time.sleep(wait)
    viewer["last"] = time.time()
    return viewer
