"""Many experiments of the pipeline with DVC: queue a params grid, tabulate the results, share them.

This module drives the ``dvc`` command line (the standard library and :mod:`subprocess` only: it
imports nothing of DVC and no other gcpo module), in the repository it is run in (``--repo``,
default ``.``):

- ``grid`` queues the cross product of ``--set key=v1,v2,...`` options, one
  ``dvc exp run --queue -S key=value ... [targets]`` per cell, each with a readable name when
  ``--name-prefix`` is given (``t3-n32-k0.99``: the prefix, then each key's initial and its value).
  Every option is checked before anything is queued (its syntax, a key the params files have, no
  repeated key or value, names no experiment has yet); a bad one stops it with one line naming it.
  ``--start -j N`` then runs ``dvc queue start -j N`` and polls ``dvc queue status`` until its
  experiments are done; an experiment that failed ends it with one line naming it and the last
  error line of its ``dvc queue logs`` (the log's tail is printed above that line). What DVC's
  queue does with several workers is handled where it can be (:func:`wait_for_workers_to_exit`,
  :func:`wait_for_queue`) and said in one line where it cannot.
- ``table`` reads ``dvc exp show --json`` (or a saved copy, ``--json FILE``) and renders a
  markdown table of chosen params (``--param KEY``; default: those that differ across the rows)
  and metrics (``--metric FILE:KEY``) per experiment, the baseline commit first: the paper's
  Table 3 from the experiments' metrics. A
  failed experiment's metrics read ``failed`` (DVC reports its baseline's files for it), a queued or
  running one's ``queued`` / ``running``, a metric file or key an experiment does not have
  ``not run``.
- ``collect`` keeps the experiments' results in the repository (``--out``, default
  ``reports/experiments.json``, a file git tracks and the ``report`` stage reads): per experiment
  its name, the commit it was run from, its state, its params, the params it changed against that
  commit, the metrics files of its evaluations, demonstrations and BC, and the training curves
  of its GCPO variants (online success and behavioural-goal difficulty, read from the
  experiment's commit in ``--curves-from``, a clone that holds the ``dvc exp`` refs). Only finished
  experiments are kept; one already in the file is replaced by its newer run, and the others
  stay, so results from several machines and sessions add up. ``dvc exp`` refs live in one clone; this file travels with the repository.
- ``share push`` / ``share pull`` move experiments between machines through a shared git remote
  and a shared DVC remote: ``dvc exp push <git-remote>`` (the experiments' git refs, and their
  cached outputs to the DVC remote) and ``dvc exp pull <git-remote>`` (refs and outputs, so that
  ``dvc exp apply <name>`` restores an experiment's artifacts), then the experiments' table. Both
  refuse to run without a DVC remote (``dvc remote add -d NAME URL``): without one, the refs
  would travel without the artifacts.

The ``dvc`` run is the one on ``PATH`` with this interpreter's folder first (the project's venv),
which is also the one ``dvc queue start`` spawns its workers with; analytics are off.

CLI::

    python -m gcpo.experiments grid --set train_gcpo.curriculum.n_eval_goals=32,96,320 \\
        --set train_gcpo.curriculum.kappa=0.9,0.99,0.995 --name-prefix t3 --start -j 2 evaluate@gcpo
    python -m gcpo.experiments table --param train_gcpo.curriculum.n_eval_goals \\
        --param train_gcpo.curriculum.kappa --metric metrics/evaluate/gcpo.json:success_rate_nmr --std
    python -m gcpo.experiments collect --name-prefix t3 --out reports/experiments.json
    python -m gcpo.experiments share push origin --all
    python -m gcpo.experiments share pull origin --all

Exit status: 0; 2 for a bad option (nothing was queued or pushed); 1 when a ``dvc`` command or an
experiment failed.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import io
import itertools
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence, TextIO

__all__ = [
    "CURVE_FILES",
    "Axis",
    "Dvc",
    "ExperimentError",
    "QueueTask",
    "Row",
    "abbreviations",
    "cell_names",
    "changed_params",
    "check_keys",
    "collect_rows",
    "dvc_env",
    "experiment_records",
    "flatten_params",
    "git_curves",
    "grid_cells",
    "main",
    "merge_records",
    "metric_value",
    "param_value",
    "parse_queue_status",
    "parse_set",
    "parse_sets",
    "queue_command",
    "read_curve",
    "read_records",
    "render_table",
    "report_failures",
    "split_values",
    "wait_for_queue",
    "wait_for_workers_to_exit",
    "workers_alive",
]

BUSY = ("Queued", "Running")
"""``dvc queue status`` states of a task not finished yet"""

QUEUED_LINE = re.compile(r"Queued experiment '([^']+)' for future execution")
"""what ``dvc exp run --queue`` prints for each experiment it queues (its name, or its short rev)"""

_KEY = re.compile(r"[A-Za-z_][\w-]*(?:\.[\w-]+)*")
_FILE = re.compile(r"[^\s:=,]+\.(?:ya?ml|json|toml|py)")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_SWEEP = re.compile(r"(choice|range|interval|glob|sort|shuffle|tag)\(")
_PAIRS = {"[": "]", "{": "}", "(": ")"}


class ExperimentError(Exception):
    """A one-line error: ``status`` 2 for a bad option (nothing was done), 1 for a failed run."""

    def __init__(self, message: str, status: int = 1) -> None:
        super().__init__(message)
        self.status = status


def _usage(message: str) -> ExperimentError:
    return ExperimentError(message, status=2)


# ---------------------------------------------------------------------------- --set options
@dataclass(frozen=True)
class Axis:
    """One ``--set`` option: a params key (``file:key`` for another params file) and its values."""

    key: str
    values: tuple[str, ...]

    @property
    def file(self) -> str:
        return self.key.split(":", 1)[0] if ":" in self.key else "params.yaml"

    @property
    def dotted(self) -> str:
        return self.key.split(":", 1)[1] if ":" in self.key else self.key


def split_values(text: str) -> list[str]:
    """``text`` split at the commas outside brackets and quotes (``[1,2],[3,4]`` is two values);
    raises ``ValueError`` on an unbalanced bracket or quote."""
    out: list[str] = []
    cur: list[str] = []
    stack: list[str] = []
    quote = ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in _PAIRS:
            stack.append(_PAIRS[ch])
        elif ch in _PAIRS.values():
            if not stack or stack.pop() != ch:
                raise ValueError(f"unbalanced {ch!r}")
        elif ch == "," and not stack:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    if quote:
        raise ValueError(f"unclosed {quote}")
    if stack:
        raise ValueError(f"unclosed {'([{'[')]}'.index(stack[-1])]!r}")
    out.append("".join(cur).strip())
    return out


def parse_set(option: str) -> Axis:
    """One ``--set key=v1,v2,...`` option as an :class:`Axis`; ``ExperimentError`` (status 2) naming
    the option if it is not one."""
    if "=" not in option:
        raise _usage(f"--set {option!r} is not key=v1,v2,... (no '=')")
    key, _, rest = option.partition("=")
    key = key.strip()
    file, _, dotted = key.rpartition(":")
    if (file and not _FILE.fullmatch(file)) or not _KEY.fullmatch(dotted):
        raise _usage(f"--set {option!r}: {key!r} is not a params key (a.b.c, or params_file.yaml:a.b.c)")
    try:
        values = split_values(rest)
    except ValueError as e:
        raise _usage(f"--set {option!r}: {e}") from None
    if any(v == "" for v in values):
        raise _usage(f"--set {option!r} has an empty value (write key=v1,v2,...)")
    for v in values:
        if _SWEEP.match(v):
            raise _usage(f"--set {option!r}: write the values out (key=v1,v2,...); the grid expands them, not DVC")
    seen: set[str] = set()
    for v in values:
        if v in seen:
            raise _usage(f"--set {option!r} repeats the value {v}")
        seen.add(v)
    return Axis(key=key, values=tuple(values))


def parse_sets(options: Sequence[str]) -> list[Axis]:
    """Every ``--set`` option, checked one by one, then for a key given twice."""
    if not options:
        raise _usage("give at least one --set key=v1,v2,...")
    axes = [parse_set(o) for o in options]
    seen: set[tuple[str, str]] = set()
    for a in axes:
        if (a.file, a.dotted) in seen:
            raise _usage(f"--set {a.key} is given twice (one --set per key, its values comma-separated)")
        seen.add((a.file, a.dotted))
    return axes


def check_keys(axes: Sequence[Axis], known: Mapping[str, Iterable[str]]) -> None:
    """Each axis names a key of its params file: a leaf of ``known[file]`` (the flat keys DVC
    tracks, ``dvc params diff --all --json``) or a section holding some. A file DVC does not track
    is not checked (``dvc exp run -S`` adds keys to it)."""
    for a in axes:
        if a.file not in known:
            continue
        keys = set(known[a.file])
        if a.dotted not in keys and not any(k.startswith(a.dotted + ".") for k in keys):
            same_leaf = sorted(k for k in keys if k.rsplit(".", 1)[-1] == a.dotted.rsplit(".", 1)[-1])
            near = same_leaf or difflib.get_close_matches(a.dotted, sorted(keys), n=2, cutoff=0.9)
            hint = f" (did you mean {', '.join(near[:3])}?)" if near else ""
            raise _usage(f"--set {a.key}: {a.file} has no key {a.dotted}{hint}")


def grid_cells(axes: Sequence[Axis]) -> list[tuple[tuple[str, str], ...]]:
    """The cross product of the axes' values, the first axis slowest: ``((key, value), ...)`` per cell."""
    return [tuple(zip([a.key for a in axes], combo)) for combo in itertools.product(*(a.values for a in axes))]


