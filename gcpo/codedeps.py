"""Which ``gcpo`` source files a stage script executes: its import closure, by reading the code.

:func:`import_closure` parses a script (or a module) with :mod:`ast` and follows, transitively,
every import of a module of the analysed packages (``gcpo`` by default), wherever it is written:
at module level, inside functions, methods and classes, under ``if``/``try``. It understands

- ``import gcpo.x.y`` (also ``import gcpo.x.y as z``),
- ``from gcpo.x import y``: ``y`` is followed when it is a submodule, and is otherwise a name
  defined by ``gcpo/x`` (``gcpo/x.py`` or ``gcpo/x/__init__.py``, which is included either way),
- ``from gcpo import pipeline as pl``,
- relative imports inside a package (``from .x import y``, ``from . import z``, ``from ..x import y``),
- ``importlib.import_module("gcpo.x")`` / ``__import__("gcpo.x")`` with a literal name,

and adds every package ``__init__.py`` on the way: importing ``gcpo.a.b`` runs
``gcpo/__init__.py`` and ``gcpo/a/__init__.py`` before ``gcpo/a/b.py``. The script itself is part
of its closure. Nothing is imported: the analysed code never runs (no torch, no JSBSim), so this is
cheap (a few tens of milliseconds for the whole package) and works on a broken environment.

:func:`module_imports` gives the same imports one by one, ``(line, module it names)``, for
:mod:`gcpo.layers`, which checks each against the layer map.

The walk is deliberately conservative: an import inside a function counts even if the stage never
calls that function (which functions run is not decidable from the source), so the closure is a
superset of what a run executes. The only imports skipped are those under ``if TYPE_CHECKING:``,
which never execute.

:func:`stage_closures` reads ``dvc.yaml``, finds the script each stage's ``cmd`` runs
(``python stages/X.py ...`` or ``python -m pkg.mod ...``; ``foreach`` / ``matrix`` stages expand to
``name@key``) and returns each stage's closure. ``python -m gcpo.codedeps`` compares them with the
declared ``deps``.

Files, and folders only when entirely in the closure
-----------------------------------------------------
The code deps in ``dvc.yaml`` are the closure, verbatim, except that a folder every file of which
is in the closure is written as the folder (``gcpo/envs``, ``gcpo/rl``): that is the same set of
files today and keeps ``dvc.yaml`` readable. A folder that is only partly in a closure is always
listed file by file (``gcpo/demos/rollout.py``, ...): a folder dep covers every file in it, so it
would re-run the stage for an edit that cannot change its result (DVC re-runs a stage when any
file of a folder dep changes). :func:`compact_deps` makes that choice. The checker accepts any mix
of files and folders: a file dep covers that file, a folder dep every file under it; the files of
a folder dep that are not in the closure (a module added to ``gcpo/rl`` that the stage does not
import, say) are reported as over-declared, and ``--write`` turns the folder back into a list.

A folder dep hashes everything in the folder, ``__pycache__`` included: this works because the
project runs with ``PYTHONDONTWRITEBYTECODE=1`` (no bytecode is written next to the sources);
``__pycache__/`` in ``.dvcignore`` would make that independent of the environment.

CLI::

    python -m gcpo.codedeps              # per stage: missing / over-declared code deps; exit 1 if any missing
    python -m gcpo.codedeps --yaml       # each stage's deps: block (data deps + closure), to paste
    python -m gcpo.codedeps --write      # rewrite the code deps of every stage in dvc.yaml in place
    python -m gcpo.codedeps --closure    # per stage, the bare closure
    python -m gcpo.codedeps --script stages/evaluate.py   # the closure of one script or module
    python -m gcpo.codedeps --strict     # exit 1 on over-declared code deps too

Only :func:`stage_closures` and the CLI need PyYAML (a dependency of the project and of DVC), for
reading ``dvc.yaml``; :func:`import_closure` uses the standard library only.
"""

from __future__ import annotations

import argparse
import ast
import itertools
import re
import shlex
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

__all__ = [
    "DEFAULT_PACKAGES",
    "StageReport",
    "check_stages",
    "compact_deps",
    "covers",
    "import_closure",
    "is_code_dep",
    "module_files",
    "module_imports",
    "rewrite_deps",
    "stage_closures",
    "stage_scripts",
]

