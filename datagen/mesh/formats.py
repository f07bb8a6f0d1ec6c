"""PLY, OFF, STL, GLB and glTF through trimesh, after the header checks of :mod:`.headers`:
one :class:`~datagen.mesh.meshdata.MeshPart` per geometry instance (node transforms applied), with
its texture, base colour, vertex or face colours."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from common import limits
from .meshdata import DEFAULT_COLOR, MeshPart

from .errors import MeshError, _one_line
from .headers import _precheck
from .materials import _as_mesh_error, _pil_to_rgb


def _load_with_trimesh(path: Path, suffix: str, root: Path, max_faces: int | None, size: int,
                       degraded: list) -> list[MeshPart]:
    counts = _precheck(path, suffix, root, max_faces, size, degraded)
    import trimesh

    from PIL import Image

    pil_cap = Image.MAX_IMAGE_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # trimesh only opens textures (their header); they are decoded in _part_from_trimesh,
            # after the pixel cap of common.limits is checked, so PIL's own check is off here
            Image.MAX_IMAGE_PIXELS = None
            if suffix in (".glb", ".gltf"):
                scene = trimesh.load_scene(str(path), file_type=suffix[1:])
            else:
                scene = trimesh.load_mesh(str(path), file_type=suffix[1:], process=False)
    except MeshError:
        raise
    except RecursionError:
        raise MeshError(path, f"cannot read {suffix[1:].upper()} file: nesting too deep") from None
    except Exception as e:
        what = suffix[1:].upper()
        if suffix == ".ply" and "length" in str(e):
            raise MeshError(path, f"truncated or malformed binary PLY file ({_one_line(e)})") from None
        if isinstance(e, IndexError) or "outside the range" in str(e):
            # trimesh indexes per-vertex data with the faces before it checks them
            raise MeshError(path, f"face index out of range in {what} file ({_one_line(e)})") from None
        raise MeshError(path, f"cannot read {what} file: {_one_line(e)}") from None
    finally:
        Image.MAX_IMAGE_PIXELS = pil_cap

    parts: list[MeshPart] = []
    if isinstance(scene, trimesh.Scene):
        total = 0
        for node in scene.graph.nodes_geometry:
            transform, geom_name = scene.graph[node]
            geom = scene.geometry.get(geom_name)
            if not isinstance(geom, trimesh.Trimesh):
                continue
            total += len(geom.faces)  # an instance is expanded only once the total is known to fit
            if max_faces is not None and total > max_faces:
                raise MeshError(path, f"too many faces: more than {total} triangles after expanding instances, "
                                      f"more than max_faces={max_faces} (raise it with {limits.FACES.env})")
            parts.append(_part_from_trimesh(path, geom, str(node), np.asarray(transform, dtype=np.float64)))
    elif isinstance(scene, trimesh.Trimesh):
        # a PLY's texture is its TextureFile; without one trimesh makes up a grey 2 x 2 image
        own_texture = suffix != ".ply" or "texture" in counts
        parts.append(_part_from_trimesh(path, scene, path.stem, None, own_texture))
    else:
        raise MeshError(path, f"no triangle mesh in file (got {type(scene).__name__})")
    parts = [p for p in parts if len(p.faces)]
    if not parts:
        raise MeshError(path, "no faces")
    # trimesh reads a cut-off text PLY or OFF without complaint: compare with the header
    if counts and isinstance(scene, trimesh.Trimesh):
        nv, nf = len(scene.vertices), len(scene.faces)
        if nv < counts.get("vertex", 0) or nf < counts.get("face", 0):
            raise MeshError(path, f"truncated {suffix[1:].upper()} file: the header declares {counts.get('vertex')} "
                                  f"vertices and {counts.get('face')} faces, the file holds {nv} and {nf}")
    return parts


def _part_from_trimesh(path: Path, tm, name: str, transform, own_texture: bool = True) -> MeshPart:
    v = np.asarray(tm.vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(path, f"part {name!r}: vertices have shape {v.shape}, expected (n, 3)")
    if transform is not None and (transform.shape != (4, 4) or not np.isfinite(transform).all()):
        raise MeshError(path, f"part {name!r}: node transform is not a finite 4 x 4 matrix")
    f = np.asarray(tm.faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise MeshError(path, f"face index out of range (indices {f.min()}..{f.max()}, {len(v)} vertices)")
    if transform is not None and not np.allclose(transform, np.eye(4)):
        v = v @ transform[:3, :3].T + transform[:3, 3]
        if np.linalg.det(transform[:3, :3]) < 0:
            f = f[:, [0, 2, 1]]
    uv = None
    texture = None
    vcolors = None
    color = np.array(DEFAULT_COLOR, dtype=np.float32)
    visual = tm.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        mat = getattr(visual, "material", None)
        name = getattr(mat, "name", None) or name
        img = getattr(mat, "baseColorTexture", None)
        if img is None:
            img = getattr(mat, "image", None)
        factor = getattr(mat, "baseColorFactor", None)
        if factor is None:
            factor = getattr(mat, "diffuse", None)
        if factor is not None and own_texture:  # (a PLY has no colour of its own beside its texture)
            factor = np.asarray(factor, dtype=np.float64).reshape(-1)[:3]
            factor = factor / 255.0 if factor.max() > 1.0 else factor
            color = factor.astype(np.float32)
        if visual.uv is not None and img is not None and own_texture and len(visual.uv) == len(v):
            with _as_mesh_error(path, f"texture of material {name!r}"):
                limits.check_pixels(getattr(img, "width", 0), getattr(img, "height", 0), path, "texture")
                texture = _pil_to_rgb(img)
            # glTF multiplies the texture by baseColorFactor.
            if getattr(mat, "baseColorFactor", None) is not None and not np.allclose(color, 1.0):
                texture = np.clip(texture * color[None, None, :] + 0.5, 0, 255).astype(np.uint8)
            uv = np.asarray(visual.uv, dtype=np.float64)[:, :2]
    elif kind == "vertex":
        vc = np.asarray(visual.vertex_colors)
        if vc.shape[0] == len(v):
            vcolors = (vc[:, :3].astype(np.float32) / 255.0).astype(np.float32)
    elif kind == "face":
        fc = np.asarray(visual.face_colors)[:, :3].astype(np.float32) / 255.0
        # One vertex per corner so each face keeps its own colour.
        v = v[f].reshape(-1, 3)
        vcolors = np.repeat(fc, 3, axis=0).astype(np.float32)
        f = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
    return MeshPart(vertices=v, faces=f, uv=uv, vertex_colors=vcolors, color=color, texture=texture, name=str(name))
