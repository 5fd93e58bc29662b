"""Fewer triangles for rendering: vertex-clustering simplification of a model's untextured meshes.

Software rendering (llvmpipe, the headless GL here) spends much of a frame on mesh triangles, and
robot models ship visual meshes far finer than a 64-128 px camera can show: the Franka arm of
FrankaKitchen is ~130k triangles, Meta-World's Sawyer scene ~68k. LIBERO's scene is dominated by
its textured room and table, which are never simplified (speeds: ``bench/env_throughput.py``,
``bench/other_envs_throughput.py`` and CONTRIBUTING.md's pitfalls). :func:`simplify_meshes`
returns a copy of a model whose large meshes have at most ``max_faces`` triangles each; the renderer
builds its GL context (the uploaded meshes) from that copy while the scene keeps coming from the
live model and data, so physics and everything else are untouched.

Written here because MuJoCo has no mesh simplification, and a model's arrays have fixed sizes: a
simplified mesh must reuse the mesh's own vertices and only drop faces. Vertex clustering does
exactly that: vertices in one cell of a grid over the mesh's bounding box collapse onto the cell's
first vertex, faces with repeated corners (and duplicates) are dropped. Meshes with texture
coordinates are left as they are: their per-corner coordinates do not survive moved corners.
"""

from __future__ import annotations

import copy
import logging

import mujoco
import numpy as np

logger = logging.getLogger(__name__)

_GRIDS = (128, 96, 64, 48, 32, 24, 16, 12, 8, 6, 4, 3, 2)  # cells per side of a mesh's bounding box, fine to coarse


def _clustered_faces(verts: np.ndarray, faces: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces re-pointed at one vertex per grid cell, and the indices of the faces that remain triangles."""
    lo = verts.min(0)
    cell = max(float((verts.max(0) - lo).max()), 1e-12) / grid
    ijk = np.floor((verts - lo) / cell).astype(np.int64)
    key = (ijk[:, 0] * (grid + 1) + ijk[:, 1]) * (grid + 1) + ijk[:, 2]
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    remapped = first[inverse.reshape(-1)][faces]
    a, b, c = remapped.T
    alive = np.flatnonzero((a != b) & (b != c) & (a != c))
    _, unique = np.unique(np.sort(remapped[alive], axis=1), axis=0, return_index=True)
    return remapped, np.sort(alive[unique])


def simplify_meshes(model: mujoco.MjModel, max_faces: int) -> mujoco.MjModel:
    """A copy of ``model`` whose untextured meshes have at most ``max_faces`` triangles each.

    Each mesh above the limit is clustered on the finest grid (128 cells per side, then coarser,
    down to 2) that brings it under ``max_faces``; a mesh that even 2 cells per side leave above the
    limit (a rare, tangled one) keeps that coarsest version, and a warning names it. The copy is
    for rendering only: build the GL context from it, and the scene from the live model.

    Args:
        model: the model; it is not modified.
        max_faces: the most triangles a mesh keeps (>= 64).

    Examples:
        >>> import mujoco, numpy as np
        >>> points = np.random.default_rng(0).normal(size=(2000, 3))
        >>> points /= np.linalg.norm(points, axis=1, keepdims=True)  # a fine ball: its hull has ~4k faces
        >>> model = mujoco.MjModel.from_xml_string(
        ...     f"<mujoco><asset><mesh name='ball' vertex='{' '.join(map(str, points.ravel()))}'/></asset>"
        ...     "<worldbody><geom type='mesh' mesh='ball'/></worldbody></mujoco>")
        >>> int(model.mesh_facenum[0]) > 1000
        True
        >>> int(simplify_meshes(model, 500).mesh_facenum[0]) <= 500
        True
    """
    if not isinstance(max_faces, (int, np.integer)) or isinstance(max_faces, bool) or max_faces < 64:
        raise ValueError(f"max_faces={max_faces!r} is not valid: pass an int >= 64 (or None to keep every mesh)")
    out = copy.copy(model)
    for i in range(out.nmesh):
        n = int(out.mesh_facenum[i])
        if n <= max_faces or out.mesh_texcoordnum[i] > 0:
            continue
        va, vn, fa = int(out.mesh_vertadr[i]), int(out.mesh_vertnum[i]), int(out.mesh_faceadr[i])
        faces = out.mesh_face[fa : fa + n].astype(np.int64)
        for grid in _GRIDS:
            remapped, keep = _clustered_faces(out.mesh_vert[va : va + vn], faces, grid)
            if len(keep) <= max_faces:
                break
        k = len(keep)
        if k > max_faces:
            logger.warning("mesh %r keeps %d faces (> max_faces=%d) at the coarsest grid", out.mesh(i).name, k, max_faces)
        # kept faces move to the front of the mesh's block: its per-face normal indices move with them
        # (texture-coordinate indices are unused: textured meshes are skipped above)
        normals = out.mesh_facenormal[fa : fa + n][keep]
        out.mesh_face[fa : fa + k] = remapped[keep]
        out.mesh_facenormal[fa : fa + k] = normals
        out.mesh_facenum[i] = k
    return out
