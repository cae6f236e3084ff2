"""Scene assembly: paint the static world once, bake it per condition, add movable objects.

The renderer wants one flat texel atlas. Per condition it holds, in this order: every
static face (u-major texels, see ``texels``), the floor raster, the ceiling raster (or
the sky outdoors). Per sequence the faces of its movable objects are appended.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vprbench.world.conditions import Condition
from vprbench.world.lighting import Baker, FaceRef, sky_radiance
from vprbench.world.plan import Plan, Segment
from vprbench.world.render import Scene, SegmentArrays, pack_rgb
from vprbench.world.textures import Raster, paint_face, paint_raster

#: outdoor sky texture: elevation bins (horizon to the top of the view) x azimuth bins
SKY_SHAPE = (48, 256)


@dataclass
class BakedStatic:
    """The static part of the atlas under one condition, and the baker that lit it."""

    baker: Baker
    atlas: np.ndarray  # (N, 3) uint8
    face_off: np.ndarray  # (F,) first texel of every static face
    face_nu: np.ndarray
    face_nz: np.ndarray
    face_scale: np.ndarray  # texels per metre
    floor_off: int
    ceiling_off: int  # -1 outdoors
    sky_off: int  # -1 indoors


def texels(face: np.ndarray) -> np.ndarray:
    """Face texels (nz, nu, 3) -> (nu * nz, 3), u-major, the order the renderer indexes."""
    return np.ascontiguousarray(face.transpose(1, 0, 2)).reshape(-1, 3)


def paint_faces(segments: list[Segment], ts: float) -> list[FaceRef]:
    """Both faces of every segment, painted (albedo, emission) but not yet lit."""
    refs = []
    for seg in segments:
        for side, face in ((0, seg.left), (1, seg.right)):
            room = face.room if face is not None else -1
            refs.append(FaceRef(seg, side, paint_face(face, seg, ts), room))
    return refs


def paint_static(plan: Plan, ts: float) -> tuple[list[FaceRef], Raster]:
    """Painted static faces and the floor/ceiling raster (about 0.8 texel per face texel)."""
    res = min(max(ts * 0.8, 0.02), 0.08) * (2.0 if plan.outdoor else 1.0)
    return paint_faces(plan.segments, ts), paint_raster(plan, res)


def _offsets(sizes: list[int], start: int = 0) -> np.ndarray:
    return start + np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)


def bake_static(
    plan: Plan, refs: list[FaceRef], raster: Raster, cond: Condition, ts: float, sky_seed: int
) -> BakedStatic:
    """Light every static texel under ``cond``, choose the exposure, convert to display."""
    baker = Baker(plan, cond, ts)
    if plan.outdoor:  # facades, trees and kiosk cast sun shadows
        baker.occluders = np.array(
            [(*s.a, s.b[0] - s.a[0], s.b[1] - s.a[1], s.z0, s.z1) for s in plan.segments],
            np.float64,
        )
    baker.collect_windows(refs)
    baker.compute_ambient()
    radiance = [baker.bake_face(ref) for ref in refs]
    floor, ceiling = baker.bake_raster(raster)
    walls = [
        r[::2, ::2]
        for r, ref in zip(radiance, refs, strict=True)
        if ref.seg.kind in ("wall", "facade") and ref.room >= 0
    ]
    baker.set_exposure([floor[raster.room >= 0][::3], *walls])
    parts = [texels(baker.to_display(r)) for r in radiance]
    sizes = [len(p) for p in parts]
    face_off = _offsets(sizes)
    floor_off = int(sum(sizes))
    parts.append(baker.to_display(floor).reshape(-1, 3))
    offset = floor_off + raster.nx * raster.ny
    ceiling_off = sky_off = -1
    if ceiling is not None:
        ceiling_off = offset
        parts.append(baker.to_display(ceiling).reshape(-1, 3))
    else:
        sky_off = offset
        parts.append(baker.to_display(sky_radiance(cond, *SKY_SHAPE, sky_seed)).reshape(-1, 3))
    return BakedStatic(
        baker,
        np.concatenate(parts),
        face_off,
        np.array([r.tex.shape[1] for r in refs], np.int64),
        np.array([r.tex.shape[0] for r in refs], np.int64),
        np.array([1.0 / r.tex.ts for r in refs], np.float32),
        floor_off,
        ceiling_off,
        sky_off,
    )


def assemble_scene(
    plan: Plan,
    baked: BakedStatic,
    raster: Raster,
    dynamic: list[Segment],
    ts: float,
    sky_tmax: float,
) -> Scene:
    """The renderable scene of one sequence: static world plus its movable objects."""
    refs = paint_faces(dynamic, ts)
    parts = [texels(baked.baker.to_display(baked.baker.bake_face(r))) for r in refs]
    atlas = np.concatenate([baked.atlas, *parts]) if parts else baked.atlas
    face_off = np.concatenate(
        [baked.face_off, _offsets([len(p) for p in parts], len(baked.atlas))[: len(parts)]]
    )
    face_nu = np.concatenate([baked.face_nu, [r.tex.shape[1] for r in refs]])
    face_nz = np.concatenate([baked.face_nz, [r.tex.shape[0] for r in refs]])
    face_scale = np.concatenate([baked.face_scale, [1.0 / r.tex.ts for r in refs]])
    segments = [*plan.segments, *dynamic]
    rows = np.array([(*s.a, *s.b, s.z0, s.z1) for s in segments], np.float64)
    faces = np.arange(2 * len(segments), dtype=np.int64).reshape(-1, 2)
    # walls and facades end every ray; everything else is composited in front of them
    full = np.array([s.kind in ("wall", "facade") for s in segments])
    return Scene(
        full=SegmentArrays.build(rows[full], faces[full]),
        partial=SegmentArrays.build(rows[~full], faces[~full]),
        atlas=pack_rgb(atlas),
        face_off=face_off.astype(np.int32),
        face_nu=face_nu.astype(np.int32),
        face_nz=face_nz.astype(np.int32),
        face_scale=face_scale.astype(np.float32),
        grid=(raster.x0, raster.y0, raster.res, raster.nx, raster.ny),
        floor_off=baked.floor_off,
        ceiling_off=baked.ceiling_off,
        ceiling_height=plan.ceiling_height,
        sky_off=baked.sky_off,
        sky_shape=SKY_SHAPE,
        sky_tmax=sky_tmax,
    )
