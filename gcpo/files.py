"""Writing files so that a killed stage leaves nothing half-written, and the same content gives
the same bytes."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Callable

ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
"""the date of every zip entry we write (the earliest a zip can hold): no wall clock in outputs"""


def atomic_write(path: str | Path, write: Callable[[Path], None], *, suffix: str = "") -> None:
    """``write(tmp)`` to a temporary name next to ``path``, then ``os.replace`` it into place:
    ``path`` is the old file, the complete new one, or absent, never a partial file. ``suffix``
    ends the temporary name (for writers that insist on an extension)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def zip_entry(name: str, compress_type: int = zipfile.ZIP_STORED) -> zipfile.ZipInfo:
    """A zip entry dated :data:`ZIP_EPOCH`, readable by all (mode 0644)."""
    info = zipfile.ZipInfo(name, date_time=ZIP_EPOCH)
    info.compress_type = compress_type
    info.external_attr = 0o644 << 16
    return info
