"""Fast paths of the shard reader (:mod:`recon.data`), each equal bit for bit to its reference.

Whole-chunk reads. A training read takes whole chunks of a dataset: one (row, view)
of an image stack is one chunk, one row of the 8 fixed views is 8 (docs/DESIGN.md
"Shards": one row, image stacks one (row, view), per chunk). :func:`read` fetches the
stored bytes of those chunks (h5py's ``read_direct_chunk``) and undoes the writer's
filters itself, in the order HDF5 does on reading: the Fletcher-32 checksum (HDF5's
algorithm, compared with the stored value), inflate (libdeflate through the ``deflate``
package when it is installed, about twice as fast as zlib; else zlib, whose stream
check it keeps), byte unshuffle. The result equals h5py's read (the reference). A
dataset whose filters, filter order, type or chunks are of another kind has no
:func:`plan`, and any chunk this path cannot decode (missing, a filter skipped when it
was written, a checksum or inflate failure) makes :func:`read` return None: the caller
then reads through h5py, which reports the problem in its own words. So errors and
every value stay h5py's; only the time changes (``bench/train_throughput.py``).

Item encodings. :func:`coord_tensors` and :func:`encode_views_into` write the tensors
of a coord or completion item in one pass. RGB and float16 go through tables made
with :mod:`recon.data.encoding` and torch's float16 conversion, depth through the formula of
:func:`recon.data.encoding.encode_depth` in float32 (torch's arithmetic: true division in
float32, checked over every float32 depth from 1 to 4). tests/recon/test_fastread.py
checks each against its reference.

Without numba none of this is used (``AVAILABLE`` is False) and the reader keeps
h5py and the torch encodings.
"""

from __future__ import annotations

import itertools
import sys
import zlib
from dataclasses import dataclass

import numpy as np

from datagen.shards.chunks import fletcher32, unshuffle_into  # the writer's: one copy of HDF5's filters

try:  # optional compiled kernels (a dependency of the package; guarded as datagen does)
    import numba as _numba
except Exception:  # pragma: no cover - exercised where numba is absent
    _numba = None

try:  # libdeflate: the same zlib streams, decoded about twice as fast
    import deflate as _deflate
except Exception:  # pragma: no cover - exercised where the package is absent
    _deflate = None

__all__ = ["AVAILABLE", "ChunkPlan", "plan", "read", "coord_tensors", "encode_views_into"]

AVAILABLE = _numba is not None

_FILTER_DEFLATE, _FILTER_SHUFFLE, _FILTER_FLETCHER32 = 1, 2, 3
_ORDER = (_FILTER_SHUFFLE, _FILTER_DEFLATE, _FILTER_FLETCHER32)  # h5py's pipeline order
_LITTLE = sys.byteorder == "little"

if _numba is not None:
    # module-level kernels, so that numba's on-disk cache serves every process

    @_numba.njit(cache=True, nogil=True)
    def _unshuffle2(src, dst):  # pragma: no cover - compiled
        """:func:`unshuffle_into` of 2-byte elements into (n,) uint16 ``dst`` (a little-endian host)."""
        n = dst.shape[0]
        for i in range(n):
            dst[i] = np.uint16(src[i]) | (np.uint16(src[n + i]) << np.uint16(8))

    @_numba.njit(cache=True, nogil=True)
    def _unshuffle4(src, dst):  # pragma: no cover - compiled
        """:func:`unshuffle_into` of 4-byte elements into (n,) uint32 ``dst`` (a little-endian host)."""
        n = dst.shape[0]
        for i in range(n):
            dst[i] = (np.uint32(src[i]) | (np.uint32(src[n + i]) << np.uint32(8))
                      | (np.uint32(src[2 * n + i]) << np.uint32(16)) | (np.uint32(src[3 * n + i]) << np.uint32(24)))

    @_numba.njit(cache=True, nogil=True)
    def _coord_kernel(rgb, coord_bits, mask, rgb_lut, f16_lut, out_rgb, out_coord, out_mask):  # pragma: no cover
        H, W = mask.shape
        for y in range(H):
            for x in range(W):
                m = mask[y, x]
                out_mask[y, x] = m
                for c in range(3):
                    out_rgb[c, y, x] = rgb_lut[rgb[y, x, c]]
                    out_coord[c, y, x] = f16_lut[coord_bits[y, x, c]] if m else np.float32(0.0)

    @_numba.njit(cache=True, nogil=True)
    def _depth_kernel(z, offset, scale, background, out, ch):  # pragma: no cover - compiled
        V, H, W = z.shape
        for v in range(V):
            for y in range(H):
                for x in range(W):
                    d = z[v, y, x]
                    out[v, ch, y, x] = (d - offset) / scale if d > 0 else background

    @_numba.njit(cache=True, nogil=True)
    def _texture_kernel(tex, rgb_lut, out):  # pragma: no cover - compiled
        V, H, W, C = tex.shape
        for v in range(V):
            for c in range(C):
                for y in range(H):
                    for x in range(W):
                        out[v, c, y, x] = rgb_lut[tex[v, y, x, c]]


