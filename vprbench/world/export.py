"""Export a synthetic world as files: the COLD folder layout, a contact sheet, a plan."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from vprbench.world.cache import CHUNK
from vprbench.world.world import World


def cold_set_name(role: str, condition: str) -> str:
    """COLD's set folder: ``Train`` (map), ``Validation``, ``Test<Condition>`` (queries)."""
    if role == "validation":
        return "Validation"
    return "Train" if role == "map" else f"Test{condition.capitalize()}"


def cold_file_name(index: int, x: float, y: float, yaw: float) -> str:
    return f"img{index:05d}_x{x:.3f}_y{y:.3f}_a{yaw:.2f}.png"


def write_cold_layout(world: World, out_dir: Path, progress: bool = False) -> Path:
    """Write every panorama as ``<out>/<Set>/<room>/<name>_x<X>_y<Y>_a<A>.png``; return out.

    Set is ``Train`` (map), ``Validation`` or ``Test<Condition>``; room-less worlds use
    the folder ``none``.
    """
    from tqdm.auto import tqdm

    out = Path(out_dir)
    table = world.records()
    index = table.groupby("sequence").cumcount().to_numpy()
    with tqdm(
        total=len(table), desc=f"export {world.name}", disable=not progress, unit="img"
    ) as bar:
        for start in range(0, len(table), CHUNK):
            rows = table.iloc[start : start + CHUNK]
            images = world.render_many(list(rows["key"]))
            for k, (row, image) in enumerate(zip(rows.itertuples(), images, strict=True)):
                folder = out / cold_set_name(row.role, row.condition) / (row.room or "none")
                folder.mkdir(parents=True, exist_ok=True)
                name = cold_file_name(int(index[start + k]), row.x, row.y, row.yaw)
                if not cv2.imwrite(str(folder / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
                    raise OSError(f"could not write {folder / name}")
                bar.update(1)
    return out


def write_preview(world: World, out_dir: Path, per_room: int = 2) -> list[Path]:
    """A labelled contact sheet (rooms x conditions) and a floor plan with all trajectories."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = world.records()
    maps = table[table["role"] == "map"]
    if world.rooms:
        groups = [(room.name, maps[maps["room"] == room.name]) for room in world.rooms]
    else:
        step = max(1, len(maps) // 6)
        groups = [(f"#{i}", maps.iloc[i : i + 1]) for i in range(0, len(maps), step)][:6]
    picks = []
    for label, group in groups:
        for j in range(min(per_room, len(group))):
            picks.append((label, group.iloc[(j + 1) * len(group) // (per_room + 1)]))
    sequences = [s for s in world.sequences() if s[2] == "query"]
    fig, axes = plt.subplots(
        len(picks),
        len(sequences),
        squeeze=False,
        figsize=(3.2 * len(sequences), 0.95 * len(picks) + 0.6),
    )
    for i, (label, row) in enumerate(picks):
        for j, (seq, cond, _) in enumerate(sequences):
            image = world.render_pose(row["x"], row["y"], row["yaw"], seq, noise_seed=i)
            ax = axes[i][j]
            ax.imshow(image)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(cond, fontsize=9)
            if j == 0:
                ax.set_ylabel(label, fontsize=7, rotation=0, ha="right", va="center")
    fig.suptitle(f"{world.name}: same poses under each condition", fontsize=10)
    fig.tight_layout()
    sheet = out / f"{world.name}-preview.png"
    fig.savefig(sheet, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 6))
    world.draw_plan(ax)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (seq, _, _) in enumerate(world.sequences()):
        rows = table[table["sequence"] == seq]
        ax.plot(rows["x"], rows["y"], ".", ms=2, color=colors[k % len(colors)], label=seq)
        if seq == "map":
            yaw = np.radians(rows["yaw"].to_numpy()[::8])
            ax.quiver(
                rows["x"].to_numpy()[::8],
                rows["y"].to_numpy()[::8],
                np.cos(yaw),
                np.sin(yaw),
                color=colors[0],
                scale=40,
                width=0.002,
            )
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{world.name}: floor plan and camera trajectories")
    fig.tight_layout()
    plan = out / f"{world.name}-plan.png"
    fig.savefig(plan, dpi=120)
    plt.close(fig)
    return [sheet, plan]
