"""Mitsuba meshes of :class:`~datagen.mesh.meshdata.MeshPart` (two-sided diffuse, texture, vertex
colours or a plain colour) and the sRGB conversions of their colours and of the renders."""

from __future__ import annotations

import numpy as np

from ..mesh.meshdata import MeshPart

def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB display values in [0, 1] to linear (float64, same shape)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb_u8(x: np.ndarray) -> np.ndarray:
    """Linear RGB (any shape) to sRGB uint8 (values clipped to [0, 1], rounded)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def _part_arrays(part: MeshPart, where: str):
    v = np.asarray(part.vertices, dtype=np.float64)
    f = np.asarray(part.faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{where}: vertices must be (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{where}: faces must be (m, 3), got {f.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{where}: vertices contain NaN or inf")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"{where}: face indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
    return v, f


def _part_reflectance(part: MeshPart, where: str) -> tuple[dict, str]:
    """Mitsuba reflectance dict of a part and its kind: 'texture', 'vertex_color' or 'color'."""
    import mitsuba as mi

    if part.texture is not None:
        if part.uv is None:
            raise ValueError(f"{where}: has a texture but no uv coordinates")
        img = np.asarray(part.texture)
        if img.dtype != np.uint8:
            raise ValueError(f"{where}: texture must be uint8, got {img.dtype}")
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] not in (3, 4) or min(img.shape[:2]) < 1:
            raise ValueError(f"{where}: texture must be (h, w, 3) uint8, got {img.shape}")
        img = np.array(img[..., :3], dtype=np.uint8, order="C", copy=True)  # writable, C order
        # uint8 bitmaps are sRGB-encoded; raw=False linearises them for the sRGB output
        return {"type": "bitmap", "bitmap": mi.Bitmap(img), "raw": False, "filter_type": "bilinear"}, "texture"
    if part.vertex_colors is not None:
        return {"type": "mesh_attribute", "name": "vertex_color"}, "vertex_color"
    col = np.asarray(part.color, dtype=np.float64).reshape(-1)
    if col.shape != (3,):
        raise ValueError(f"{where}: color must be (3,), got {col.shape}")
    return {"type": "rgb", "value": srgb_to_linear(col).tolist()}, "color"


def make_mitsuba_mesh(part: MeshPart, name: str):
    """One ``mi.Mesh`` (two-sided diffuse) from a :class:`MeshPart`; the only place that knows the mesh API.

    Positions are the object frame, at the identity transform. Texture
    coordinates are flipped (``v -> 1 - v``) because Mitsuba samples image row
    0 at v = 0. Vertex colours are added as the ``vertex_color`` attribute
    (linearised from display values) and read by a ``mesh_attribute`` texture.

    Raises:
        ValueError: malformed arrays, naming ``name`` and the problem.
        RuntimeError: a Mitsuba version whose mesh API this adapter does not know.
    """
    import mitsuba as mi

    if tuple(int(x) for x in mi.__version__.split(".")[:2]) >= (3, 10):
        raise RuntimeError(
            f"Mitsuba {mi.__version__}: the mesh constructor changed in 3.10; this adapter supports 3.9 "
            "(the project pins mitsuba<3.10)"
        )
    where = f"mesh part {name!r} ({part.name})"
    v, f = _part_arrays(part, where)
    refl, kind = _part_reflectance(part, where)
    bsdf = mi.load_dict({"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": refl}})
    props = mi.Properties()
    props["bsdf"] = bsdf
    has_uv = kind == "texture"
    mesh = mi.Mesh(part.name or name, len(v), len(f), props, False, has_uv)
    params = mi.traverse(mesh)
    params["vertex_positions"] = v.astype(np.float32).ravel()
    params["faces"] = f.astype(np.uint32).ravel()
    if has_uv:
        uv = np.asarray(part.uv, dtype=np.float64)
        if uv.shape != (len(v), 2):
            raise ValueError(f"{where}: uv must be ({len(v)}, 2), got {uv.shape}")
        uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
        params["vertex_texcoords"] = uv.astype(np.float32).ravel()
    params.update()
    if kind == "vertex_color":
        vc = np.asarray(part.vertex_colors, dtype=np.float64)
        if vc.shape != (len(v), 3):
            raise ValueError(f"{where}: vertex_colors must be ({len(v)}, 3), got {vc.shape}")
        mesh.add_attribute("vertex_color", 3, srgb_to_linear(vc).astype(np.float32).ravel())
    return mesh