@dataclass(frozen=True)
class ChunkPlan:
    """How the chunks of one dataset are decoded here.

    ``lead``: the leading axes whose chunk extent is 1 (the chunk spans every other axis
    whole); ``shape``, ``dtype``: the dataset's; ``nbytes``: bytes of one decoded chunk; ``shuffle``, ``deflate``, ``fletcher``:
    the filters, applied on writing in h5py's order (shuffle, deflate, fletcher32).
    """

    lead: int
    shape: tuple
    dtype: np.dtype
    nbytes: int
    shuffle: bool
    deflate: bool
    fletcher: bool


def plan(ds) -> ChunkPlan | None:
    """The :class:`ChunkPlan` of h5py dataset ``ds``, or None when its chunks are not of the
    kind decoded here (then read it through h5py)."""
    if not AVAILABLE:
        return None
    try:
        return _plan(ds)
    except Exception:  # metadata h5py cannot give: the h5py read reports it
        return None


def _plan(ds) -> ChunkPlan | None:
    chunks, shape, dt = ds.chunks, ds.shape, ds.dtype
    if chunks is None or dt.kind not in "biuf" or dt.fields is not None or dt.subdtype is not None:
        return None
    if 0 in shape or ds.id.get_type().get_size() != dt.itemsize:
        return None
    # the most leading axes of extent 1 after which the chunk spans every axis whole
    lead = max((k for k in range(1, len(shape)) if all(c == 1 for c in chunks[:k])
                and tuple(chunks[k:]) == tuple(shape[k:])), default=0)
    if lead == 0:
        return None
    dcpl = ds.id.get_create_plist()
    codes = []
    for i in range(dcpl.get_nfilters()):
        code, _flags, values, _name = dcpl.get_filter(i)
        if code == _FILTER_SHUFFLE and tuple(values)[:1] not in ((dt.itemsize,), ()):
            return None
        codes.append(code)
    if codes != [c for c in _ORDER if c in codes]:  # another filter, or another order
        return None
    return ChunkPlan(lead=lead, shape=tuple(int(n) for n in shape), dtype=dt, nbytes=int(dt.itemsize * np.prod(chunks)),
                     shuffle=_FILTER_SHUFFLE in codes, deflate=_FILTER_DEFLATE in codes,
                     fletcher=_FILTER_FLETCHER32 in codes)


def _inflate(payload, nbytes: int):
    if _deflate is not None:
        return _deflate.zlib_decompress(payload, nbytes)
    return zlib.decompress(payload, bufsize=nbytes)


def _decode(raw, p: ChunkPlan, dst: np.ndarray) -> bool:
    """Decode one stored chunk (``read_direct_chunk``'s (filter mask, bytes)) into uint8 ``dst``."""
    mask, b = raw
    if mask:  # a filter was skipped for this chunk when it was written
        return False
    n = len(b)
    if p.fletcher:
        n -= 4
        if n < 0 or fletcher32(memoryview(b)[:n]) != int.from_bytes(b[n:], "little"):
            return False
    payload = memoryview(b)[:n]
    if p.deflate:
        try:
            payload = _inflate(payload, p.nbytes)
        except Exception:  # a corrupt stream: h5py names it
            return False
    if len(payload) != p.nbytes:
        return False
    src = np.frombuffer(payload, np.uint8)
    size = p.dtype.itemsize
    if not p.shuffle or size == 1:
        dst[:] = src
    elif size == 2 and _LITTLE:
        _unshuffle2(src, dst.view(np.uint16))
    elif size == 4 and _LITTLE:
        _unshuffle4(src, dst.view(np.uint32))
    else:
        unshuffle_into(src, size, dst)
    return True