DEFAULT_PACKAGES: tuple[str, ...] = ("gcpo",)
"""top-level packages whose files are followed (imports of anything else are ignored)"""

_DOTTED = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


# ---------------------------------------------------------------------------- module resolution
def _rel(path: Path, root: Path) -> str:
    try:
        return path.resolve().relative_to(root).as_posix()
    except ValueError:
        return path.resolve().as_posix()


def module_files(name: str, root: Path) -> tuple[list[Path], bool]:
    """The files that ``import name`` runs, in order, and whether ``name`` itself is a module.

    Each package on the way contributes its ``__init__.py`` (a folder without one is a namespace
    package and contributes nothing); the last part contributes ``x.py`` or ``x/__init__.py``.
    Resolution stops at the first part that is neither (``gcpo.envs.get_goal_space`` is the
    package ``gcpo.envs`` and a name in it): the flag is then False.
    """
    files: list[Path] = []
    here = Path(root)
    parts = name.split(".")
    for i, part in enumerate(parts):
        pkg, mod = here / part, here / f"{part}.py"
        if pkg.is_dir() and (pkg / "__init__.py").is_file():
            files.append(pkg / "__init__.py")
            here = pkg
        elif mod.is_file():
            files.append(mod)
            return files, i == len(parts) - 1
        elif pkg.is_dir():  # namespace package
            here = pkg
        else:
            return files, False
    return files, True


def _module_name(path: Path, root: Path, packages: Sequence[str]) -> tuple[str | None, bool]:
    """(dotted module name, is a package) of a file under one of ``packages``; (None, False) if not."""
    try:
        parts = list(path.resolve().relative_to(root).with_suffix("").parts)
    except ValueError:
        return None, False
    if not parts or parts[0] not in packages:
        return None, False
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join(parts), is_pkg


# ---------------------------------------------------------------------------- import collection
def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


class _Imports(ast.NodeVisitor):
    """Every import of a module: ``(level, module, names, line)`` (names is None for ``import x``)."""

    def __init__(self) -> None:
        self.found: list[tuple[int, str, tuple[str, ...] | None, int]] = []

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):  # never executed; its ``else`` is
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.found.append((0, alias.name, None, node.lineno))

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        self.found.append((node.level or 0, node.module or "", tuple(a.name for a in node.names), node.lineno))

    def visit_Call(self, node: ast.Call) -> None:
        f = node.func
        fname = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
        if fname in ("import_module", "__import__") and node.args:
            arg = node.args[0]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and _DOTTED.match(arg.value):
                self.found.append((0, arg.value, None, node.lineno))
        self.generic_visit(node)


def _imports_of(path: Path) -> list[tuple[int, str, tuple[str, ...] | None, int]]:
    source = path.read_bytes()
    try:
        tree = ast.parse(source, filename=str(path))
    except SyntaxError as exc:
        raise SyntaxError(f"cannot analyse the imports of {path}: {exc}") from exc
    v = _Imports()
    v.visit(tree)
    return v.found


def _absolute(level: int, module: str, own: str | None, own_is_pkg: bool) -> str | None:
    """The absolute name of ``from <level dots><module> import ...`` written in module ``own``
    (None: a relative import outside a package, or above its top, which cannot run)."""
    if not level:
        return module
    if own is None:
        return None
    base = own.split(".") if own_is_pkg else own.split(".")[:-1]
    if level - 1 > len(base) - 1:
        return None
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def module_imports(
    path: Path | str, root: Path | str, *, packages: Sequence[str] = DEFAULT_PACKAGES
) -> list[tuple[int, str]]:
    """``(line, module)`` for every module of ``packages`` that an import written in ``path`` names.

    The named module, not its parents: ``import gcpo.x.y`` and ``from gcpo.x import y`` (``y`` a
    submodule) name ``gcpo.x.y``; ``from gcpo.x import name`` (not a submodule) names ``gcpo.x``.
    Relative imports are made absolute; imports anywhere in the file count (module level, functions,
    ``try``), those under ``if TYPE_CHECKING:`` do not, as in :func:`import_closure`.
    """
    root = Path(root).resolve()
    path = Path(path) if Path(path).is_absolute() else root / path
    own, own_is_pkg = _module_name(path, root, packages)
    out: list[tuple[int, str]] = []
    for level, module, names, line in _imports_of(path):
        module = _absolute(level, module, own, own_is_pkg)
        if not module or module.split(".")[0] not in packages:
            continue
        subs = [f"{module}.{n}" for n in names or () if n != "*" and module_files(f"{module}.{n}", root)[1]]
        if names is None or len(subs) < len(names):  # ``import m``, or a name (or *) defined by m
            out.append((line, module))
        out.extend((line, s) for s in subs)
    return out


