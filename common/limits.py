"""Resource caps: the one place that says how big an input may be.

Every decode path of the package (mesh files of every format, their textures,
images given to ``recon predict``) checks its input against these caps *before*
it spends the memory, and refuses a bigger one with :class:`InputError` naming
the file (docs/DESIGN.md, "Resource caps").

==========================  ================================  ==========================
cap                         default                           raise it with
==========================  ================================  ==========================
image / texture pixels      64 Mpx (width x height)           ``DENSEPC_MAX_IMAGE_PIXELS``
mesh file size              1 GiB                             ``DENSEPC_MAX_MESH_BYTES``
triangles of one model      3,000,000 (after instancing)      ``DENSEPC_MAX_FACES``
==========================  ================================  ==========================

The environment variables are read on every call (so a value set by a command's
option reaches Dask workers and subprocesses, which inherit the environment);
:func:`raise_caps` sets them for the current process and its children.
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

from common.errors import InputError


@dataclass(frozen=True)
class Cap:
    """One cap: its environment variable, default and unit (for messages)."""

    env: str
    default: int
    unit: str

    def value(self) -> int:
        """The cap now in force (environment variable, else the default)."""
        raw = os.environ.get(self.env)
        if raw is None or raw.strip() == "":
            return self.default
        try:
            v = int(raw.strip().replace("_", ""))
        except ValueError:
            raise InputError(self.env, f"must be a positive integer, got {raw!r}") from None
        if v <= 0:
            raise InputError(self.env, f"must be a positive integer, got {raw!r}")
        return v


IMAGE_PIXELS = Cap("DENSEPC_MAX_IMAGE_PIXELS", 64 * 1024 * 1024, "pixels")
MESH_BYTES = Cap("DENSEPC_MAX_MESH_BYTES", 1 << 30, "bytes")
FACES = Cap("DENSEPC_MAX_FACES", 3_000_000, "triangles")

CAPS = {"image_pixels": IMAGE_PIXELS, "mesh_bytes": MESH_BYTES, "faces": FACES}


def max_image_pixels() -> int:
    return IMAGE_PIXELS.value()


def max_mesh_bytes() -> int:
    return MESH_BYTES.value()


def max_faces() -> int:
    return FACES.value()


def raise_caps(**values: int | None) -> None:
    """Set caps for this process and its children: ``raise_caps(faces=5_000_000)``.

    Keys are those of :data:`CAPS`; None leaves a cap as it is.
    """
    for key, v in values.items():
        if v is None:
            continue
        cap = CAPS[key]
        if int(v) <= 0:
            raise InputError(cap.env, f"must be a positive integer, got {v}")
        os.environ[cap.env] = str(int(v))


def _hint(cap: Cap) -> str:
    return f"(cap {cap.value():,} {cap.unit}; raise it with {cap.env})"


def check_pixels(width: int, height: int, culprit, what: str = "image") -> None:
    """Refuse a ``width x height`` image over the pixel cap."""
    if int(width) * int(height) > IMAGE_PIXELS.value():
        raise InputError(culprit, f"{what} is too large ({width} x {height} = {int(width) * int(height):,} pixels) "
                                  + _hint(IMAGE_PIXELS))


def check_file_bytes(path, what: str = "mesh file") -> int:
    """The size of ``path``; refused when over the mesh file size cap."""
    size = Path(path).stat().st_size
    if size > MESH_BYTES.value():
        raise InputError(path, f"{what} is too large ({size:,} bytes) " + _hint(MESH_BYTES))
    return size


def check_faces(n: int, culprit, what: str = "model") -> None:
    """Refuse a model with more than the face cap of triangles."""
    if int(n) > FACES.value():
        raise InputError(culprit, f"{what} has too many faces ({int(n):,}) " + _hint(FACES))


def open_image(path, what: str = "image", *, data: bytes | None = None, culprit=None):
    """Open and decode an image, refusing one over the pixel cap before it is decoded.

    Args:
        path: the image file (or, with ``data``, a name for messages).
        what: what the image is, for messages ("texture", "input image").
        data: the encoded bytes, when the image is not a file of its own (GLB).
        culprit: the name errors carry (default ``path``).

    Returns:
        A loaded ``PIL.Image.Image`` (its file is closed).

    Raises:
        InputError: over the pixel cap, or not a decodable image. PIL's
            DecompressionBombError/-Warning never escape.
    """
    from PIL import Image

    culprit = path if culprit is None else culprit
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            src = io.BytesIO(data) if data is not None else path
            cap, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # our cap, checked next, replaces PIL's
            try:
                im = Image.open(src)  # reads the header only
            finally:
                Image.MAX_IMAGE_PIXELS = cap
            try:
                check_pixels(im.width, im.height, culprit, what)
                im.load()  # decodes; a single-frame file is closed afterwards
            except BaseException:
                im.close()
                raise
            return im
    except InputError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise InputError(culprit, f"{what} is too large ({_one_line(e)}) " + _hint(IMAGE_PIXELS)) from None
    except FileNotFoundError:
        raise InputError(culprit, f"no such {what}") from None
    except IsADirectoryError:
        raise InputError(culprit, f"{what} is a folder, not a file") from None
    except Exception as e:  # PIL raises many types for bad data
        head = "not a decodable image" if what == "image" else f"{what} is not a decodable image"
        raise InputError(culprit, f"{head} ({_one_line(e)})") from None


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the header of encoded image bytes, or None if PIL cannot tell."""
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(io.BytesIO(data)) as im:
                return int(im.width), int(im.height)
    except Exception:
        return None


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return (text[:197] + "...") if len(text) > 200 else (text or type(exc).__name__)
