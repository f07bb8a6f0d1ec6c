"""Files written complete-or-not-at-all, and exclusive locks on output folders.

``atomic_write(path, data)`` writes to a unique temporary name in the same folder,
fsyncs, and renames over ``path``: a reader (or a resumed run) sees the old file or
the new one, never a torn one. ``folder_lock(folder, what)`` holds an exclusive
``flock`` on ``folder/.lock`` for the lifetime of a run; a second run into the same
folder is refused with one line naming the holder's pid and host. The kernel drops
the lock when its holder dies, so a lock left by a killed run is stale by
construction and the next run takes it.

``atomic_path(path)`` is the same for writers that want a file name (PIL, numpy, the
PLY writer): they write the temporary it yields, which is renamed over ``path`` when the
block ends without an error. ``remove_temporaries(folder)`` deletes the temporaries a
killed run left (under the folder's lock). ``check_folder`` and ``check_writable`` are
the up-front checks of input folders and output paths of the commands.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
from pathlib import Path

from common.errors import InputError

LOCK_NAME = ".lock"
#: Prefix of every temporary file of atomic_path / atomic_write (``<prefix><name>.<random><suffix>``),
#: for clean-up (:func:`remove_temporaries`).
TMP_PREFIX = ".tmp-"


@contextlib.contextmanager
def atomic_path(path):
    """Yield a unique temporary path beside ``path`` (same suffix) for a writer that wants a
    file name (PIL, numpy, PLY writers); when the block ends normally the file is fsynced and
    renamed over ``path``, when it raises the temporary is removed and ``path`` is untouched."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` complete-or-not-at-all (temp in the same folder, fsync, rename)."""
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        tmp.write_bytes(raw)
    return path


def remove_temporaries(folder) -> list[Path]:
    """Delete the temporaries (``TMP_PREFIX*`` files) that killed runs left in ``folder``; call it
    while holding the folder's :func:`folder_lock`, so that no live writer's temporary goes."""
    gone = []
    for p in Path(folder).glob(TMP_PREFIX + "*"):
        if p.is_file() and not p.is_symlink():
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                gone.append(p)
    return gone


def atomic_json(path, obj, **kw) -> Path:
    """``atomic_write`` of ``json.dumps(obj, indent=1, sort_keys=True)`` plus a newline."""
    kw.setdefault("indent", 1)
    kw.setdefault("sort_keys", True)
    return atomic_write(path, json.dumps(obj, **kw) + "\n")


@contextlib.contextmanager
def folder_lock(folder, what: str = "run"):
    """Hold an exclusive lock on ``folder`` (created if missing) while the block runs.

    Raises:
        InputError naming the folder and the holder (pid, host, what) when another process holds it.
    """
    import fcntl

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 512, 0).decode("utf-8", "replace").strip() or "another process"
            raise InputError(folder, f"in use by {holder} (wait for it to finish, or stop it)") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{what} pid {os.getpid()} on {socket.gethostname()}".encode(), 0)
        yield path
    finally:
        os.close(fd)  # closing the descriptor drops the flock


def check_owned_folder(folder, marker: str, allowed=()) -> None:
    """Refuse (InputError) a ``folder`` the package did not write.

    The package wrote it when it is a real folder (not a link), holds ``marker`` (its manifest
    or state file), and every entry matches ``marker``, one of the glob patterns ``allowed``,
    the lock file or a temporary of :func:`atomic_write`.
    """
    import fnmatch

    folder = Path(folder)
    if folder.is_symlink() or not folder.is_dir():
        raise InputError(folder, "is not a folder the package wrote (a file or a link); not deleted")
    if not (folder / marker).is_file():
        raise InputError(folder, f"holds no {marker}, so the package did not write it; not deleted")
    patterns = (marker, LOCK_NAME, TMP_PREFIX + "*", *allowed)
    foreign = sorted(p.name for p in folder.iterdir() if not any(fnmatch.fnmatchcase(p.name, pat) for pat in patterns))
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise InputError(folder, f"holds files the package did not write ({shown}); not deleted")


def remove_owned_folder(folder, marker: str, allowed=(), *, contents_only: bool = False) -> None:
    """Delete ``folder`` after :func:`check_owned_folder`; a folder that does not exist is fine.

    ``contents_only``: keep the folder and its lock file (the caller holds :func:`folder_lock`
    on it) and delete everything else; a folder holding nothing but its lock is left as it is.
    """
    import shutil

    folder = Path(folder)
    if not folder.exists() and not folder.is_symlink():
        return
    if contents_only and folder.is_dir() and not folder.is_symlink() \
            and all(p.name == LOCK_NAME for p in folder.iterdir()):
        return
    check_owned_folder(folder, marker, allowed)
    if not contents_only:
        shutil.rmtree(folder)
        return
    for p in folder.iterdir():
        if p.name == LOCK_NAME:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _naming(path: Path, culprit) -> tuple[str, str]:
    """(culprit, prefix of the problem): the path itself, or an option and then the path."""
    return (str(path), "") if culprit is None else (str(culprit), f"{path}: ")


def check_folder(path, culprit=None, what: str = "folder") -> Path:
    """``path`` must exist and be a folder; InputError naming ``culprit`` (default: the path)."""
    path = Path(path)
    culprit, at = _naming(path, culprit)
    if not path.exists():
        raise InputError(culprit, f"{at}no such {what}")
    if not path.is_dir():
        raise InputError(culprit, f"{at}is a file, not a {what}")
    return path


def check_writable(path, culprit=None, kind: str = "folder") -> Path:
    """``path`` is absent or a ``kind`` (``"folder"`` or ``"file"``), and the nearest existing
    folder at or above where it goes is writable: what an output option must satisfy before
    any work starts. InputError naming ``culprit`` (default: the path)."""
    path = Path(path)
    culprit, at = _naming(path, culprit)
    if path.exists():
        if kind == "folder" and not path.is_dir():
            raise InputError(culprit, f"{at}is a file, not a folder")
        if kind == "file" and path.is_dir():
            raise InputError(culprit, f"{at}is a folder, not a file name")
    here = Path(os.path.abspath(path))
    if not (kind == "folder" and here.is_dir()):
        here = here.parent
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise InputError(culprit, f"{at}cannot be written: {here} is a file, not a folder")
    if not os.access(here, os.W_OK | os.X_OK):
        raise InputError(culprit, f"{at}cannot be written: {here} is not writable")
    return path


def publish_folder(tmp, out) -> Path:
    """Rename a finished temporary folder ``tmp`` (from ``tempfile.mkdtemp``, mode 0700) to
    ``out``, with the permissions the umask gives a new folder; an empty ``out`` is replaced."""
    tmp, out = Path(tmp), Path(out)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)
    if out.is_dir() and not out.is_symlink() and not any(out.iterdir()):
        out.rmdir()
    os.rename(tmp, out)
    return out