def _targets(
    path: Path, root: Path, packages: Sequence[str]
) -> Iterable[Path]:
    """The analysed files that the imports written in ``path`` run."""
    own, own_is_pkg = _module_name(path, root, packages)
    for level, module, names, _ in _imports_of(path):
        module = _absolute(level, module, own, own_is_pkg)
        if not module or module.split(".")[0] not in packages:
            continue
        files, is_module = module_files(module, root)
        yield from files
        if names and is_module:
            for n in names:
                if n != "*":
                    sub, sub_is_module = module_files(f"{module}.{n}", root)
                    if sub_is_module:
                        yield from sub


def import_closure(
    script: Path | str, root: Path | str, *, packages: Sequence[str] = DEFAULT_PACKAGES
) -> list[str]:
    """Sorted repo-relative paths (POSIX) of every file of ``packages`` that ``script`` executes.

    ``script`` is a file (absolute, or relative to ``root``) or a dotted module name
    (``"gcpo.demos.collect"``). The script itself is included; a file inside one of the packages,
    or a module name, also brings the ``__init__.py`` of its packages (that is how it is imported).
    """
    root = Path(root).resolve()
    if isinstance(script, str) and not script.endswith(".py") and _DOTTED.match(script):
        start, ok = module_files(script, root)
        if not ok or not start:
            raise FileNotFoundError(f"module {script!r} is not a file under {root}")
    else:
        p = Path(script)
        p = p if p.is_absolute() else root / p
        if not p.is_file():
            raise FileNotFoundError(f"{p} does not exist")
        own, _ = _module_name(p, root, packages)
        start = module_files(own, root)[0] if own else [p]
        if p.resolve() not in {s.resolve() for s in start}:
            start.append(p)
    seen: dict[Path, None] = {}
    todo = [s.resolve() for s in start]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen[f] = None
        todo.extend(t.resolve() for t in _targets(f, root, packages) if t.resolve() not in seen)
    return sorted(_rel(f, root) for f in seen)


# ---------------------------------------------------------------------------- dvc.yaml
def _load_yaml(path: Path) -> Any:
    import yaml  # only reading dvc.yaml needs it

    with open(path) as fh:
        return yaml.safe_load(fh)


def _expand(name: str, stage: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any], dict[str, Any]]]:
    """``(name, definition, template context)`` of each stage a dvc.yaml entry defines."""
    if "foreach" in stage:
        items = stage["foreach"]
        do = stage.get("do", {})
        if isinstance(items, Mapping):
            pairs = [(str(k), {"key": k, "item": v}) for k, v in items.items()]
        elif isinstance(items, list):
            pairs = [
                (str(i) if isinstance(v, (Mapping, list)) else str(v), {"key": i, "item": v})
                for i, v in enumerate(items)
            ]
        else:  # a ${var} reference: cannot be expanded without DVC's resolver
            pairs = [(str(items), {})]
        return [(f"{name}@{k}", do, ctx) for k, ctx in pairs]
    if "matrix" in stage:
        axes = stage["matrix"]
        keys = list(axes)
        out = []
        for combo in itertools.product(*(axes[k] if isinstance(axes[k], list) else [axes[k]] for k in keys)):
            ctx = {"item": dict(zip(keys, combo))}
            out.append((f"{name}@" + "-".join(str(c) for c in combo), stage, ctx))
        return out
    return [(name, stage, {})]


_TEMPLATE = re.compile(r"\$\{\s*([A-Za-z_][\w.]*)\s*\}")


def _substitute(text: str, ctx: Mapping[str, Any]) -> str:
    def one(m: re.Match) -> str:
        parts = m.group(1).split(".")
        value: Any = ctx
        for p in parts:
            if isinstance(value, Mapping) and p in value:
                value = value[p]
            else:
                return m.group(0)  # a ${var} this checker does not know: left as written
        return str(value)

    return _TEMPLATE.sub(one, text)


