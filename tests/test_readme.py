"""The README's library example runs as written, and the README keeps its promises."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _section(title: str) -> str:
    start = README.index(f"## {title}")
    end = README.find("\n## ", start + 1)
    return README[start : end if end > 0 else None]


def test_library_example_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", _section("Using the library"), flags=re.S)
    assert len(blocks) == 1
    p = subprocess.run([sys.executable, "-c", blocks[0]], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "success_rate_nmr" in p.stdout


def test_the_two_setup_commands_are_the_ones_ci_and_users_run():
    quick = _section("Quickstart")
    assert "pip install -e . && DVC_NO_ANALYTICS=1 dvc repro" in quick
    assert "bash .ci/run" in quick
    assert "pytest -q" in (ROOT / ".ci" / "run").read_text()


def test_readme_cites_nothing_outside_the_repo_and_keeps_no_dated_log():
    assert "../shared" not in README and "REFERENCE.md" not in README
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", README), "dated measurements belong in CHANGELOG.md / benchmarks"


def test_every_stage_is_in_the_stage_table():
    import yaml

    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    table = _section("Stages")
    for name in stages:
        assert f"`{name}" in table, name
