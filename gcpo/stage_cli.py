"""Shared plumbing of the stage entry points in ``stages/``: argument parsing and the one-line
error contract (a bad parameter: ``error: <key> = <value> ...`` on stderr, exit status 2)."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable

from gcpo.config import ParamsError


def parser(doc: str | None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=(doc or "").split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--params", default="params.yaml", help="the params file")
    return p


def run_stage(main: Callable[[], Any]) -> None:
    """Run a stage's ``main``; parameter errors end it with one line and exit status 2."""
    try:
        main()
    except ParamsError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
