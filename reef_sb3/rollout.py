"""Roll out a scripted policy on ``ReefAUV-v0`` and save a picture of the episode.

``python -m reef_sb3.rollout --out runs/rollout`` (``make rollout``) writes ``episode.png``
(the top-down view at the end), ``frames.png`` (a strip of views during the episode) and
``summary.json`` (return, length, organisms found).

The scripted policy steers at the nearest organism of interest not yet found in the first
area of interest, and brakes astern whenever it is more than ``--edge`` m from the start
and moving outwards. It is a baseline to look at, not a learned policy.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image

import reef_sb3  # noqa: F401  (registers the envs)

FORWARD, RIGHT, LEFT, BACKWARD = 0, 1, 2, 3


def scripted_action(obs: np.ndarray, target: np.ndarray) -> int:
    """Steer towards ``target`` (world frame relative to the start, m)."""
    position, heading = obs[0:2], math.atan2(obs[3], obs[2])
    goal = target - position
    error = (math.atan2(goal[1], goal[0]) - heading + math.pi) % (2 * math.pi) - math.pi
    if abs(error) < math.radians(20):
        return FORWARD
    return LEFT if error > 0 else RIGHT


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/rollout"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--context",
        type=float,
        nargs=7,
        default=(0.0, 0.3, 0.0, 1.0, 0.0, 0.0, 0.0),
        metavar="C",
        help="current x y z [m/s, world] and the red blue green black mask (default: a 0.3 m/s "
        "northward current, red organisms of interest)",
    )
    parser.add_argument("--edge", type=float, default=5.0, help="turn-back distance [m]")
    args = parser.parse_args(argv)

    env = gym.make("ReefAUV-v0", context=args.context, render_mode="rgb_array")
    obs, _ = env.reset(seed=args.seed)
    field = env.unwrapped.organisms
    mask = np.asarray(args.context[3:]) > 0
    target = field.area_centres[np.flatnonzero(mask)[0]]
    frames, total, steps = [], 0.0, 0
    while True:
        # Brake astern when far out and moving outwards; otherwise steer at the nearest
        # organism of interest not yet found near the area (or at the area's centre).
        position, velocity = obs[0:2], obs[4:6]
        if np.linalg.norm(position) > args.edge and position @ velocity > 0:
            action = BACKWARD
        else:
            left = np.flatnonzero(mask[field.types] & ~field.found)
            left = left[np.linalg.norm(field.positions[left] - target, axis=1) < 3.0]
            aim = target
            if left.size:
                aim = field.positions[
                    left[np.argmin(np.linalg.norm(field.positions[left] - position, axis=1))]
                ]
            action = scripted_action(obs, aim)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        steps += 1
        if steps % 50 == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    final = env.render()
    env.close()

    args.out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(final).save(args.out / "episode.png")
    if frames:
        Image.fromarray(np.concatenate(frames[:6], axis=1)).save(args.out / "frames.png")
    summary = {
        "context": list(args.context),
        "seed": args.seed,
        "return": round(total, 3),
        "steps": steps,
        "success": info["is_success"],
        "failure_reason": info["failure_reason"],
        "found": info["found"],
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))
    print(f"wrote {args.out / 'episode.png'}")


if __name__ == "__main__":
    main()