def _cmd_scripts(cmd: str | Sequence[str]) -> list[str]:
    """The python scripts (``.py`` paths) and modules (``-m`` names) a stage's cmd runs."""
    cmds = [cmd] if isinstance(cmd, str) else list(cmd)
    out: list[str] = []
    for c in cmds:
        for part in re.split(r"&&|\|\||;|\|", c):
            try:
                tokens = shlex.split(part)
            except ValueError:
                tokens = part.split()
            for i, t in enumerate(tokens):
                if Path(t).name.startswith("python") and i + 1 < len(tokens):
                    rest = [x for x in tokens[i + 1 :]]
                    while rest and rest[0].startswith("-") and rest[0] != "-m":
                        rest.pop(0)
                    if len(rest) >= 2 and rest[0] == "-m":
                        out.append(rest[1])
                    elif rest and rest[0].endswith(".py"):
                        out.append(rest[0])
                    break
    return out


def stage_scripts(dvc_yaml: Path | str) -> dict[str, dict[str, Any]]:
    """Per stage (``foreach`` expanded): ``{"scripts", "deps", "raw_deps"}``: the scripts its cmd runs,
    its deps with ``${key}`` / ``${item...}`` filled in, and its deps as written."""
    doc = _load_yaml(Path(dvc_yaml)) or {}
    out: dict[str, dict[str, Any]] = {}
    for name, stage in (doc.get("stages") or {}).items():
        for sname, definition, ctx in _expand(name, stage):
            cmd = definition.get("cmd", "")
            cmd = _substitute(cmd, ctx) if isinstance(cmd, str) else [_substitute(c, ctx) for c in cmd]
            raw = [str(next(iter(d)) if isinstance(d, Mapping) else d) for d in definition.get("deps") or []]
            deps = [_substitute(d, ctx) for d in raw]
            out[sname] = {"scripts": _cmd_scripts(cmd), "deps": deps, "raw_deps": raw}
    return out


def stage_closures(
    dvc_yaml: Path | str, root: Path | str | None = None, *, packages: Sequence[str] = DEFAULT_PACKAGES
) -> dict[str, list[str]]:
    """Per stage of ``dvc_yaml`` (``name@key`` for ``foreach``), the closure of what its cmd runs."""
    dvc_yaml = Path(dvc_yaml)
    root = Path(root) if root is not None else dvc_yaml.resolve().parent
    cache: dict[str, list[str]] = {}
    out = {}
    for name, info in stage_scripts(dvc_yaml).items():
        files: set[str] = set()
        for s in info["scripts"]:
            if s not in cache:
                cache[s] = import_closure(s, root, packages=packages)
            files.update(cache[s])
        out[name] = sorted(files)
    return out


# ---------------------------------------------------------------------------- checking deps
def is_code_dep(dep: str, code_roots: Iterable[str] = DEFAULT_PACKAGES) -> bool:
    """A dep that is source code: a ``.py`` file, or anything under one of ``code_roots``
    (the analysed packages and the folders of the stage scripts)."""
    d = dep.strip().strip("/")
    return d.endswith(".py") or d.split("/")[0] in set(code_roots)


def covers(dep: str, file: str) -> bool:
    """A file dep covers that file; a folder dep covers every file under it."""
    d = dep.strip().rstrip("/")
    return file == d or file.startswith(d + "/")


def _files_under(rel: str, root: Path) -> list[str]:
    """What DVC hashes for a dep: the file, or every file under the folder (``__pycache__`` aside)."""
    p = root / rel
    if not p.is_dir():
        return [rel.rstrip("/")]
    return sorted(
        _rel(f, root) for f in p.rglob("*") if f.is_file() and "__pycache__" not in f.relative_to(p).parts
    )


def compact_deps(closure: Iterable[str], root: Path | str) -> list[str]:
    """The closure as deps: a folder every file of which is in the closure becomes the folder.

    The outermost such folder wins (``gcpo/x`` rather than ``gcpo/x/y``); the repository root is
    never a dep. The result is sorted, and covers exactly the closure.
    """
    root = Path(root).resolve()
    files = set(closure)
    dirs = sorted({str(Path(f).parents[i].as_posix()) for f in files for i in range(len(Path(f).parts) - 1)},
                  key=lambda d: (d.count("/"), d))  # fmt: skip
    out = set(files)
    done: list[str] = []
    for d in dirs:
        if d in (".", "") or any(covers(x, d) for x in done):
            continue
        under = _files_under(d, root)
        if under and all(f in files for f in under):
            out = {x for x in out if not covers(d, x)} | {d}
            done.append(d)
    return sorted(out)


