"""Confinement: every file a model names (MTL, texture, glTF buffer) must resolve, after
symlinks, inside the model's root folder; it is refused before anything is opened."""

from __future__ import annotations

from pathlib import Path

from .errors import MeshError, _one_line, display_path


def _inside(path: Path, root: Path) -> bool:
    try:
        return path.is_relative_to(root)
    except (ValueError, TypeError):
        return False


def _resolve_confined(mesh_path: Path, base: Path, name: str, root: Path, what: str,
                      missing: list | None = None) -> Path | None:
    """Resolve ``name`` (relative to ``base``) and refuse it if it lies outside ``root``.

    Nothing is opened here; only ``os.path.realpath`` style resolution (which
    follows symlinks) and, for a missing file, a case-insensitive look-up of
    the name in its (confined) folder. A missing file raises, or, when
    ``missing`` is a list, appends the reason to it and returns None.
    """
    name = name.replace("\\", "/")
    if "\x00" in name:
        raise MeshError(mesh_path, f"{what} name {name!r} holds a NUL byte; refused")
    cand = Path(name)
    if not cand.is_absolute():
        cand = base / cand
    try:
        resolved = cand.resolve()
    except (OSError, RuntimeError, ValueError) as e:  # a symlink loop
        raise MeshError(mesh_path, f"{what} {name!r} cannot be resolved ({_one_line(e)}); refused") from None
    if not _inside(resolved, root):
        raise MeshError(
            mesh_path,
            f"{what} {name!r} resolves outside the model folder {display_path(root)}; refused",
        )
    if resolved.exists():
        return resolved
    # ShapeNet has a few names whose case differs from the file on disk.
    folder = resolved.parent
    if folder.is_dir():
        low = resolved.name.lower()
        for entry in folder.iterdir():
            if entry.name.lower() == low:
                try:
                    real = entry.resolve()
                except (OSError, RuntimeError) as e:
                    raise MeshError(mesh_path, f"{what} {name!r} cannot be resolved ({_one_line(e)}); refused") from None
                if not _inside(real, root):
                    raise MeshError(
                        mesh_path, f"{what} {name!r} resolves outside the model folder {display_path(root)}; refused"
                    )
                return real
    reason = f"missing {what} {name!r} (looked for {display_path(resolved)})"
    if missing is None:
        raise MeshError(mesh_path, reason)
    missing.append(reason)
    return None
