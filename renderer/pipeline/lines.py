"""Lines and points (glTF LINES, LINE_STRIP, LINE_LOOP, POINTS) as screen-aligned quads.

For the frame's camera, each segment becomes a rectangle ``line_width`` output pixels wide
centred on it (butt ends: it spans exactly the segment, no caps or joins) and each point a
square ``point_size`` pixels on a side centred on it, two triangles each, which the rasterizer
then draws like any other: the same coverage rule, depth test, labels and ids. The corners are
offset from the segment's (the point's) vertices within the camera's image plane, by a view
distance that projects to the wanted number of pixels at that vertex's depth, so each corner
keeps its vertex's view depth and the quad's depth is the segment's, interpolated
perspective-correctly. Corners copy their vertex's colour and uvs; the quads take an unlit,
double-sided copy of their material (glTF: lines and points without normals are not lit) and
cast no shadow. Segments crossing the near plane are cut at it (perspective); a point behind it
is not drawn.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from renderer.pipeline.camera import ViewCamera
from renderer.pipeline.geometry import WorldGeometry

_QUAD = np.array([[0, 1, 2], [0, 2, 3]], np.int64)
"""The two triangles of a quad's four corners (in order around it)."""


def expand_lines_and_points(
    geometry: WorldGeometry,
    camera: ViewCamera,
    width: int,
    height: int,
    line_width: float,
    point_size: float,
) -> WorldGeometry:
    """``geometry`` with its segments and points appended as quads (a geometry without any is
    returned as it is).

    Args:
        geometry: the frame's world geometry (``segments``, ``points``).
        camera: the frame's camera.
        width, height: the output image in pixels (the sizes are output pixels whatever the
            supersampling).
        line_width, point_size: in output pixels.
    """
    if not geometry.segments.size and not geometry.points.size:
        return geometry
    view, proj = camera.view, camera.projection
    perspective = camera.kind == "perspective"
    # view units of one output pixel at unit depth (perspective) or anywhere (orthographic)
    pixel = np.array([2.0 / (width * proj[0, 0]), 2.0 / (height * proj[1, 1])])
    eye_space = geometry.positions @ view[:3, :3].T + view[:3, 3]  # (V, 3) view space
    # a little in front of the near plane, so the clip stage keeps the cut ends
    znear = camera.znear * 1.001 if perspective else -np.inf

    # segments, cut at the near plane
    a, b = geometry.segments[:, 0], geometry.segments[:, 1]
    pa, pb = eye_space[a], eye_space[b]
    da, db = -pa[:, 2], -pb[:, 2]
    seen = (da > znear) | (db > znear)
    a, b, pa, pb, da, db = a[seen], b[seen], pa[seen], pb[seen], da[seen], db[seen]
    segment_item = geometry.segment_item[seen]
    ta = np.where(da < znear, (znear - da) / np.where(db != da, db - da, 1.0), 0.0)
    tb = np.where(db < znear, (znear - db) / np.where(da != db, da - db, 1.0), 0.0)
    pa, pb = pa + ta[:, None] * (pb - pa), pb + tb[:, None] * (pa - pb)
    depth_a = -pa[:, 2] if perspective else np.ones(pa.shape[0])
    depth_b = -pb[:, 2] if perspective else np.ones(pb.shape[0])
    # the segment's direction in (square) output pixels, y up, and its normal
    screen = (pb[:, :2] / depth_b[:, None] - pa[:, :2] / depth_a[:, None]) / pixel
    length = np.linalg.norm(screen, axis=1)
    along = np.where(length[:, None] > 1e-12, screen / np.maximum(length, 1e-12)[:, None], [1, 0])
    across = np.stack([-along[:, 1], along[:, 0]], axis=1) * pixel * (line_width / 2.0)
    off_a, off_b = across * depth_a[:, None], across * depth_b[:, None]
    seg_corners = np.stack(
        [_shift(pa, off_a), _shift(pa, -off_a), _shift(pb, -off_b), _shift(pb, off_b)], axis=1
    )  # (S, 4, 3) view space
    # the weights of the segment's two vertices at each corner (for colours and uvs)
    wa = np.stack([1 - ta, 1 - ta, tb, tb], axis=1)
    seg_mix = (np.repeat(a, 4), np.repeat(b, 4), wa.reshape(-1))

    # points in front of the near plane
    in_front = -eye_space[geometry.points, 2] > znear
    p_index, point_item = geometry.points[in_front], geometry.point_item[in_front]
    pp = eye_space[p_index]
    depth_p = -pp[:, 2] if perspective else np.ones(pp.shape[0])
    half = pixel * (point_size / 2.0) * depth_p[:, None]  # (P, 2)
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64)
    point_corners = np.stack([_shift(pp, half * s) for s in signs], axis=1)  # (P, 4, 3)
    point_mix = (np.repeat(p_index, 4), np.repeat(p_index, 4), np.ones(4 * p_index.size))

    corners = np.concatenate([seg_corners, point_corners]).reshape(-1, 3)
    first, second, weight = (
        np.concatenate(parts) for parts in zip(seg_mix, point_mix, strict=True)
    )
    items = np.concatenate([segment_item, point_item])
    return _append_quads(geometry, camera, corners, first, second, weight, items)


