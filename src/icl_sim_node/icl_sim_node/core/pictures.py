"""Pictures of an episode: a grid of camera frames beside a top-down map with the robot's path."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from icl_sim_node.core.env import ICLKitchenEnv  # noqa: E402
from icl_sim_node.core.layout_grid import HEADING_STEPS, WALL  # noqa: E402
from icl_sim_node.core.objects import COLOURS, FLOOR_RGBA  # noqa: E402
from icl_sim_node.core.world import ACTION_NAMES, KitchenWorld, Pose  # noqa: E402

WALL_COLOUR = (0.3, 0.3, 0.3)
MAX_FRAMES = 12


@dataclass(frozen=True)
class Frame:
    """One step of an episode: the camera image, the pose, and a caption (e.g. what completed)."""

    image: np.ndarray
    pose: Pose
    caption: str
    key: bool = False


def record_oracle_episode(env: ICLKitchenEnv, seed: int) -> tuple[list[Frame], list[str], bool]:
    """Play the oracle through one episode of ``env``: its frames, the events of each step
    (``"step 3: completed 0: find bread"``) and whether it succeeded."""
    observation, info = env.reset(seed=seed)
    frames = [Frame(observation["image"], env.world.state.pose, "start")]
    log: list[str] = []
    success = False
    for step, action in enumerate(env.oracle_actions() or [], start=1):
        observation, _, terminated, truncated, info = env.step(action)
        log += [f"step {step}: {event}" for event in info["events"]]
        done = [e.split(": ", 1)[1] for e in info["events"] if e.startswith("completed")]
        caption = f"{step}: {' + '.join(done)}" if done else f"{step}: {ACTION_NAMES[action]}"
        frames.append(Frame(observation["image"], env.world.state.pose, caption, key=bool(done)))
        success = info["is_success"]
        if terminated or truncated:
            break
    return frames, log, success


def draw_map(ax: Axes, world: KitchenWorld, poses: Sequence[Pose]) -> None:
    """Top-down map of ``world``'s layout: walls, furniture, items, and the path through ``poses``."""
    layout = world.layout
    ax.add_patch(Rectangle((0, 0), layout.width, layout.height, color=FLOOR_RGBA[:3]))
    for x in range(layout.width):
        for y in range(layout.height):
            furniture = layout.furniture_at((x, y))
            if layout.symbol((x, y)) == WALL:
                ax.add_patch(Rectangle((x, y), 1, 1, color=WALL_COLOUR))
            elif furniture is not None:
                ax.add_patch(Rectangle((x, y), 1, 1, facecolor=COLOURS[furniture][:3], edgecolor="black", linewidth=0.3))
    for name, rects in layout.furniture.items():
        x0, y0, x1, y1 = rects[0]
        ax.text((x0 + x1 + 1) / 2, (y0 + y1 + 1) / 2, name, ha="center", va="center", fontsize=6,
                color="white" if name in ("shelf", "stove", "table", "cabinet") else "black")
    for item, (x, y) in layout.item_cells.items():
        inside = item in layout.item_containers  # drawn smaller, over what it starts in
        ax.add_patch(plt.Circle((x + 0.5, y + 0.5), 0.15 if inside else 0.3, facecolor=COLOURS[item][:3],
                                edgecolor="black", linewidth=0.5))
        ax.text(x + 0.5, y + (0.9 if inside else 0.1), item, ha="center", va="bottom" if inside else "top", fontsize=4.5)
    if poses:
        xs = [p.x + 0.5 for p in poses]
        ys = [p.y + 0.5 for p in poses]
        ax.plot(xs, ys, "-", color="crimson", linewidth=1.5, alpha=0.8)
        ax.plot(xs[0], ys[0], "o", color="crimson", markersize=5)
        end = poses[-1]
        dx, dy = HEADING_STEPS[end.heading]
        ax.arrow(end.x + 0.5, end.y + 0.5, 0.6 * dx, 0.6 * dy, head_width=0.35, color="crimson")
    ax.set_xlim(0, layout.width)
    ax.set_ylim(0, layout.height)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _chosen(frames: Sequence[Frame]) -> list[Frame]:
    """Every key frame, the first and last, then evenly spaced ones, up to MAX_FRAMES, in order."""
    indices = {0, len(frames) - 1} | {i for i, f in enumerate(frames) if f.key}
    spare = MAX_FRAMES - len(indices)
    if spare > 0:
        indices |= {int(round(i)) for i in np.linspace(0, len(frames) - 1, spare + 2)}
    return [frames[i] for i in sorted(indices)[:MAX_FRAMES]]


def episode_picture(world: KitchenWorld, frames: Sequence[Frame], title: str, path: str | Path) -> Path:
    """Save a PNG of up to 12 camera frames (key frames first) beside the top-down map."""
    if not frames:
        raise ValueError("an episode picture needs at least one frame")
    shown = _chosen(frames)
    columns = 4
    rows = (len(shown) + columns - 1) // columns
    figure = plt.figure(figsize=(2.0 * columns + 4.2, max(2.2 * rows, 4.2)), dpi=110)
    grid = figure.add_gridspec(rows, columns + 2)
    for index, frame in enumerate(shown):
        ax = figure.add_subplot(grid[index // columns, index % columns])
        ax.imshow(frame.image)
        ax.set_title(frame.caption, fontsize=7, color="darkgreen" if frame.key else "black")
        ax.axis("off")
    draw_map(figure.add_subplot(grid[:, columns:]), world, [f.pose for f in frames])
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return path