def read(ds, p: ChunkPlan, index: tuple) -> np.ndarray | None:
    """``ds[index]`` for leading integer indices ``index`` (at most ``p.lead`` of them), decoded
    here: a new array of ``ds.dtype`` and shape ``ds.shape[len(index):]``, or None when a chunk
    cannot be decoded here (read it through h5py then)."""
    j = len(index)
    shape = p.shape
    if j > p.lead or any(not 0 <= int(i) < shape[k] for k, i in enumerate(index)):
        return None
    out = np.empty(shape[j:], p.dtype)
    flat = out.reshape(-1).view(np.uint8)
    head = tuple(int(i) for i in index)
    tail = (0,) * (len(shape) - p.lead)
    for k, rest in enumerate(itertools.product(*(range(shape[d]) for d in range(j, p.lead)))):
        try:
            raw = ds.id.read_direct_chunk(head + rest + tail)
        except Exception:  # e.g. a chunk never written
            return None
        if not _decode(raw, p, flat[k * p.nbytes:(k + 1) * p.nbytes]):
            return None
    return out


_TABLES: dict = {}


def _tables():
    """(256,) float32 RGB encodings (recon.data.encoding.encode_rgb of every uint8) and (65536,)
    float32 values of every float16 bit pattern."""
    if not _TABLES:
        import torch

        from recon.data import encoding

        _TABLES["rgb"] = encoding.encode_rgb(torch.arange(256, dtype=torch.uint8)).numpy().astype(np.float32)
        # torch's conversion (it makes signalling NaNs quiet; numpy's cast keeps them)
        f16 = torch.from_numpy(np.arange(1 << 16, dtype=np.uint16).view(np.float16))
        _TABLES["f16"] = f16.float().numpy()
    return _TABLES["rgb"], _TABLES["f16"]


def coord_tensors(rgb: np.ndarray, coord: np.ndarray, coord_mask: np.ndarray):
    """(3, H, W) float32 encoded rgb, (3, H, W) float32 coord (0 outside the mask), (H, W) bool
    mask from one view's (H, W, 3) uint8, (H, W, 3) float16 and (H, W) bool arrays, as torch
    tensors; None when the inputs are of other dtypes or numba is absent."""
    if not AVAILABLE:
        return None
    rgb, coord, mask = np.asarray(rgb), np.asarray(coord), np.asarray(coord_mask)
    if rgb.dtype != np.uint8 or coord.dtype != np.float16 or mask.dtype != np.bool_ or rgb.ndim != 3 \
            or mask.ndim != 2 or rgb.shape != mask.shape + (3,) or coord.shape != rgb.shape:
        return None
    import torch

    rgb_lut, f16_lut = _tables()
    H, W = mask.shape
    out_rgb = torch.empty((3, H, W), dtype=torch.float32)
    out_coord = torch.empty((3, H, W), dtype=torch.float32)
    out_mask = torch.empty((H, W), dtype=torch.bool)
    _coord_kernel(rgb, coord.view(np.uint16), mask, rgb_lut, f16_lut, out_rgb.numpy(), out_coord.numpy(),
                  out_mask.numpy())
    return out_rgb, out_coord, out_mask


def encode_views_into(depth: np.ndarray, texture: np.ndarray | None, out: np.ndarray, offset: float,
                      scale: float, background: float) -> bool:
    """Fill (V, 1 or 4, H, W) float32 ``out`` with the encoded (V, H, W) float32 depth (last
    channel) and (V, H, W, 3) uint8 texture (channels 0 to 2); False (``out`` untouched) when
    the inputs are of other dtypes or numba is absent."""
    if not AVAILABLE:
        return False
    depth = np.asarray(depth)
    if depth.dtype != np.float32 or depth.ndim != 3 or out.dtype != np.float32:
        return False
    if texture is not None:
        texture = np.asarray(texture)
        if texture.dtype != np.uint8 or texture.shape != depth.shape + (3,):
            return False
    _depth_kernel(depth, np.float32(offset), np.float32(scale), np.float32(background), out, out.shape[1] - 1)
    if texture is not None:
        _texture_kernel(texture, _tables()[0], out)
    return True