def _shift(points: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """(N, 3) view-space points moved by (N, 2) offsets within the image plane (z kept)."""
    out = points.copy()
    out[:, :2] += offset
    return out


def _mix(values: np.ndarray, first: np.ndarray, second: np.ndarray, weight: np.ndarray):
    """Per corner: weight × values[first] + (1 − weight) × values[second]."""
    if bool((weight == 1).all()):  # nothing was cut at the near plane: a gather
        return values[first]
    w = weight.astype(values.dtype)[:, None]
    return values[first] * w + values[second] * (1 - w)


def _append_quads(
    geometry: WorldGeometry,
    camera: ViewCamera,
    corners: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    weight: np.ndarray,
    items: np.ndarray,
) -> WorldGeometry:
    """``geometry`` with Q quads appended: (4Q, 3) view-space corners, their attributes mixed
    from vertices ``first`` and ``second`` by ``weight``, (Q,) the items they belong to."""
    g = geometry
    v, q = g.positions.shape[0], items.shape[0]
    to_world = np.linalg.inv(camera.view)
    world = corners @ to_world[:3, :3].T + to_world[:3, 3]
    towards_eye = np.broadcast_to(-camera.forward.astype(np.float32), (4 * q, 3))
    faces = (v + 4 * np.arange(q, dtype=np.int64)[:, None, None] + _QUAD[None]).reshape(-1, 3)
    # an unlit, double-sided copy of each material the quads use
    used = np.unique(g.item_material[items])
    copies = [dataclasses.replace(g.materials[int(m)], unlit=True, double_sided=True) for m in used]
    slot = np.zeros(len(g.materials), np.int32)
    slot[used] = len(g.materials) + np.arange(used.size, dtype=np.int32)
    face_item = np.repeat(items.astype(np.int32), 2)
    screen_aligned = np.zeros(g.faces.shape[0] + 2 * q, bool)
    screen_aligned[g.faces.shape[0] :] = True
    return dataclasses.replace(
        g,
        positions=np.concatenate([g.positions, world]),
        object_positions=np.concatenate(
            [g.object_positions, _mix(g.object_positions, first, second, weight)]
        ),
        normals=np.concatenate([g.normals, towards_eye]),
        uvs=[np.concatenate([uv, _mix(uv, first, second, weight)]) for uv in g.uvs],
        colors=np.concatenate([g.colors, _mix(g.colors, first, second, weight)]),
        tangents=np.concatenate([g.tangents, np.zeros((4 * q, 4), np.float32)]),
        faces=np.concatenate([g.faces, faces]),
        face_item=np.concatenate([g.face_item, face_item]),
        face_material=np.concatenate([g.face_material, slot[g.item_material[face_item]]]),
        materials=[*g.materials, *copies],
        screen_aligned=screen_aligned,
    )
