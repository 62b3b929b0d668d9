"""What the HIL checks of this folder share: the command line with ``--config``, the verdict and the exit status.

Not a check itself: the ``check_*.py`` scripts import it from their own folder (the script's folder is first
on ``sys.path``), here and where ``install.sh`` puts them.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from companion.config import ConfigError


def config_parser(doc: str) -> argparse.ArgumentParser:
    """A parser described by the first line of ``doc``, with the required ``--config``."""
    p = argparse.ArgumentParser(description=doc.split("\n")[0])
    p.add_argument("--config", required=True, type=Path, help="companion configuration (TOML)")
    return p


def verdict(problems: list[str]) -> bool:
    """Print the last line, ``PASS`` or ``FAIL: <the problems>``; True when there are none."""
    print("PASS" if not problems else "FAIL: " + "; ".join(problems))
    return not problems


def exit_status(check: Callable[[], bool]) -> int:
    """Run ``check``; the exit status: 0 when it passed, 1 when it failed, 2 for a bad configuration."""
    try:
        ok = check()
    except ConfigError as err:
        print(f"FAIL: {err}")
        return 2
    return 0 if ok else 1