def abbreviations(keys: Sequence[str]) -> dict[str, str]:
    """A short label per key for experiment names: the initial of its last component
    (``train_gcpo.curriculum.kappa`` -> ``k``), the whole last component where two initials
    clash, the whole key (dots as ``_``) where those clash too."""
    last = {k: k.rsplit(":", 1)[-1].rsplit(".", 1)[-1] for k in keys}
    for make in (lambda k: last[k][0], lambda k: last[k], lambda k: re.sub(r"[^\w-]", "_", k)):
        labels = {k: make(k) for k in keys}
        if len(set(labels.values())) == len(keys):
            return labels
    raise _usage(f"keys {', '.join(keys)} cannot be told apart in experiment names")  # pragma: no cover


def _name_part(value: str) -> str:
    text = re.sub(r"[\[\]{}()'\"\s]", "", value)
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", text)
    return re.sub(r"\.{2,}", ".", text).strip("._") or "_"


def cell_names(prefix: str, cells: Sequence[tuple[tuple[str, str], ...]]) -> list[str]:
    """``prefix-<label><value>-...`` per cell (a valid git ref name); ``ExperimentError`` if the
    prefix is not a name or two cells come out the same."""
    if not _NAME.fullmatch(prefix) or ".." in prefix or prefix.endswith((".", ".lock")):
        raise _usage(f"--name-prefix {prefix!r} is not a name (letters, digits, '.', '_', '-')")
    if not cells:
        return []
    labels = abbreviations([k for k, _ in cells[0]])
    names = ["-".join([prefix, *(f"{labels[k]}{_name_part(v)}" for k, v in cell)]) for cell in cells]
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in seen:
            raise _usage(f"cells {seen[n] + 1} and {i + 1} would both be named {n}: values that differ only in "
                         "characters a name cannot hold")  # fmt: skip
        seen[n] = i
    return names


