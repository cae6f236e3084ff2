"""``World``: one environment under one parameter set — records, renders, cache, plan."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError
from vprbench.world.assemble import BakedStatic, assemble_scene, bake_static, paint_static
from vprbench.world.cache import CHUNK, RenderCache
from vprbench.world.conditions import condition_for
from vprbench.world.courtyard import courtyard_plan
from vprbench.world.dynamics import dynamic_segments
from vprbench.world.environments import ENVIRONMENTS, EnvironmentSpec
from vprbench.world.furnish import furnish_layout
from vprbench.world.layouts import LAYOUTS
from vprbench.world.lighting import FaceRef
from vprbench.world.noise import stable_seed
from vprbench.world.params import WorldParams
from vprbench.world.plan import Plan
from vprbench.world.render import Camera, Scene
from vprbench.world.sensor import Sensor
from vprbench.world.textures import Raster
from vprbench.world.trajectories import Path as CameraPath
from vprbench.world.trajectories import sample_path

#: bump whenever a change alters rendered pixels, so caches of older renders are not reused
#: (recorded in a run's manifest under dataset.environments.<env>.renderer_version from
#: version 3 on; a synthetic run without it was made by version 2 or older)
#: 2: lighting calibrated against COLD (issue 11); 3: rooms told apart, calibrated at
#: 64x256 as well as 128x512, a lit outdoor night (issue 24); 4: every room's walls in
#: its own colour and pattern, floor tones in turn, glazed corridor ends, a sunny camera
#: that exposes for the glare (issue 24)
RENDERER_VERSION = "4"

#: columns of ``World.records()``
RECORD_COLUMNS = [
    "id",
    "environment",
    "sequence",
    "condition",
    "role",
    "room",
    "x",
    "y",
    "yaw",
    "key",
]


@dataclass(frozen=True)
class Room:
    """A room of the floor plan (polygon vertices counter-clockwise, metres)."""

    name: str
    kind: str
    polygon: np.ndarray
    center: tuple[float, float]


def build_plan(template: str, seed: int) -> Plan:
    """The static plan of a template for a seed."""
    if template == "courtyard":
        return courtyard_plan(seed)
    if template not in LAYOUTS:
        raise VPRBenchError(
            f"unknown world template {template!r} (known: courtyard, {', '.join(sorted(LAYOUTS))})"
        )
    layout = LAYOUTS[template](np.random.default_rng(stable_seed(seed, "layout")))
    plan = furnish_layout(layout, seed)
    plan.route_hint = [layout.spine[0], layout.spine[1]]
    return plan


class World:
    """A synthetic environment: floor plan, camera sequences and a panorama renderer."""

    def __init__(self, spec: EnvironmentSpec, params: WorldParams | None = None) -> None:
        self.spec = spec
        self.name = spec.name
        self.params = params if params is not None else WorldParams()
        self._seed = stable_seed(spec.seed, self.params.seed)
        self.plan = build_plan(spec.template, self._seed)
        self.rooms: list[Room] = []
        if spec.has_rooms:
            for rp in self.plan.rooms:
                x0, y0, x1, y1 = rp.rect
                poly = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], np.float64)
                self.rooms.append(Room(rp.name, rp.kind, poly, rp.center))
        self._ts = self.params.resolved_texel_size()
        self._camera = Camera(
            self.params.height, self.params.width, self.params.vfov, self.params.camera_height
        )
        self._static_rows = np.array([(*s.a, *s.b) for s in self.plan.segments], np.float64)
        self._paths: dict[str, CameraPath] | None = None
        self._records: pd.DataFrame | None = None
        self._index: dict[str, tuple[str, int]] = {}
        self._painted: tuple[list[FaceRef], Raster] | None = None
        self._baked: dict[str, BakedStatic] = {}
        self._scenes: dict[str, Scene] = {}
        self._sensor = Sensor(stable_seed(self._seed, "noise-bank"))

    def __repr__(self) -> str:
        return f"World({self.name!r}, {self.params!r})"

    # --- sequences and records ---------------------------------------------------

    def sequences(self) -> list[tuple[str, str, str]]:
        """(sequence, condition, role) of every sequence: the map, one query each, validation.

        The validation sequence is COLD's Validation set: a separate trajectory under the
        map's condition, sampled like a query sequence, that picks fine-tuning checkpoints.
        """
        conds = self.spec.conditions
        queries = [(f"query-{c}", c, "query") for c in conds]
        return [("map", conds[0], "map"), *queries, ("validation", conds[0], "validation")]

    def _condition_of(self, sequence: str) -> str:
        for name, cond, _ in self.sequences():
            if name == sequence:
                return cond
        raise VPRBenchError(f"{self.name} has no sequence {sequence!r}")

    def paths(self) -> dict[str, CameraPath]:
        if self._paths is None:
            p = self.params
            out = {}
            for name, _, role in self.sequences():
                rng = np.random.default_rng(stable_seed(self._seed, "path", name))
                if role == "map":
                    out[name] = sample_path(
                        self.plan, self._static_rows, p.map_spacing, 0.0, p.map_yaw_jitter, rng
                    )
                else:
                    out[name] = sample_path(
                        self.plan,
                        self._static_rows,
                        p.query_spacing,
                        p.query_offset,
                        p.query_yaw_jitter,
                        rng,
                    )
            self._paths = out
        return self._paths

    def records(self) -> pd.DataFrame:
        """One row per image: id, environment, sequence, condition, role, room, x, y, yaw, key."""
        if self._records is None:
            rows = []
            for name, cond, role in self.sequences():
                path = self.paths()[name]
                for i, (x, y, yaw) in enumerate(zip(path.x, path.y, path.yaw, strict=True)):
                    key = f"{self.name}/{name}/{i:05d}"
                    self._index[key] = (name, i)
                    rows.append(
                        (
                            key,
                            self.name,
                            name,
                            cond,
                            role,
                            self.room_of(x, y),
                            float(x),
                            float(y),
                            float(yaw),
                            key,
                        )
                    )
            self._records = pd.DataFrame(rows, columns=RECORD_COLUMNS)
        return self._records.copy()

    def room_of(self, x: float, y: float) -> str:
        """Name of the room containing (x, y); "" outside every room or in room-less worlds."""
        if not self.spec.has_rooms:
            return ""
        i = self.plan.room_index(float(x), float(y))
        return self.plan.rooms[i].name if i >= 0 else ""

    # --- rendering ---------------------------------------------------------------

    def _locate(self, key: str) -> tuple[str, int]:
        if not self._index:
            self.records()
        try:
            return self._index[key]
        except KeyError:
            raise VPRBenchError(f"{self.name} has no image {key!r}") from None

    def render(self, key: str) -> np.ndarray:
        """The panorama of one record: uint8 (H, W, 3) RGB, bit-identical across runs."""
        sequence, i = self._locate(key)
        path = self.paths()[sequence]
        seed = stable_seed(self._seed, "sensor", sequence, i)
        return self.render_pose(
            float(path.x[i]), float(path.y[i]), float(path.yaw[i]), sequence, noise_seed=seed
        )

    def render_pose(
        self,
        x: float,
        y: float,
        yaw: float,
        sequence: str = "map",
        noise_seed: int | None = None,
    ) -> np.ndarray:
        """Render any pose with the scene (lighting, movable objects) of ``sequence``.

        ``noise_seed=None`` renders without sensor noise or exposure jitter.
        """
        scene = self._scene(sequence)
        if noise_seed is None:
            return self._camera.render(scene, x, y, yaw)
        packed = self._camera.render_packed(scene, x, y, yaw)
        rgb = packed.view(np.uint8).reshape(*packed.shape, 4)[..., :3]
        cond = condition_for(self._condition_of(sequence), self.plan.outdoor)
        # one sensor, finer pixels: read noise per pixel grows with the pixel count's square
        # root (the width at a fixed aspect), so a larger panorama is no cleaner once
        # averaged back to the calibration size (64x256)
        scale = self.params.noise * self.params.width / 256
        return self._sensor(rgb, cond, scale, noise_seed)

    def render_many(
        self,
        keys: Sequence[str],
        cache_dir: Path | str | None = None,
        progress: bool = False,
    ) -> np.ndarray:
        """Panoramas (N, H, W, 3) of ``keys``; with ``cache_dir``, stored and reused on disk."""
        from tqdm.auto import tqdm

        keys = list(keys)
        h, w = self.params.height, self.params.width
        out = np.empty((len(keys), h, w, 3), np.uint8)
        if not keys:
            return out
        located = [self._locate(k) for k in keys]
        if cache_dir is None:
            for n, key in enumerate(
                tqdm(keys, desc=f"render {self.name}", disable=not progress, unit="img")
            ):
                out[n] = self.render(key)
            return out
        cache = RenderCache(Path(cache_dir), self.name, self.fingerprint(), self._meta())
        chunks: dict[tuple[str, int], list[int]] = {}
        for n, (seq, i) in enumerate(located):
            chunks.setdefault((seq, i // CHUNK), []).append(n)
        todo: list[tuple[str, int, list[str]]] = []
        for (seq, c), positions in chunks.items():
            chunk_keys = self._chunk_keys(seq, c)
            images = cache.load(f"{seq}-{c:04d}", chunk_keys, (h, w, 3))
            if images is None:
                todo.append((seq, c, chunk_keys))
                continue
            for n in positions:
                out[n] = images[located[n][1] - c * CHUNK]
        total = sum(len(k) for _, _, k in todo)
        with tqdm(
            total=total, desc=f"render {self.name}", disable=not progress or not total, unit="img"
        ) as bar:
            for seq, c, chunk_keys in todo:
                images = np.empty((len(chunk_keys), h, w, 3), np.uint8)
                for j, key in enumerate(chunk_keys):
                    images[j] = self.render(key)
                    bar.update(1)
                cache.save(f"{seq}-{c:04d}", chunk_keys, images)
                for n in chunks[(seq, c)]:
                    out[n] = images[located[n][1] - c * CHUNK]
        return out

    def _chunk_keys(self, sequence: str, chunk: int) -> list[str]:
        count = len(self.paths()[sequence].x)
        stop = min(count, (chunk + 1) * CHUNK)
        return [f"{self.name}/{sequence}/{i:05d}" for i in range(chunk * CHUNK, stop)]

    def _meta(self) -> dict[str, Any]:
        return {
            "environment": self.name,
            "renderer_version": RENDERER_VERSION,
            "spec": _spec_dict(self.spec),
            "params": self.params.model_dump(),
        }

    def fingerprint(self) -> str:
        """SHA-256 (hex) of the environment spec, the parameters and the renderer version."""
        text = json.dumps(self._meta(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    # --- scene assembly ----------------------------------------------------------

    def _static(self) -> tuple[list[FaceRef], Raster]:
        if self._painted is None:
            self._painted = paint_static(self.plan, self._ts)
        return self._painted

    def _bake(self, condition: str) -> BakedStatic:
        if condition not in self._baked:
            refs, raster = self._static()
            cond = condition_for(condition, self.plan.outdoor)
            sky_seed = stable_seed(self._seed, "sky", condition)
            self._baked[condition] = bake_static(self.plan, refs, raster, cond, self._ts, sky_seed)
        return self._baked[condition]

    def _scene(self, sequence: str) -> Scene:
        if sequence not in self._scenes:
            baked = self._bake(self._condition_of(sequence))
            path = self.paths()[sequence]
            dynamic = dynamic_segments(
                self.plan,
                self._seed,
                sequence,
                np.stack([path.x, path.y], 1),
                self.params.dynamic_objects * self.spec.clutter,
            )
            self._scenes[sequence] = assemble_scene(
                self.plan, baked, self._static()[1], dynamic, self._ts, self._camera.tmax
            )
        return self._scenes[sequence]

    # --- plan drawing ------------------------------------------------------------

    def draw_plan(self, ax: Any) -> None:
        """Draw walls, furniture, door openings and room names on a matplotlib axis."""
        from matplotlib.collections import LineCollection

        # one collection per kind of line: a plan has about a thousand segments, and one
        # Line2D each made drawing the plan most of a run's report time
        styles = {
            "wall": {"colors": "0.15", "linewidths": 1.6, "capstyle": "butt"},
            "lintel": {"colors": "0.6", "linewidths": 0.8, "linestyles": ":"},
            "other": {"colors": "0.55", "linewidths": 0.6},
        }
        style_of = {"wall": "wall", "facade": "wall", "lintel": "lintel"}
        groups: dict[str, list[Any]] = {kind: [] for kind in styles}
        for seg in self.plan.segments:
            groups[style_of.get(seg.kind, "other")].append([seg.a, seg.b])
        for kind, lines in groups.items():
            if lines:
                ax.add_collection(LineCollection(lines, **styles[kind]))
        ax.autoscale_view()
        if self.plan.doors:
            centers = [door.center for door in self.plan.doors]
            xs, ys = zip(*centers, strict=True)
            ax.plot(xs, ys, marker="s", ms=3, color="tab:orange", ls="none")
        for room in self.rooms:
            ax.text(*room.center, room.name, ha="center", va="center", fontsize=7, color="tab:blue")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")


def _spec_dict(spec: EnvironmentSpec) -> dict[str, Any]:
    d = asdict(spec)
    d["conditions"] = list(spec.conditions)
    return d


def get_world(environment: str, params: WorldParams | dict[str, Any] | None = None) -> World:
    """The world of a registered environment; unknown names raise the registry's error."""
    spec = ENVIRONMENTS.get(environment)
    if isinstance(params, dict):
        params = WorldParams.model_validate(params)
    return World(spec, params)
