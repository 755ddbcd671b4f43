"""What every benchmark does with its figures: print them as JSON and keep them, with the machine.

Each benchmark ends with ``record.save(NAME, result, args)``: it prints one JSON object and
writes the same to ``benchmarks/results/NAME.json`` (``--results-dir DIR`` elsewhere,
``--no-save`` not at all)::

    {"benchmark": NAME, "date": ..., "command": "python benchmarks/NAME.py ...",
     "git": {"commit": ..., "dirty": ...}, "machine": {...}, "result": {...}}

``machine`` is the CPU model, its cores (and those this process may use), memory, load average
at the end of the run (other work on the machine slows every figure), the OS, the versions of
Python and of the numerical libraries, and what torch computes with
(:func:`gcpo.determinism.cpu_isa_report`). ``python benchmarks/render.py`` turns the folder into
``docs/benchmarks.md``. A file per benchmark: a new run replaces the previous one (git keeps
the history).

The benchmarks are scripts (``python benchmarks/NAME.py``): this module is imported as their
sibling (``import record``), not as part of a package.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
"""where the records go (one ``NAME.json`` per benchmark)"""

LIBRARIES = ("numpy", "torch", "jsbsim", "stable-baselines3", "gymnasium", "imitation")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every benchmark takes: where its record goes."""
    g = parser.add_argument_group("record")
    g.add_argument("--results-dir", type=Path, default=RESULTS,
                   help=f"folder of the JSON record (default: {RESULTS.relative_to(REPO)})")  # fmt: skip
    g.add_argument("--no-save", action="store_true", help="print the record only")


def add_record_name(parser: argparse.ArgumentParser, default: str) -> None:
    """``--record-name NAME``: the record goes to ``NAME.json`` instead of ``default.json`` (a run
    beside the one that is kept, e.g. tuning against a baseline)."""
    parser.add_argument("--record-name", default=default,
                        help=f"name of the record (benchmarks/results/NAME.json; default: {default})")  # fmt: skip


def check_record_name(parser: argparse.ArgumentParser, name: str, default: str) -> None:
    """Refuse (``parser.error``) a ``--record-name`` that does not start with ``default`` or holds
    other characters than letters, digits, ``_`` and ``-``."""
    if not name.startswith(default) or not name.replace("_", "").replace("-", "").isalnum():
        parser.error(f"--record-name {name!r}: a name starting with {default!r}, of letters, digits, '_' and '-'")


def _cpuinfo_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _mem_gib() -> float | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict[str, Any]:
    """The machine and the software a benchmark ran on."""
    from gcpo.determinism import cpu_isa_report  # imports torch: a second, once, at the end of a run

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        usable = os.cpu_count()
    return {
        "cpu": _cpuinfo_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "memory_gib": _mem_gib(),
        "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()],
        "os": platform.platform(),
        "python": platform.python_version(),
        "versions": {d: _version(d) for d in LIBRARIES},
        "cpu_isa": cpu_isa_report(),
    }


def _git() -> dict[str, Any]:
    def out(*cmd: str) -> str:
        return subprocess.run(["git", *cmd], cwd=REPO, capture_output=True, text=True, timeout=30).stdout.strip()

    try:
        commit = out("rev-parse", "HEAD")
        dirty = bool(out("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit or None, "dirty": dirty if commit else None}


def command() -> str:
    """The command line that ran this benchmark, as one would type it at the repository root."""
    script = Path(sys.argv[0]).resolve()
    try:
        script_text = script.relative_to(REPO).as_posix()
    except ValueError:
        script_text = str(script)
    return shlex.join(["python", script_text, *sys.argv[1:]])


def save(name: str, result: Mapping[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """Print ``result`` as a record (see the module's docstring) and write it to the results folder."""
    from gcpo.files import json_text, write_json

    rec = {
        "benchmark": name,
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command(),
        "git": _git(),
        "machine": machine(),
        "result": dict(result),
    }
    sys.stdout.write(json_text(rec))
    sys.stdout.flush()
    if not args.no_save:
        path = Path(args.results_dir) / f"{name}.json"
        write_json(path, rec)
        print(f"wrote {path}", file=sys.stderr)
    return rec
