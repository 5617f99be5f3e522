"""Writing files so that nobody ever sees half of one."""

from __future__ import annotations

import os
import shutil
import socket
from contextlib import contextmanager
from pathlib import Path


def write_atomic(path: str | Path, data: bytes, tmp_dir: Path | None = None) -> Path:
    """Write ``data`` to a temporary name, then rename it into place; creates missing folders.

    The rename is atomic, so a reader (or a run killed halfway) finds the old file or the new one, never a torn
    one. ``open()`` honours the umask, so the file gets the permissions any other new file would. ``tmp_dir`` (on
    the same file system) gathers the temporary files of a long job in one place, so a resumed job can remove what
    a killed one left without walking the whole tree.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if tmp_dir is not None:
        tmp_dir.mkdir(parents=True, exist_ok=True)
    tmp = (tmp_dir or path.parent) / f".{path.name}.{socket.gethostname()}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


@contextmanager
def staged_folder(out: Path, last: str):
    """Yield a scratch folder beside ``out`` to build its files in. When the block ends without an error they move
    into ``out`` one rename each, ``last`` after all the others (a policy's policy.json after the models it names,
    so a reader never finds it naming files that are not there yet); on an error ``out`` is left as it was."""
    out = Path(out)
    staging = out.parent / f".{out.name}.partial"
    shutil.rmtree(staging, ignore_errors=True)  # left by a run that was killed
    staging.mkdir(parents=True)
    try:
        yield staging
        out.mkdir(parents=True, exist_ok=True)
        # dot-named files are a builder's own scratch (temporary names, half-written files): they stay behind
        names = sorted(path.name for path in staging.iterdir()
                       if path.name != last and not path.name.startswith("."))
        for name in names + ([last] if (staging / last).exists() else []):
            os.replace(staging / name, out / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
