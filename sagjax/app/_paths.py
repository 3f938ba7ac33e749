"""Paths the app may touch: only inside its FOLDER.

Every path the page sends is relative to FOLDER. It is refused (`PathError`)
when it is absolute, has a `..` part, or resolves (symlinks followed) to a
place outside FOLDER: the app never reads or writes anything else.
"""

from __future__ import annotations

import os
import re
from pathlib import Path, PurePosixPath, PureWindowsPath

__all__ = ["PathError", "inside", "relative", "free_name", "safe_file_name", "IMAGE_SUFFIXES"]

# What the folder view offers as photos (the formats OpenCV decodes for measure).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")


class PathError(ValueError):
    """A path from the page that the app refuses to use."""


def inside(root: Path, rel: str, *, what: str = "path", must_exist: bool = True) -> Path:
    """The real path of `rel` (relative to `root`, '/'-separated), checked to lie in `root`.

    `root` must already be resolved. **Raises** `PathError` for an empty,
    absolute or `..` path, one that leaves `root` through a symlink, or (with
    `must_exist`) one that is not an existing file.
    """
    if not isinstance(rel, str) or not rel.strip():
        raise PathError(f"{what}: give a file name relative to the app's folder, got {rel!r}.")
    if "\0" in rel:
        raise PathError(f"{what}: the name contains a NUL character.")
    if (
        PurePosixPath(rel).is_absolute()
        or PureWindowsPath(rel).is_absolute()
        or re.match(r"^[A-Za-z]:", rel)
    ):
        raise PathError(
            f"{what} '{rel}' is absolute; the app reads and writes only inside its folder "
            f"({root}): give the path relative to it."
        )
    parts = re.split(r"[\\/]", rel)
    if ".." in parts:
        raise PathError(
            f"{what} '{rel}' contains '..'; the app reads and writes only inside its folder "
            f"({root}): give the path relative to it, without '..'."
        )
    real = (root / rel).resolve()
    if real != root and root not in real.parents:
        raise PathError(
            f"{what} '{rel}' leads outside the app's folder ({root}) through a symbolic link; "
            "copy the file into the folder instead."
        )
    if must_exist and not real.is_file():
        raise PathError(f"{what} '{rel}' not found in the app's folder ({root}).")
    return real


def relative(root: Path, path: Path) -> str:
    """`path` (inside `root`) as the page names it: relative, '/'-separated."""
    return PurePosixPath(Path(os.path.relpath(path, root))).as_posix()


def safe_file_name(name: str, *, what: str = "file name") -> str:
    """A bare file name (no folder part) made of ordinary characters, or `PathError`."""
    base = re.split(r"[\\/]", name or "")[-1].strip()
    if base in ("", ".", "..") or base.startswith("."):
        raise PathError(f"{what} {name!r}: give an ordinary file name such as photo.jpg.")
    cleaned = re.sub(r"[^A-Za-z0-9._ -]+", "_", base)
    return cleaned


def free_name(folder: Path, name: str) -> Path:
    """`folder/name`, or `folder/stem-2.ext`, `-3`, ... : the first that does not exist
    (an upload never replaces a file the user has)."""
    p = folder / name
    stem, suffix = p.stem, p.suffix
    i = 2
    while p.exists() or p.is_symlink():
        p = folder / f"{stem}-{i}{suffix}"
        i += 1
    return p