class StageReport(dict):
    """A stage's ``closure``, ``scripts``, ``code_deps``, ``data_deps`` (``raw_data_deps``: as written,
    before ``${...}`` substitution), ``missing`` (closure files no dep covers), ``extra`` (files a
    code dep covers that are not in the closure) and ``suggested`` (:func:`compact_deps` of the
    closure)."""


def check_stages(
    dvc_yaml: Path | str, root: Path | str | None = None, *, packages: Sequence[str] = DEFAULT_PACKAGES
) -> dict[str, StageReport]:
    """Per stage of ``dvc_yaml``: its closure against its declared code deps (see :class:`StageReport`)."""
    dvc_yaml = Path(dvc_yaml)
    root = (Path(root) if root is not None else dvc_yaml.resolve().parent).resolve()
    scripts = stage_scripts(dvc_yaml)
    closures = stage_closures(dvc_yaml, root, packages=packages)
    out = {}
    for name, info in scripts.items():
        closure = closures[name]
        code_roots = set(packages) | {Path(s).parts[0] for s in info["scripts"] if s.endswith(".py")}
        code = [d for d in info["deps"] if is_code_dep(d, code_roots)]
        data = [d for d in info["deps"] if not is_code_dep(d, code_roots)]
        missing = [f for f in closure if not any(covers(d, f) for d in code)]
        extra = sorted({f for d in code for f in _files_under(d, root) if f not in closure})
        out[name] = StageReport(
            closure=closure, scripts=info["scripts"], code_deps=code, data_deps=data, missing=missing,
            extra=extra, suggested=compact_deps(closure, root),
            raw_data_deps=[d for d in info["raw_deps"] if not is_code_dep(d, code_roots)],
        )  # fmt: skip
    return out


def _ordered(report: Mapping[str, Any]) -> list[str]:
    """The code deps to declare: the stage's script(s) first, then the rest of the closure."""
    first = [s for s in report["scripts"] if s in report["suggested"]]
    return first + [d for d in report["suggested"] if d not in first]


def _by_entry(reports: Mapping[str, StageReport]) -> dict[str, list[str]]:
    """Code deps per dvc.yaml entry (``foreach`` keys share one ``do:`` block, hence one list)."""
    out: dict[str, list[str]] = {}
    for name, r in reports.items():
        base = name.split("@")[0]
        deps = _ordered(r)
        if base in out and out[base] != deps:
            # keys of one foreach run the same cmd template; if they ever differ, declare the union
            deps = sorted(set(out[base]) | set(deps), key=lambda d: (d not in r["scripts"], d))
        out[base] = deps
    return out


# ---------------------------------------------------------------------------- rewriting dvc.yaml
_ITEM = re.compile(r"^(\s*)-\s+(.*?)\s*(#.*)?$")


def rewrite_deps(text: str, code_deps: Mapping[str, Sequence[str]], code_roots: Iterable[str]) -> str:
    """``dvc.yaml``'s text with the code items of each listed stage's ``deps:`` replaced.

    Only the items of ``deps:`` that :func:`is_code_dep` calls code are touched: data deps keep their
    lines (and order), first; the new code deps follow at the same indentation. Everything else
    (comments, params, outs, blank lines) is left byte for byte.
    """
    code_roots = set(code_roots)
    lines = text.splitlines(keepends=True)
    out: list[str] = []
    stage: str | None = None
    in_stages = False
    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        indent = len(line) - len(line.lstrip(" "))
        if stripped and not stripped.startswith("#"):
            if indent == 0:
                in_stages = stripped.startswith("stages:")
                stage = None
            elif in_stages and indent == 2 and stripped.split("#", 1)[0].rstrip().endswith(":"):
                stage = stripped.split("#", 1)[0].rstrip()[:-1].strip()  # "name:", or "name:  # a comment"
        if stage in code_deps and stripped == "deps:":
            out.append(line)
            i += 1
            items: list[tuple[str, str]] = []  # (line, value)
            item_indent = None
            while i < len(lines):
                m = _ITEM.match(lines[i].rstrip("\n"))
                if not m or (item_indent is not None and len(m.group(1)) != item_indent):
                    break
                if len(m.group(1)) < indent:
                    break
                item_indent = len(m.group(1))
                items.append((lines[i], m.group(2)))
                i += 1
            if item_indent is None:
                item_indent = indent + 2
            newline = "\n" if not items else items[0][0][len(items[0][0].rstrip("\r\n")) :] or "\n"
            out.extend(ln for ln, v in items if not is_code_dep(v, code_roots))
            out.extend(f"{' ' * item_indent}- {d}{newline}" for d in code_deps[stage])
            continue
        out.append(line)
        i += 1
    return "".join(out)