def queue_command(cell: tuple[tuple[str, str], ...], name: str | None, targets: Sequence[str]) -> list[str]:
    """The ``dvc exp run --queue`` arguments of one cell."""
    cmd = ["exp", "run", "--queue"]
    for k, v in cell:
        cmd += ["-S", f"{k}={v}"]
    if name:
        cmd += ["-n", name]
    return cmd + list(targets)


# ---------------------------------------------------------------------------- running dvc
def dvc_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) with this interpreter's folder first on
    ``PATH`` (its ``dvc``, which the queue's workers are spawned with too) and DVC analytics off."""
    env = dict(os.environ if base is None else base)
    bindir = str(Path(sys.executable).parent)
    parts = env.get("PATH", "").split(os.pathsep)
    if parts[:1] != [bindir]:
        env["PATH"] = os.pathsep.join([bindir, *[p for p in parts if p]])
    env["DVC_NO_ANALYTICS"] = "1"
    return env


def _last_error(output: str) -> str:
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    for pat in (r"^error: ", r"^ERROR: "):
        hits = [ln for ln in lines if re.match(pat, ln)]
        if hits:
            return re.sub(r"^(error|ERROR): ", "", hits[-1])
    return lines[-1] if lines else "no output"


class Dvc:
    """Runs ``dvc`` (and ``git``) in one repository with :func:`dvc_env`."""

    def __init__(self, repo: Path | str = ".", env: Mapping[str, str] | None = None) -> None:
        self.repo = Path(repo)
        self.env = dvc_env(env)
        exe = shutil.which("dvc", path=self.env["PATH"])
        if exe is None:
            raise _usage("no dvc on PATH (install the project: pip install -e .)")
        self.exe = exe
        if not (self.repo / ".dvc").is_dir():
            raise _usage(f"{self.repo.resolve()} is not a DVC repository (no .dvc/; --repo names one)")

    def run(self, args: Sequence[str], *, check: bool = True, timeout: float | None = None,
            tool: str = "dvc") -> subprocess.CompletedProcess[str]:  # fmt: skip
        exe = self.exe if tool == "dvc" else tool
        p = subprocess.run([exe, *args], cwd=self.repo, env=self.env, capture_output=True, text=True,
                           timeout=timeout)  # fmt: skip
        if check and p.returncode != 0:
            raise ExperimentError(f"{tool} {' '.join(args)} failed: {_last_error(p.stdout + p.stderr)}")
        return p

    def start_queue(self, jobs: int) -> None:
        """``dvc queue start -j jobs``. Its output goes to a file, not a pipe: the workers it spawns
        inherit the descriptors, and a pipe would stay open (and this call wait) until they exit."""
        with tempfile.TemporaryFile("w+") as out:
            p = subprocess.run([self.exe, "queue", "start", "-j", str(jobs)], cwd=self.repo, env=self.env,
                               stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)  # fmt: skip
            out.seek(0)
            text = out.read()
        if p.returncode != 0:
            raise ExperimentError(f"dvc queue start -j {jobs} failed: {_last_error(text)}")

    def params_keys(self) -> dict[str, list[str]]:
        """The flat keys of every params file the pipeline tracks (``dvc params diff --all --json``)."""
        p = self.run(["params", "diff", "--all", "--json"], check=False)
        try:
            data = json.loads(p.stdout or "{}")
        except json.JSONDecodeError:
            return {}
        return {f: list(keys) for f, keys in data.items() if isinstance(keys, dict)}

    def experiment_names(self, tasks: Sequence[QueueTask] | None = None) -> set[str]:
        """Names of the experiments of HEAD and of the queue's tasks (``tasks``: a status read)."""
        p = self.run(["exp", "list", "--name-only"], check=False)
        names = {ln.strip() for ln in p.stdout.splitlines() if ln.strip()}
        if tasks is None:
            tasks = self.queue_status()[0]
        return names | {t.name for t in tasks if t.name}

    def queue_status(self) -> tuple[list[QueueTask], tuple[int, int] | None]:
        return parse_queue_status(self.run(["queue", "status"]).stdout)

    def exp_show(self, extra: Sequence[str] = ()) -> list[dict[str, Any]]:
        p = self.run(["exp", "show", "--json", *extra])
        try:
            return json.loads(p.stdout)
        except json.JSONDecodeError as e:
            raise ExperimentError(f"dvc exp show --json printed no JSON ({e})") from None


# ---------------------------------------------------------------------------- the queue
@dataclass(frozen=True)
class QueueTask:
    """One line of ``dvc queue status``."""

    task: str  # the first 7 characters of the queued stash commit
    name: str  # "" when the experiment has none yet
    status: str  # Queued | Running | Success | Failed | Unknown


def parse_queue_status(text: str) -> tuple[list[QueueTask], tuple[int, int] | None]:
    """The tasks of a ``dvc queue status`` output and its ``(active, idle)`` worker counts (None
    if it has no worker line). Columns are cut at the header's column starts."""
    lines = text.splitlines()
    tasks: list[QueueTask] = []
    workers: tuple[int, int] | None = None
    header = next((i for i, ln in enumerate(lines) if re.match(r"\s*Task\s+Name\s+Created\s+Status\s*$", ln)), None)
    if header is not None:
        h = lines[header]
        name_at, created_at = h.index("Name"), h.index("Created")
        for ln in lines[header + 1 :]:
            if not ln.strip():
                break
            parts = ln.split()
            tasks.append(QueueTask(task=parts[0], name=ln[name_at:created_at].strip(), status=parts[-1]))
    for ln in lines:
        m = re.match(r"\s*Worker status: (\d+) active, (\d+) idle", ln)
        if m:
            workers = (int(m.group(1)), int(m.group(2)))
    return tasks, workers


def _matches(task: QueueTask, ident: str) -> bool:
    return ident == task.name or (not task.name and ident.startswith(task.task)) or ident == task.task


def _log_tail(dvc: Dvc, ident: str, n: int = 6) -> tuple[list[str], str]:
    p = dvc.run(["queue", "logs", ident], check=False)
    text = p.stdout + p.stderr
    lines = [ln.rstrip() for ln in text.splitlines() if ln.strip()]
    if p.returncode != 0 or not lines:
        return [], "no log (dvc queue logs has none for it)"
    return lines[-n:], _last_error(text)


def workers_alive(repo: Path) -> bool:
    """Whether a queue worker process of ``repo`` is alive, from the files DVC keeps for each
    (``.dvc/tmp/exps/celery/dvc-exp-worker-N.json``: its pid, and its return code once it exited).
    ``dvc queue status`` counts only the workers that answer its ping within a second."""
    for f in (repo / ".dvc" / "tmp" / "exps" / "celery").glob("dvc-exp-worker-*.json"):
        try:
            info = json.loads(f.read_text())
            if info.get("returncode") is None:
                os.kill(int(info["pid"]), 0)
                return True
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return False


def wait_for_workers_to_exit(dvc: Dvc, *, limit: float = 30.0, log: TextIO | None = None,
                             sleep: Callable[[float], None] = time.sleep,
                             clock: Callable[[], float] = time.monotonic) -> list[QueueTask]:  # fmt: skip
    """Before queueing: if the queue's workers are idle (no task queued or running), wait up to
    ``limit`` seconds for them to exit; return the queue's tasks. An idle worker exits 10 s after
    the queue empties, and one that exits while new tasks arrive can take a task and drop it (the
    task then reads ``Running`` for ever, with no log)."""
    log = log or sys.stderr
    t0 = clock()
    noted = False
    while True:
        tasks, workers = dvc.queue_status()
        if any(t.status in BUSY for t in tasks):
            return tasks  # busy workers take the new tasks when they are done
        if (not (workers and sum(workers)) and not workers_alive(dvc.repo)) or clock() - t0 >= limit:
            return tasks
        if not noted:
            print("note: waiting for the queue's idle workers to exit before queueing", file=log, flush=True)
            noted = True
        sleep(2.0)


def _find(tasks: Sequence[QueueTask], ident: str) -> QueueTask | None:
    return next((t for t in tasks if _matches(t, ident)), None)


def wait_for_queue(dvc: Dvc, idents: Sequence[str], *, jobs: int, poll: float = 5.0, timeout: float | None = None,
                   stale: float = 30.0, log: TextIO | None = None, sleep: Callable[[float], None] = time.sleep,
                   clock: Callable[[], float] = time.monotonic) -> dict[str, str]:  # fmt: skip
    """Poll ``dvc queue status`` until none of ``idents`` (the experiments queued) is queued or
    running; return the final status of each (``missing`` for one the queue does not list).

    When no queue worker is alive (neither counted by ``dvc queue status`` nor a live process)
    for ``stale`` seconds: with experiments still queued (workers that exited early), the workers
    are started again (``dvc queue start -j jobs``, at most five times); with experiments only
    ``Running``, DVC lost them (a worker took the task and exited) and it stops with one line
    saying so and what to do."""
    log = log or sys.stderr
    t0 = clock()
    dead_since: float | None = None
    restarts = 0
    last = ""
    while True:
        tasks, workers = dvc.queue_status()
        found = {i: _find(tasks, i) for i in idents}
        status = {i: (t.status if t else "missing") for i, t in found.items()}
        queued = [i for i, st in status.items() if st == "Queued"]
        running = [i for i, st in status.items() if st == "Running"]
        finished = len(idents) - len(queued) - len(running)
        line = f"{len(running)} running, {len(queued)} queued, {finished} finished of {len(idents)}"
        if line != last:
            print(f"queue: {line} ({clock() - t0:.0f} s)", file=log, flush=True)
            last = line
        if not queued and not running:
            return status
        now = clock()
        if (workers and sum(workers)) or workers_alive(dvc.repo):
            dead_since = None
        elif dead_since is None:
            dead_since = now
        elif now - dead_since >= stale:
            if not queued:
                raise ExperimentError(
                    f"{', '.join(running)}: 'Running' in dvc queue status, but no queue worker has been alive for "
                    f"{stale:.0f} s: DVC lost the task (a worker took it and exited; its log: "
                    f".dvc/tmp/exps/celery/dvc-exp-worker-*.out); dvc queue kill {running[0]} marks it failed, "
                    "then queue it again")  # fmt: skip
            if restarts >= 5:
                raise ExperimentError(f"the queue's workers keep exiting with {len(queued)} experiments queued "
                                      f"({', '.join(queued)}); dvc queue start -j {jobs} to retry")  # fmt: skip
            print(f"note: no queue worker alive with {len(queued)} experiments queued; dvc queue start -j {jobs} "
                  "again", file=log, flush=True)  # fmt: skip
            dvc.start_queue(jobs)
            restarts += 1
            dead_since = None
        if timeout is not None and now - t0 > timeout:
            raise ExperimentError(f"still queued or running after {timeout:.0f} s: {', '.join(running + queued)} "
                                  "(dvc queue status; dvc queue kill NAME stops one)")  # fmt: skip
        sleep(poll)


def _count(n: int) -> str:
    return f"{n} experiment" + ("" if n == 1 else "s")


def report_failures(dvc: Dvc, statuses: Mapping[str, str], log: TextIO | None = None) -> None:
    """Print each failed experiment's log tail; raise one line naming them all and the first
    one's last error line."""
    log = log or sys.stderr
    failed = [i for i, s in statuses.items() if s not in ("Success",)]
    if not failed:
        return
    first = ""
    for ident in failed:
        if statuses[ident] == "missing":
            why = "it is not in dvc queue status"
        else:
            tail, reason = _log_tail(dvc, ident)
            why = f"its log ends: {reason}" if tail else reason
            if tail:
                print(f"--- dvc queue logs {ident} (tail)", file=log)
                print("\n".join(f"    {ln}" for ln in tail), file=log, flush=True)
        first = first or f"{ident}: {why}"
    raise ExperimentError(f"{len(failed)} of {_count(len(statuses))} failed: {', '.join(failed)} ({first}; "
                          f"dvc queue logs {failed[0]} for the whole log)")  # fmt: skip


# ---------------------------------------------------------------------------- exp show -> table
@dataclass
class Row:
    """One experiment (or baseline commit) of ``dvc exp show --json``."""

    name: str
    rev: str
    kind: str  # "baseline" | "experiment"
    state: str  # "done" | "failed" | "queued" | "running"
    params: dict[str, Any]  # params file -> its data
    metrics: dict[str, Any]  # metrics file -> {"data": ...} or {"error": ...}


def _state(executor: Mapping[str, Any] | None, error: Any) -> str:
    state = (executor or {}).get("state")
    if state in ("queued", "running", "failed"):
        return str(state)
    return "failed" if error else "done"


def _files(data: Mapping[str, Any] | None, kind: str) -> dict[str, Any]:
    files = (data or {}).get(kind) or {}
    return {f: v for f, v in files.items() if isinstance(v, Mapping)}


def collect_rows(shown: Sequence[Mapping[str, Any]], *, baseline: bool = True) -> list[Row]:
    """The rows of a ``dvc exp show --json`` document: each baseline commit (unless not
    ``baseline``), then its experiments (the final revision of each); the workspace is left out."""
    rows: list[Row] = []
    for entry in shown:
        if entry.get("rev") == "workspace":
            continue
        data = entry.get("data") or {}
        if baseline:
            rows.append(Row(name=entry.get("name") or str(entry.get("rev", ""))[:7], rev=str(entry.get("rev", "")),
                            kind="baseline", state=_state(None, entry.get("error")),
                            params=_params(data), metrics=_files(data, "metrics")))  # fmt: skip
        for exp in entry.get("experiments") or []:
            revs = exp.get("revs") or []
            if not revs:
                continue
            r = revs[0]
            rdata = r.get("data") or {}
            rev = str(r.get("rev", ""))
            rows.append(Row(name=exp.get("name") or r.get("name") or rev[:7], rev=rev, kind="experiment",
                            state=_state(exp.get("executor"), r.get("error")),
                            params=_params(rdata), metrics=_files(rdata, "metrics")))  # fmt: skip
    return rows


def _params(data: Mapping[str, Any]) -> dict[str, Any]:
    return {f: v.get("data") for f, v in _files(data, "params").items() if "data" in v}


_MISSING = object()


def _lookup(tree: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if isinstance(tree, Mapping) and part in tree:
            tree = tree[part]
        elif isinstance(tree, list) and part.isdigit() and int(part) < len(tree):
            tree = tree[int(part)]
        else:
            return _MISSING
    return tree


def param_value(row: Row, spec: str) -> Any:
    """A param of ``row``: ``key`` (in params.yaml) or ``file:key``; ``_MISSING`` if absent."""
    file, _, key = spec.rpartition(":")
    return _lookup(row.params.get(file or "params.yaml"), key)


def metric_value(row: Row, spec: str) -> Any:
    """A metric of ``row``: ``file:key``; ``_MISSING`` if the file or the key is absent."""
    file, _, key = spec.rpartition(":")
    entry = row.metrics.get(file)
    if not entry or "data" not in entry:
        return _MISSING
    return _lookup(entry["data"], key)


def _fmt(v: Any, precision: int) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.{precision}g}"
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def _sort_key(v: Any) -> tuple[int, Any]:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (0, float(v))
    return (1, "" if v is _MISSING else str(v))


def _headers(specs: Sequence[str]) -> list[str]:
    short = [s.rpartition(":")[2].rsplit(".", 1)[-1] for s in specs]
    return [sh if short.count(sh) == 1 else s for sh, s in zip(short, specs)]


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render_table(rows: Sequence[Row], params: Sequence[str], metrics: Sequence[str], *, precision: int = 4,
                 std: bool = False, name_prefix: str = "") -> str:  # fmt: skip
    """A markdown table: one row per experiment (baselines first, then experiments sorted by the
    params' values), a column per param and per metric, then the experiment's state. With
    ``std``, a metric ``k`` with a ``k_std`` beside it reads ``mean ± std``."""
    for spec in metrics:
        if ":" not in spec:
            raise _usage(f"--metric {spec!r} is not FILE:KEY (e.g. metrics/evaluate/gcpo.json:success_rate_nmr)")
    keep = [r for r in rows if r.kind == "baseline" or r.name.startswith(name_prefix)]
    base = [r for r in keep if r.kind == "baseline"]
    exps = sorted((r for r in keep if r.kind == "experiment"),
                  key=lambda r: ([_sort_key(param_value(r, p)) for p in params], r.name))  # fmt: skip
    header = ["experiment", *_headers(params), *_headers(metrics), "state"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for r in [*base, *exps]:
        cells = [f"{r.name} (baseline)" if r.kind == "baseline" else r.name]
        for p in params:
            v = param_value(r, p)
            cells.append("—" if v is _MISSING else _fmt(v, precision))
        for m in metrics:
            if r.state != "done":
                cells.append(r.state)
                continue
            v = metric_value(r, m)
            if v is _MISSING:
                cells.append("not run")
                continue
            text = _fmt(v, precision)
            if std and isinstance(v, (int, float)) and not isinstance(v, bool):
                s = metric_value(r, m + "_std")
                if isinstance(s, (int, float)) and not isinstance(s, bool):
                    text += f" ± {_fmt(s, precision)}"
            cells.append(text)
        cells.append(r.state)
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def flatten_params(tree: Any, prefix: str = "") -> dict[str, Any]:
    """A nested params mapping as dotted keys (an empty mapping stays a leaf)."""
    if isinstance(tree, Mapping) and tree:
        out: dict[str, Any] = {}
        for k, v in tree.items():
            out.update(flatten_params(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: tree}


def changed_params(rows: Sequence[Row], *, name_prefix: str = "") -> list[str]:
    """The params (``key``, ``file:key`` outside params.yaml) whose values differ across the rows
    (the experiments whose name starts with ``name_prefix``, and the baselines), in file order."""
    keep = [r for r in rows if r.kind == "baseline" or r.name.startswith(name_prefix)]
    values: dict[str, set[str]] = {}
    for r in keep:
        for file, data in r.params.items():
            for k, v in flatten_params(data).items():
                spec = k if file == "params.yaml" else f"{file}:{k}"
                values.setdefault(spec, set()).add(json.dumps(v, sort_keys=True))
    for spec in values:  # a key some rows lack differs too
        if sum(param_value(r, spec) is not _MISSING for r in keep) < len(keep):
            values[spec].add("<missing>")
    return [k for k, v in values.items() if len(v) > 1]


COLLECTED_METRICS = re.compile(r"^metrics/(evaluate/[^/]+|refine_demos|pretrain_bc|collect_demos)\.json$")
"""the metrics files ``collect`` keeps of an experiment"""

CURVE_FILES = {"gcpo": "plots/train_gcpo/gcpo/curve.csv",
               "gcpo_no_curriculum": "plots/train_gcpo/gcpo_no_curriculum/curve.csv"}  # fmt: skip
"""the training curves ``collect`` keeps of an experiment (its online evaluations, per variant)"""
CURVE_COLUMNS = {"seed": "seed", "timesteps": "timesteps", "eval_success_rate": "success",
                 "behaviour_goal_difficulty": "difficulty"}  # fmt: skip
"""the columns of a training curve (``curve.csv``) that are kept, and their names in the record"""


def read_curve(text: str) -> dict[str, list[float | int]] | None:
    """A training curve (the ``curve.csv`` of a ``train_gcpo`` variant) as columns (:data:`CURVE_COLUMNS`:
    ``seed`` and ``timesteps`` as integers, the online evaluation's success rate and the behavioural
    goals' difficulty as floats rounded to 6 digits); None when the text lacks a column or a value
    does not parse."""
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None or not set(CURVE_COLUMNS) <= set(reader.fieldnames):
        return None
    out: dict[str, list[float | int]] = {name: [] for name in CURVE_COLUMNS.values()}
    try:
        for row in reader:
            for col, name in CURVE_COLUMNS.items():
                v = row[col]
                out[name].append(int(v) if name in ("seed", "timesteps") else round(float(v), 6))
    except (TypeError, ValueError):
        return None
    return out


def git_curves(git_dir: str | Path, rev: str) -> dict[str, dict[str, list[float | int]]]:
    """The training curves (:data:`CURVE_FILES`) that the commit ``rev`` of the git repository
    ``git_dir`` holds, per variant; those it lacks (or a rev the repository does not have) are
    left out."""
    out = {}
    for variant, path in CURVE_FILES.items():
        p = subprocess.run(["git", "-C", str(git_dir), "show", f"{rev}:{path}"], capture_output=True, text=True,
                           check=False)  # fmt: skip
        curve = read_curve(p.stdout) if p.returncode == 0 else None
        if curve is not None:
            out[variant] = curve
    return out


def _changed(params: Mapping[str, Any], base: Mapping[str, Any]) -> dict[str, Any]:
    """The keys of ``params`` (flattened) whose values differ from ``base``'s, or that ``base`` lacks."""
    return {k: v for k, v in params.items() if k not in base or json.dumps(base[k], sort_keys=True) != json.dumps(v, sort_keys=True)}


def experiment_records(shown: Sequence[Mapping[str, Any]], *, name_prefix: str = "",
                       curves: Callable[[str], Mapping[str, Any]] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """One record per experiment of a ``dvc exp show --json`` document (those whose name starts
    with ``name_prefix``): ``name``, ``rev``, ``baseline`` (the commit it was run from), ``state``,
    ``params`` (params.yaml, flattened to dotted keys), ``changed`` (the params that differ from the
    baseline's), ``metrics`` (:data:`COLLECTED_METRICS` files; empty unless the state is done,
    since DVC reports a failed experiment's baseline files for it) and, with ``curves`` (a rev ->
    its training curves, :func:`git_curves`), ``curves`` of a done experiment. Like the metrics, a
    curve of a variant the experiment did not train is its baseline's (the report tells them apart)."""
    records: list[dict[str, Any]] = []
    for entry in shown:
        if entry.get("rev") == "workspace":
            continue
        rows = collect_rows([entry])
        base = flatten_params(rows[0].params.get("params.yaml") or {}) if rows else {}
        for r in rows[1:]:
            if not r.name.startswith(name_prefix):
                continue
            params = flatten_params(r.params.get("params.yaml") or {})
            metrics = {}
            if r.state == "done":
                metrics = {f: v["data"] for f, v in sorted(r.metrics.items())
                           if COLLECTED_METRICS.match(f) and "data" in v}  # fmt: skip
            record = {"name": r.name, "rev": r.rev, "baseline": rows[0].rev, "state": r.state,
                      "changed": _changed(params, base), "params": params, "metrics": metrics}  # fmt: skip
            if curves is not None and r.state == "done":
                record["curves"] = dict(curves(r.rev))
            records.append(record)
    return records


def merge_records(old: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """``old`` with each finished experiment of ``new`` added, or put in place of the record of
    the same name (a queued, running or failed one has no results to keep). Sorted by name."""
    out = {str(r["name"]): dict(r) for r in old}
    for r in new:
        if r.get("state") == "done":
            out[str(r["name"])] = dict(r)
    return [out[k] for k in sorted(out)]


def read_records(path: Path) -> list[dict[str, Any]]:
    """The records of an experiments file (none when it does not exist); a file that is not one is
    an :class:`ExperimentError` naming it."""
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise _usage(f"{path}: not an experiments file ({e})") from None
    recs = data.get("experiments") if isinstance(data, Mapping) else None
    if not isinstance(recs, list) or not all(isinstance(r, Mapping) and "name" in r for r in recs):
        raise _usage(f"{path}: not an experiments file (no list of named records under 'experiments')")
    return [dict(r) for r in recs]


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


# ---------------------------------------------------------------------------- sharing
def _check_remotes(dvc: Dvc, git_remote: str, dvc_remote: str | None) -> str:
    """The DVC remote to use (``dvc_remote`` or the default one); ExperimentError (status 2) if
    there is none or ``git_remote`` is neither a git remote nor a URL / path."""
    listed = dvc.run(["remote", "list"], check=False).stdout.split()
    names = listed[0::2]
    if dvc_remote is None:
        p = dvc.run(["remote", "default"], check=False)
        dvc_remote = p.stdout.strip() if p.returncode == 0 else ""
        if not dvc_remote:
            raise _usage("no default DVC remote: the experiments' refs would travel without their artifacts "
                         "(dvc remote add -d NAME URL, committed, or --dvc-remote NAME)")  # fmt: skip
    elif dvc_remote not in names:
        raise _usage(f"--dvc-remote {dvc_remote}: no such DVC remote (dvc remote list: {', '.join(names) or 'none'})")
    known = dvc.run(["remote"], check=False, tool="git").stdout.split()
    is_url = "://" in git_remote or git_remote.startswith("git@") or Path(git_remote).exists()
    if git_remote not in known and not is_url:
        raise _usage(f"{git_remote!r} is neither a git remote of this repository ({', '.join(known) or 'none'}) "
                     "nor a git URL or path")  # fmt: skip
    return dvc_remote


def _share_args(args: argparse.Namespace, remote: str) -> list[str]:
    out = [args.git_remote, *args.experiments]
    if args.all:
        out.append("--all-commits")
    return out + ["-r", remote]


# ---------------------------------------------------------------------------- commands
def _cmd_grid(args: argparse.Namespace) -> int:
    axes = parse_sets(args.set)
    if args.jobs is not None and not args.start:
        raise _usage("-j/--jobs runs the queue: give --start too")
    if args.jobs is not None and args.jobs < 1:
        raise _usage(f"-j {args.jobs}: give 1 or more workers")
    if args.poll <= 0 or (args.timeout is not None and args.timeout <= 0):
        raise _usage("--poll and --timeout take a number of seconds > 0")
    cells = grid_cells(axes)
    names: list[str | None] = list(cell_names(args.name_prefix, cells)) if args.name_prefix else [None] * len(cells)
    commands = [queue_command(c, n, args.targets) for c, n in zip(cells, names)]
    if args.dry_run:
        for c in commands:
            print("dvc " + " ".join(c))
        return 0
    dvc = Dvc(args.repo)
    check_keys(axes, dvc.params_keys())
    tasks = wait_for_workers_to_exit(dvc)
    taken = dvc.experiment_names(tasks) & {n for n in names if n}
    if taken:
        raise _usage(f"experiments named {', '.join(sorted(taken))} exist already (dvc exp remove them, or choose "
                     "another --name-prefix)")  # fmt: skip
    idents: list[str] = []
    for i, c in enumerate(commands):
        p = dvc.run(c, check=False)
        out = p.stdout + p.stderr
        m = QUEUED_LINE.search(out)
        if p.returncode != 0 or not m:
            done = f" ({i} queued before it: {', '.join(idents)})" if idents else ""
            raise ExperimentError(f"dvc {' '.join(c)} failed: {_last_error(out)}{done}")
        idents.append(m.group(1))
        print(f"queued {m.group(1)}: {' '.join(f'{k}={v}' for k, v in cells[i])}", flush=True)
    if not args.start:
        print(f"{_count(len(idents))} queued; dvc queue start -j N runs them")
        return 0
    jobs = args.jobs or 1
    dvc.start_queue(jobs)
    statuses = wait_for_queue(dvc, idents, jobs=jobs, poll=args.poll, timeout=args.timeout)
    report_failures(dvc, statuses)
    print(f"{_count(len(idents))} done: {', '.join(idents)}")
    return 0


def _shown(args: argparse.Namespace) -> list[Any]:
    """The ``dvc exp show --json`` document: the saved one of ``--json``, or a fresh one."""
    if args.json:
        try:
            shown = json.loads(Path(args.json).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise _usage(f"--json {args.json}: not a dvc exp show --json output ({e})") from None
    else:
        shown = Dvc(args.repo).exp_show(["--all-commits"] if args.all_commits else [])
    if not isinstance(shown, list):
        raise _usage("the dvc exp show --json output is not a list of commits")
    return shown


def _cmd_table(args: argparse.Namespace) -> int:
    shown = _shown(args)
    rows = collect_rows(shown, baseline=not args.no_baseline)
    params = args.param or changed_params(rows, name_prefix=args.name_prefix)
    text = render_table(rows, params, args.metric, precision=args.precision, std=args.std,
                        name_prefix=args.name_prefix)  # fmt: skip
    print(text, end="")
    if args.out:
        _write(Path(args.out), text)
    return 0


def _cmd_collect(args: argparse.Namespace) -> int:
    out = Path(args.out)
    old = read_records(out)
    shown = _shown(args)
    git_dir = args.curves_from or args.repo
    new = experiment_records(shown, name_prefix=args.name_prefix, curves=lambda rev: git_curves(git_dir, rev))
    merged = merge_records(old, new)
    _write(out, json.dumps({"experiments": merged}, indent=1, sort_keys=True) + "\n")
    states = {}
    for r in new:
        states[r["state"]] = states.get(r["state"], 0) + 1
    summary = ", ".join(f"{n} {s}" for s, n in sorted(states.items())) or "none"
    with_curves = sum(bool(r.get("curves")) for r in new)
    print(f"{out}: {len(merged)} experiments ({len(new)} read: {summary}; training curves of {with_curves})")
    return 0


def _cmd_share(args: argparse.Namespace) -> int:
    dvc = Dvc(args.repo)
    remote = _check_remotes(dvc, args.git_remote, args.dvc_remote)
    verb = args.share
    p = dvc.run(["exp", verb, *_share_args(args, remote)])
    print((p.stdout + p.stderr).strip())
    if verb == "pull":  # then what dvc exp show says of them: the params that differ, the metrics asked for
        rows = collect_rows(dvc.exp_show(["--all-commits"] if args.all else []))
        print(render_table(rows, args.param or changed_params(rows), args.metric, std=args.std), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m gcpo.experiments", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--repo", default=".", help="the DVC repository to work in (default: .)")
    sub = ap.add_subparsers(dest="command", required=True)

    g = sub.add_parser("grid", help="queue the cross product of --set options (dvc exp run --queue)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a params key and its values (repeat per key; file.yaml:key for another params file)")
    g.add_argument("--name-prefix", default="", help="name each experiment PREFIX-<key initial><value>-...")
    g.add_argument("--start", action="store_true",
                   help="run the queue (dvc queue start) and wait until its experiments are done")
    g.add_argument("-j", "--jobs", type=int, default=None, help="queue workers with --start (default 1)")
    g.add_argument("--poll", type=float, default=5.0, help="seconds between dvc queue status polls (default 5)")
    g.add_argument("--timeout", type=float, default=None, help="give up waiting after this many seconds")
    g.add_argument("--dry-run", action="store_true", help="print the dvc exp run commands and queue nothing")
    g.add_argument("targets", nargs="*", help="stages to run (e.g. evaluate@gcpo; default: the whole pipeline)")
    g.set_defaults(func=_cmd_grid)

    t = sub.add_parser("table", help="a markdown table of params and metrics per experiment (dvc exp show --json)")
    t.add_argument("--param", action="append", default=[], metavar="KEY",
                   help="a params key (file:key elsewhere); default: every param that differs across the rows")
    t.add_argument("--metric", action="append", default=[], metavar="FILE:KEY", help="a metric, e.g. "
                   "metrics/evaluate/gcpo.json:success_rate_nmr")  # fmt: skip
    t.add_argument("--std", action="store_true", help="show KEY_std beside a metric KEY as mean ± std")
    t.add_argument("--precision", type=int, default=4, help="significant digits of floats (default 4)")
    t.add_argument("--name-prefix", default="", help="only experiments whose name starts with this")
    t.add_argument("--no-baseline", action="store_true", help="leave out the baseline commit rows")
    t.add_argument("-A", "--all-commits", action="store_true", help="experiments of every commit, not HEAD's only")
    t.add_argument("--json", default=None, metavar="FILE", help="read a saved dvc exp show --json output")
    t.add_argument("--out", default=None, metavar="FILE", help="also write the table to FILE")
    t.set_defaults(func=_cmd_table)

    c = sub.add_parser("collect", help="keep the experiments' params and metrics in a file the repository tracks")
    c.add_argument("--out", default="reports/experiments.json", help="the experiments file (default: reports/experiments.json)")
    c.add_argument("--name-prefix", default="", help="only experiments whose name starts with this")
    c.add_argument("-A", "--all-commits", action="store_true", help="experiments of every commit, not HEAD's only")
    c.add_argument("--json", default=None, metavar="FILE", help="read a saved dvc exp show --json output")
    c.add_argument("--curves-from", default=None, metavar="REPO",
                   help="the git repository holding the experiments' commits, read for their training curves "
                        "(default: --repo; where --json was saved in another clone, that clone)")  # fmt: skip
    c.set_defaults(func=_cmd_collect)

    s = sub.add_parser("share", help="dvc exp push / pull through a shared git remote and DVC remote")
    ss = s.add_subparsers(dest="share", required=True)
    for verb, what in (("push", "push experiments and their cached outputs"),
                       ("pull", "pull experiments and their cached outputs, then show them")):  # fmt: skip
        p = ss.add_parser(verb, help=what)
        p.add_argument("git_remote", help="git remote name or URL")
        p.add_argument("experiments", nargs="*", help="experiment names (default: every experiment of HEAD)")
        p.add_argument("--all", action="store_true", help="every experiment of every commit (dvc -A)")
        p.add_argument("--dvc-remote", default=None, help="DVC remote for the outputs (default: the default one)")
        if verb == "pull":
            p.add_argument("--param", action="append", default=[], metavar="KEY",
                           help="table columns after the pull (default: the params that differ)")
            p.add_argument("--metric", action="append", default=[], metavar="FILE:KEY", help="table columns")
            p.add_argument("--std", action="store_true", help="mean ± std in the table")
        p.set_defaults(func=_cmd_share)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.status
    except subprocess.TimeoutExpired as e:  # pragma: no cover
        print(f"error: {' '.join(map(str, e.cmd))} did not finish in {e.timeout} s", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
