"""The builder every shape family fills (primitives per named part, each part with a material
kind) and its materialisation into coloured, partly textured MeshParts."""

from __future__ import annotations

import numpy as np

from . import primitives as P
from ..mesh.meshdata import MeshPart
from .textures import _colour, texture_checks, texture_fabric, texture_keys, texture_screen, texture_stripes, texture_wood


class _Builder:
    """Collects primitives per named part, each part with a material kind."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.parts: dict[str, tuple[str, list[P.Prim]]] = {}

    def add(self, name: str, kind: str, *prims: P.Prim) -> None:
        if name not in self.parts:
            self.parts[name] = (kind, [])
        self.parts[name][1].extend(prims)

    def transform_part(self, name: str, R=None, t=(0.0, 0.0, 0.0), pivot=(0.0, 0.0, 0.0)) -> None:
        kind, prims = self.parts[name]
        self.parts[name] = (kind, [P.transform(p, R, t, pivot) for p in prims])


def _materialise(b: _Builder) -> list[MeshPart]:
    """Turn the builder's parts into MeshParts with random per-instance appearance.

    Styles per kind: wood -> wood-grain texture or plain; fabric -> weave,
    stripes, checks or plain; paint/plastic/metal -> plain or a vertex-colour
    gradient; ``multi`` -> one random vertex colour per primitive (e.g. books);
    screen/keys -> generated images. If nothing came out textured or
    vertex-coloured, the largest part gets a gradient.
    """
    rng = b.rng
    out: list[MeshPart] = []
    fancy = False
    for name, (kind, prims) in b.parts.items():
        pr = P.merge(prims)
        v = pr.vertices
        part = MeshPart(vertices=v, faces=pr.faces, uv=pr.uv, name=name)
        base = _colour(rng, kind)
        part.color = base
        r = rng.random()
        if kind == "wood" and r < 0.75:
            part.texture = texture_wood(rng, base, int(rng.choice([64, 128, 256])))
            part.color = np.ones(3, np.float32)
        elif kind == "fabric" and r < 0.75:
            if r < 0.4:
                part.texture = texture_fabric(rng, base)
            elif r < 0.6:
                part.texture = texture_stripes(rng, base, _colour(rng, "fabric"))
            else:
                part.texture = texture_checks(rng, base, _colour(rng, "fabric"))
            part.color = np.ones(3, np.float32)
        elif kind == "screen":
            part.texture = texture_screen(rng)
            part.color = np.ones(3, np.float32)
        elif kind == "keys":
            part.texture = texture_keys(rng, _colour(rng, "white") * rng.uniform(0.2, 1.0), _colour(rng, "dark"))
            part.color = np.ones(3, np.float32)
        elif kind == "multi":
            cols = [np.broadcast_to(_colour(rng, "paint"), (len(p.vertices), 3)) for p in prims]
            part.vertex_colors = np.concatenate(cols).astype(np.float32)
        elif kind in ("paint", "metal", "plastic") and r < 0.4:
            part.vertex_colors = _gradient(rng, v, base, kind)
        fancy |= part.texture is not None or part.vertex_colors is not None
        out.append(part)
    if not fancy:
        big = max(out, key=lambda p: len(p.faces))
        big.vertex_colors = _gradient(rng, big.vertices, big.color, "paint")
    return out


def _gradient(rng: np.random.Generator, v: np.ndarray, base: np.ndarray, kind: str) -> np.ndarray:
    """(n, 3) float32 two-colour gradient along a random principal axis of the part."""
    other = _colour(rng, kind)
    ext = np.ptp(v, axis=0)
    ax = int(rng.choice(3, p=(ext + 1e-9) / (ext + 1e-9).sum()))
    t = (v[:, ax] - v[:, ax].min()) / max(ext[ax], 1e-12)
    if rng.random() < 0.5:
        t = 1 - t
    t = t * t * (3 - 2 * t)
    return (base[None] * (1 - t[:, None]) + other[None] * t[:, None]).astype(np.float32)

