"""Writing files so that a killed stage leaves nothing half-written, and the same content gives
the same bytes; reading inputs so that a missing or corrupt one is one :class:`InputError` line
naming its path."""

from __future__ import annotations

import contextlib
import glob
import itertools
import json
import os
import shutil
import zipfile
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence


class InputError(ValueError):
    """An input file or folder of a stage is missing, unreadable or not what it should be; the
    message names the path and what is wrong with it (stages print it as one line, exit 2)."""


class MissingInputError(InputError, FileNotFoundError):
    """An :class:`InputError` for an input that does not exist; also a ``FileNotFoundError``, so
    callers that catch that keep working."""


def one_line(e: BaseException, limit: int = 200) -> str:
    """``str(e)`` on one line (whitespace runs folded to a space), cut to ``limit`` characters."""
    text = " ".join(str(e).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def require_exists(path: str | Path, what: str = "input") -> Path:
    """``path`` as a ``Path``; :class:`MissingInputError` ("<what> <path> does not exist") if it is absent."""
    p = Path(path)
    if not p.exists():
        raise MissingInputError(f"{what} {p} does not exist")
    return p


def read_json(path: str | Path, what: str = "JSON file", *, keys: Iterable[str] = ()) -> dict[str, Any]:
    """The JSON object in file ``path``, or :class:`InputError` naming ``path``.

    Refused: a missing file ("<what> <path> does not exist"), a folder or an unreadable file, text
    that is not UTF-8 or not valid JSON ("<path> is not valid JSON: line N column M (...)"), and
    a document that is not a JSON object or lacks one of ``keys`` ("<path> is not a JSON object
    with keys a, b (...)").
    """
    p = require_exists(path, what)
    keys = list(keys)
    try:
        text = p.read_text(encoding="utf-8")
    except IsADirectoryError:
        raise InputError(f"{what} {p} is a folder, not a file") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{what} {p} is not valid JSON: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise InputError(f"{what} {p} cannot be read: {e.strerror or e}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{what} {p} is not valid JSON: line {e.lineno} column {e.colno} ({e.msg})") from None
    wanted = f"a JSON object with keys {', '.join(keys)}" if keys else "a JSON object"
    if not isinstance(data, dict):
        raise InputError(f"{what} {p} is not {wanted} (it holds a JSON {_json_kind(data)})")
    missing = [k for k in keys if k not in data]
    if missing:
        raise InputError(f"{what} {p} is not {wanted} (missing {', '.join(missing)})")
    return data


def _json_kind(data: Any) -> str:
    if isinstance(data, list):
        return "array"
    if isinstance(data, str):
        return "string"
    if isinstance(data, bool):
        return "boolean"
    if isinstance(data, (int, float)):
        return "number"
    return "null" if data is None else type(data).__name__


def json_default(o: Any) -> Any:
    """JSON for numpy scalars and arrays and paths; anything else is a programming error."""
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-able: {type(o).__name__}")


def json_text(obj: Any) -> str:
    """``obj`` as the JSON every output uses: indented, keys sorted, one final newline."""
    return json.dumps(obj, indent=2, sort_keys=True, default=json_default) + "\n"


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as JSON (:func:`json_text`) atomically."""
    text = json_text(obj)
    atomic_write(path, lambda tmp: tmp.write_text(text))


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> None:
    """Write ``rows`` as CSV atomically (for ``dvc plots``): a header of ``columns`` (default: the
    first row's keys), then one line per row; a missing value is an empty cell, a float is written
    with 6 significant digits."""
    cols = list(columns) if columns is not None else (list(rows[0].keys()) if rows else [])
    lines = [",".join(cols)]
    for r in rows:
        lines.append(",".join(_csv_cell(r.get(c)) for c in cols))
    text = "\n".join(lines) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
"""the date of every zip entry we write (the earliest a zip can hold): no wall clock in outputs"""


def atomic_write(path: str | Path, write: Callable[[Path], None], *, suffix: str = "") -> None:
    """``write(tmp)`` to a temporary name next to ``path``, then ``os.replace`` it into place:
    ``path`` is the old file, the complete new one, or absent, never a partial file. ``suffix``
    ends the temporary name (for writers that insist on an extension)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path)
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


# ------------------------------------------------------------------ output folders
def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def _left_by(path: Path, tag: str) -> int | None:
    """The pid in ``.NAME.<tag>-<pid>[suffix]``, or None when ``path`` is not such a name."""
    rest = path.name.rsplit(f".{tag}-", 1)
    if len(rest) != 2:
        return None
    digits = "".join(itertools.takewhile(str.isdigit, rest[1]))
    return int(digits) if digits else None


def sweep_stale(final: str | Path) -> list[Path]:
    """Clean up what a killed run left beside ``final``: temporary siblings
    (``.NAME.tmp-<pid>...``) of processes that no longer run are removed, and when ``final`` is
    missing but a killed :func:`staged_dir` commit left the previous output as ``.NAME.old-<pid>``,
    that output is put back. Returns the paths removed."""
    final = Path(final)
    removed = []
    if not final.parent.is_dir():
        return removed
    for tag in ("tmp", "old"):
        for p in sorted(final.parent.glob(f".{glob.escape(final.name)}.{tag}-*")):
            pid = _left_by(p, tag)
            if pid is None or _pid_alive(pid):
                continue
            if tag == "old" and not final.exists() and p.is_dir():
                os.replace(p, final)
                continue
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink(missing_ok=True)
            removed.append(p)
    return removed


@contextlib.contextmanager
def staged_dir(final: str | Path) -> Iterator[Path]:
    """Write an output folder so that a killed or failed stage leaves nothing a later run would
    trust, and loses nothing: yields a fresh temporary sibling of ``final``; when the block ends
    normally it becomes ``final`` (the previous ``final`` is first renamed aside, then removed,
    so at every moment one complete output exists); when it raises, the temporary folder is
    removed. Leftovers of killed runs are swept first (:func:`sweep_stale`)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(final)
    tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = final.with_name(f".{final.name}.old-{os.getpid()}")
    if final.exists() or final.is_symlink():
        if final.is_dir() and not final.is_symlink():
            os.replace(final, old)
        else:
            final.unlink()
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)
