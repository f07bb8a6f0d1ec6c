"""The tensors of the training items from their stored arrays, each fast path equal bit for bit
to its reference: a coord item (:func:`coord_item`), the 8 views of a completion item
(:func:`encode_views`), and a batch of items as stored (``encoded=False``) encoded where it is
used (:func:`encode_batch`; training does so on its device)."""

from __future__ import annotations

import numpy as np
import torch

from recon.data import encoding, fastread


def coord_item(rgb: np.ndarray, coord: np.ndarray, coord_mask: np.ndarray) -> dict:
    """The tensors of a coord item from one view's stored arrays: (H, W, 3) uint8 ``rgb``,
    (H, W, 3) float16 ``coord``, (H, W) bool ``coord_mask`` (module docstring): ``rgb``
    (3, H, W) float32 encoded, ``coord`` (3, H, W) float32 (0 outside the mask), ``mask``
    (H, W) bool. One compiled pass (:func:`recon.data.fastread.coord_tensors`) for those dtypes,
    else :func:`coord_item_reference`; both give the same bits."""
    fast = fastread.coord_tensors(rgb, coord, coord_mask)
    if fast is None:
        return coord_item_reference(rgb, coord, coord_mask)
    return dict(zip(("rgb", "coord", "mask"), fast))


def coord_item_reference(rgb: np.ndarray, coord: np.ndarray, coord_mask: np.ndarray) -> dict:
    """:func:`coord_item` through :func:`encode_batch` (any dtypes torch can convert)."""
    batch = {"rgb": torch.as_tensor(np.asarray(rgb))[None], "coord": torch.as_tensor(np.asarray(coord))[None],
             "mask": torch.as_tensor(np.asarray(coord_mask, dtype=bool))[None]}
    return {k: v[0] for k, v in encode_batch("coord", batch).items()}


def encode_views(depth: np.ndarray, texture: np.ndarray | None) -> torch.Tensor:
    """(V, H, W) float32 camera z and optional (V, H, W, 3) uint8 texture -> (V, 1 or 4, H, W)
    float32 encoded (channels r, g, b, depth): one compiled pass
    (:func:`recon.data.fastread.encode_views_into`) for those dtypes, else
    :func:`encode_views_reference`; both give the same bits."""
    depth = np.asarray(depth)
    if depth.ndim == 3:
        out = torch.empty((depth.shape[0], 1 if texture is None else 4) + depth.shape[1:], dtype=torch.float32)
        if fastread.encode_views_into(depth, texture, out.numpy(), encoding.DEPTH_OFFSET, encoding.DEPTH_SCALE,
                                      encoding.BACKGROUND):
            return out
    return encode_views_reference(depth, texture)


def encode_views_reference(depth: np.ndarray, texture: np.ndarray | None) -> torch.Tensor:
    """:func:`encode_views` through :func:`encode_batch`'s encoding of views."""
    d = torch.as_tensor(np.asarray(depth, dtype=np.float32))[None]
    return _encode_views(d, None if texture is None else torch.as_tensor(np.asarray(texture))[None])[0]


def _encode_views(depth: torch.Tensor, texture: torch.Tensor | None) -> torch.Tensor:
    """(B, V, H, W) camera z and optional (B, V, H, W, 3) texture -> (B, V, 1 or 4, H, W) float32."""
    d = encoding.encode_depth(depth.float())[:, :, None]
    if texture is None:
        return d.contiguous()
    t = encoding.encode_rgb(texture.permute(0, 1, 4, 2, 3))
    return torch.cat([t, d], dim=2).contiguous()


#: what :func:`encode_batch` replaces, per kind
_STORED_KEYS = {"coord": ("rgb",), "mdcn": ("part_depth", "view_depth"),
                "mtdcn": ("part_depth", "view_depth", "part_texture", "view_texture")}


def encode_batch(kind: str, batch: dict) -> dict:
    """A batch of ``encoded=False`` items (:class:`CoordDataset`, :class:`Stage2Dataset`) as the
    batch of the encoded items would be, bit for bit, on the batch's device: coord ``rgb``
    (B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [-1, 1], ``coord`` (B, H, W, 3) -> (B, 3, H, W)
    float32 (0 where ``mask`` is False); mdcn / mtdcn ``part_*`` / ``view_*`` -> ``input`` /
    ``target`` (B, 8, 1 or 4, H, W) float32. Other keys pass through."""
    if kind not in _STORED_KEYS:
        raise ValueError(f"encode_batch: kind must be one of {tuple(_STORED_KEYS)}, got {kind!r}")
    out = {k: v for k, v in batch.items() if k not in _STORED_KEYS[kind]}
    if kind == "coord":
        m = batch["mask"]
        out["rgb"] = encoding.encode_rgb(batch["rgb"].permute(0, 3, 1, 2)).contiguous()
        c = batch["coord"].permute(0, 3, 1, 2).float()
        out["coord"] = torch.where(m[:, None], c, torch.zeros((), dtype=c.dtype, device=c.device)).contiguous()
        out["mask"] = m
        return out
    tex = kind == "mtdcn"
    out["input"] = _encode_views(batch["part_depth"], batch["part_texture"] if tex else None)
    out["target"] = _encode_views(batch["view_depth"], batch["view_texture"] if tex else None)
    return out
