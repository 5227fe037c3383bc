"""Write the example frames of LaneChange-v0 shown in the README (and, with ``--video``, a video of one drive).

Usage: ``python docs/make_frames.py [--video DIR]``. The drive is seed 0 with the paper's baseline driver
(theta 0.5) and uniformly random recommendations from a fixed seed, so the frames repeat exactly.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
from gymnasium.wrappers import RecordVideo

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)

#: Decision steps whose frames are saved, with their file names.
FRAMES = {1: "lane_change_start.png", 37: "lane_change_stop_line.png"}
SEED = 0


def main() -> None:
    """Drive one episode and save the frames of :data:`FRAMES` next to this script."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path, help="also record the drive as an mp4 into this folder")
    args = parser.parse_args()
    env = gym.make("LaneChange-v0", render_mode="rgb_array")
    if args.video:
        env = RecordVideo(env, str(args.video), episode_trigger=lambda _: True, disable_logger=True)
    env.reset(seed=SEED)
    rng = np.random.default_rng(SEED)
    step, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(3)))
        step += 1
        done = terminated or truncated
        if step in FRAMES:
            imageio.imwrite(Path(__file__).parent / FRAMES[step], env.render())
    env.close()
    missing = [name for step_number, name in FRAMES.items() if step_number > step]
    if missing:
        raise RuntimeError(f"The drive ended after {step} steps, before the frames {missing}: change FRAMES.")


if __name__ == "__main__":
    main()