# ---------------------------------------------------------------------------- CLI
def _yaml_list(items: Iterable[str], indent: int) -> str:
    pad = " " * indent
    return "\n".join(f"{pad}- {x}" for x in items)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gcpo.codedeps",
        description="Compare each dvc.yaml stage's code deps with the import closure of its script.",
    )
    ap.add_argument("--dvc-yaml", default="dvc.yaml", help="pipeline file (default: ./dvc.yaml)")
    ap.add_argument("--root", default=None, help="repository root (default: the folder of dvc.yaml)")
    ap.add_argument("--yaml", action="store_true", help="print each stage's deps: block, ready to paste")
    ap.add_argument("--write", action="store_true", help="rewrite the code deps in dvc.yaml in place")
    ap.add_argument("--closure", action="store_true", help="print only each stage's closure (one file a line)")
    ap.add_argument("--script", default=None, help="print the closure of one script or module and exit")
    ap.add_argument("--strict", action="store_true", help="exit 1 on over-declared code deps too")
    args = ap.parse_args(argv)
    dvc_yaml = Path(args.dvc_yaml)
    root = Path(args.root) if args.root else dvc_yaml.resolve().parent

    if args.script:
        print(_yaml_list(import_closure(args.script, root), 0))
        return 0

    reports = check_stages(dvc_yaml, root)
    if args.closure:
        for name, r in reports.items():
            print(f"{name}:\n{_yaml_list(r['closure'], 2)}")
        return 0
    entries = _by_entry(reports)
    if args.write:
        roots = set(DEFAULT_PACKAGES) | {Path(s).parts[0] for r in reports.values() for s in r["scripts"]}
        text = dvc_yaml.read_text()
        new = rewrite_deps(text, entries, roots)
        if new != text:
            tmp = dvc_yaml.with_name(dvc_yaml.name + ".tmp")
            tmp.write_text(new)
            tmp.replace(dvc_yaml)
            print(f"rewrote the code deps of {dvc_yaml}")
        else:
            print(f"{dvc_yaml}: code deps already equal to the closures")
        reports = check_stages(dvc_yaml, root)
        bad = [n for n, r in reports.items() if r["missing"] or r["extra"]]
        if bad:  # pragma: no cover (a deps: layout rewrite_deps does not understand)
            print(f"still differing after the rewrite: {', '.join(bad)}; edit these by hand (--yaml)")
            return 1
        return 0
    if args.yaml:
        for name, deps in entries.items():
            data = next(r["raw_data_deps"] for n, r in reports.items() if n.split("@")[0] == name)
            foreach = any("@" in n for n in reports if n.split("@")[0] == name)
            ind = 6 if foreach else 4
            head = f"  {name}:" + ("  # (under do:)" if foreach else "")
            print(f"{head}\n{' ' * ind}deps:\n{_yaml_list(data + deps, ind + 2)}")
        return 0

    n_missing = n_extra = 0
    for name, r in reports.items():
        status = "ok"
        if r["missing"]:
            status = f"MISSING {len(r['missing'])}" + (f", over-declares {len(r['extra'])}" if r["extra"] else "")
        elif r["extra"]:
            status = f"over-declares {len(r['extra'])}"
        print(f"{name}: {status}  ({len(r['closure'])} files; runs {' '.join(r['scripts']) or '-'})")
        if r["missing"]:
            print("  missing:")
            print(_yaml_list(r["missing"], 4))
        if r["extra"]:
            print("  over-declared (in a dep, not in the closure):")
            print(_yaml_list(r["extra"], 4))
        n_missing += len(r["missing"])
        n_extra += len(r["extra"])
    if n_missing or n_extra:
        print(
            f"\n{n_missing} missing, {n_extra} over-declared: `python -m gcpo.codedeps --write` rewrites the deps, "
            "`--yaml` prints them to paste"
        )
    return 1 if n_missing or (args.strict and n_extra) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
