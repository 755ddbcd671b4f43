"""A benchmark prints and keeps one record with its machine (benchmarks/record.py); the records render
as one page (benchmarks/render.py). The benchmarks are scripts: they run here as commands."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip


def test_a_benchmark_prints_and_writes_its_record_with_the_machine(tmp_path):
    p = _script("reset_leaks.py", "--resets", "3", "--results-dir", str(tmp_path))
    assert p.returncode == 0, p.stderr
    printed = json.loads(p.stdout)
    written = json.loads((tmp_path / "reset_leaks.json").read_text())
    assert printed == written
    assert written["benchmark"] == "reset_leaks"
    assert written["command"] == f"python benchmarks/reset_leaks.py --resets 3 --results-dir {tmp_path}"
    assert written["result"]["resets"] == 3 and "fd_growth" in written["result"]
    m = written["machine"]
    assert m["cores"] >= 1 and m["cpu"] and m["python"] and m["versions"]["jsbsim"] and m["versions"]["torch"]
    assert "torch_cpu_capability" in m["cpu_isa"]
    assert len(written["git"]["commit"]) == 40 and written["date"].endswith("+00:00")
    assert list(tmp_path.iterdir()) == [tmp_path / "reset_leaks.json"]  # no temporary left


def _record(name: str, result: dict) -> dict:
    return {
        "benchmark": name, "date": "2026-12-15T10:00:00+00:00", "command": f"python benchmarks/{name}.py",
        "git": {"commit": "0123456789abcdef" * 2 + "01234567", "dirty": True},
        "machine": {"cpu": "Test CPU", "cores": 2, "usable_cores": 2, "memory_gib": 7.8,
                    "load_average_1_5_15": [1.0, 1.5, 2.0], "os": "Linux", "python": "3.11.0",
                    "versions": {"torch": "2.13.0", "jsbsim": "1.3.3", "imitation": None},
                    "cpu_isa": {"torch_cpu_capability": "AVX2"}},
        "result": result,
    }  # fmt: skip


def test_records_render_as_one_page_and_check_says_when_it_is_stale(tmp_path):
    results, page = tmp_path / "results", tmp_path / "benchmarks.md"
    results.mkdir()
    (results / "b_speed.json").write_text(json.dumps(_record("b_speed", {
        "rate_per_s": 12345.678, "ratio": 0.87654, "ok": True, "runs": [1, 2],
        "cases": {"classic:easy": {"success_rate": 0.5, "reasons": {"success": 3}}},
        "curve": [{"steps": 0, "success": 0.1}, {"steps": 10, "success": 0.2}],
    })))  # fmt: skip
    (results / "a_leaks.json").write_text(json.dumps(_record("a_leaks", {"fd_growth": 0})))
    args = ("--results-dir", str(results), "--out", str(page))
    p = _script("render.py", *args)
    assert p.returncode == 0, p.stderr
    text = page.read_text()
    assert text.index("## a_leaks") < text.index("## b_speed")  # name order
    for row in ("| rate_per_s | 12,346 |", "| ratio | 0.8765 |", "| ok | true |", "| runs | 1, 2 |",
                "| cases.classic:easy.success_rate | 0.5 |", "| cases.classic:easy.reasons.success | 3 |",
                "| curve[1].success | 0.2 |", "| fd_growth | 0 |"):  # fmt: skip
        assert row in text, row
    assert "`python benchmarks/b_speed.py`, 2026-12-15T10:00:00+00:00, commit 0123456789 + uncommitted changes" in text
    assert "Machine: Test CPU, 2 cores (2 usable); 7.8 GiB; load 1.0/1.5/2.0 at the end; Linux; Python 3.11.0; " \
           "torch 2.13.0, jsbsim 1.3.3; torch computes with AVX2" in text  # fmt: skip
    assert _script("render.py", *args, "--check").returncode == 0
    assert _script("render.py", *args).returncode == 0 and page.read_text() == text  # same bytes again
    (results / "a_leaks.json").write_text(json.dumps(_record("a_leaks", {"fd_growth": 2})))
    stale = _script("render.py", *args, "--check")
    assert stale.returncode == 1 and "out of date" in stale.stderr


def test_the_page_in_the_repo_is_the_one_the_records_give():
    p = _script("render.py", "--check")
    assert p.returncode == 0, p.stderr
