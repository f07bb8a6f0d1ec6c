"""HDF5's chunk filters computed here: byte shuffle, deflate, Fletcher-32.

:func:`encode_chunk` turns the values of one chunk into the bytes HDF5's filter pipeline
(shuffle, deflate, fletcher32, in h5py's order) would store, except that the deflate
stream comes from libdeflate (the ``deflate`` package) rather than zlib: another encoder
of the same zlib format, which every inflater reads back to the same values. libdeflate
and the kernels here let other threads run while they work, so the writer spreads the
chunks of a shard over a thread pool. :func:`fletcher32` is HDF5's ``H5_checksum_fletcher32``
(the value the fletcher32 filter appends, little-endian).

``AVAILABLE`` is False without numba or ``deflate``; then the writer leaves the filters
to HDF5 (:func:`datagen.shards.writer.write_shard`).
"""

from __future__ import annotations

import numpy as np

try:  # optional compiled kernels (a dependency of the package; guarded as elsewhere)
    import numba as _numba
except Exception:  # pragma: no cover - exercised where numba is absent
    _numba = None

try:  # libdeflate
    import deflate as _deflate
except Exception:  # pragma: no cover - exercised where the package is absent
    _deflate = None

__all__ = ["AVAILABLE", "encode_chunk", "chunk_offsets", "fletcher32", "shuffle_bytes"]

AVAILABLE = _numba is not None and _deflate is not None

if _numba is not None:
    # module-level kernels, so that numba's on-disk cache serves every process

    @_numba.njit(cache=True, nogil=True)
    def _fletcher32_nb(b, n):  # pragma: no cover - compiled
        """HDF5's H5_checksum_fletcher32 of the first ``n`` bytes of uint8 ``b`` (big-endian
        16-bit words, end-around-carry reductions every 360 words, a last odd byte as the
        high byte of a word). No intermediate exceeds 2**32, so int64 gives the C result."""
        sum1 = 0
        sum2 = 0
        words = n // 2
        i = 0
        while words > 0:
            t = 360 if words > 360 else words
            words -= t
            for _ in range(t):
                sum1 += (np.int64(b[i]) << 8) | np.int64(b[i + 1])
                i += 2
                sum2 += sum1
            sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
            sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
        if n % 2:
            sum1 += np.int64(b[i]) << 8
            sum2 += sum1
            sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
            sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
        return (sum2 << 16) | sum1

    @_numba.njit(cache=True, nogil=True)
    def _shuffle_nb(src, size, dst, inverse):  # pragma: no cover - compiled
        """HDF5's byte shuffle of uint8 ``src`` into ``dst``: byte 0 of every element, then
        byte 1, ...; with ``inverse`` its undoing (``src`` holds the shuffled bytes). Bytes past
        the last whole element are copied as they are."""
        n = src.shape[0] // size
        for k in range(size):
            for i in range(n):
                if inverse:
                    dst[i * size + k] = src[k * n + i]
                else:
                    dst[k * n + i] = src[i * size + k]
        for j in range(n * size, src.shape[0]):
            dst[j] = src[j]
else:  # pragma: no cover
    _fletcher32_nb = _shuffle_nb = None


def fletcher32(data) -> int:
    """HDF5's Fletcher-32 checksum of a bytes-like object."""
    b = np.frombuffer(data, np.uint8)
    return int(_fletcher32_nb(b, len(b)))


def shuffle_bytes(raw: np.ndarray, size: int) -> np.ndarray:
    """HDF5's shuffle filter of the uint8 bytes ``raw`` of elements of ``size`` bytes (HDF5
    leaves a chunk of one element, or of one-byte elements, as it is)."""
    if size <= 1 or len(raw) < 2 * size:
        return raw
    out = np.empty_like(raw)
    _shuffle_nb(raw, size, out, False)
    return out


def unshuffle_into(src: np.ndarray, size: int, dst: np.ndarray) -> None:
    """Undo :func:`shuffle_bytes`: the uint8 bytes ``src`` of a shuffled chunk of elements of
    ``size`` bytes into the uint8 array ``dst`` of the same length (the reader's general path)."""
    _shuffle_nb(src, size, dst, True)


def encode_chunk(values: np.ndarray, shuffle: bool, level: int, fletcher: bool) -> bytes:
    """The stored bytes of one chunk (C-contiguous ``values``, the chunk's full extent) for the
    pipeline shuffle (optional), deflate at ``level``, fletcher32 (optional)."""
    raw = values.reshape(-1).view(np.uint8)
    if shuffle:
        raw = shuffle_bytes(raw, values.dtype.itemsize)
    out = _deflate.zlib_compress(raw, level)
    if fletcher:
        out += fletcher32(out).to_bytes(4, "little")
    return out


def chunk_offsets(shape: tuple, chunks: tuple) -> list[tuple] | None:
    """The offsets of every chunk of a dataset whose chunks are 1 along leading axes and
    whole along the rest (the shards' layout), in C order; None for another layout."""
    lead = next((k for k, c in enumerate(chunks) if c != 1), len(chunks))
    if tuple(chunks[lead:]) != tuple(shape[lead:]) or 0 in shape:
        return None
    tail = (0,) * (len(shape) - lead)
    return [tuple(int(i) for i in idx) + tail for idx in np.ndindex(*shape[:lead])]
