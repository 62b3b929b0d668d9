"""The planner's example script runs as documented (docs/PLANNER.md) and plays Tiger sensibly."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_tiger_example_listens_then_opens_the_door_it_did_not_hear() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "abt_tiger.py"), "--seed", "1"],
                         capture_output=True, text=True, timeout=300, check=True).stdout
    world = re.search(r"the world: tiger-(left|right)", out).group(1)
    moves = re.findall(r"-> (listen|open-left|open-right): (hear-left|hear-right|None)", out)
    assert moves[0][0] == "listen" and moves[-1][0] != "listen"
    heard = [o for a, o in moves if a == "listen"]
    majority = "left" if heard.count("hear-left") > heard.count("hear-right") else "right"
    assert moves[-1][0] == f"open-{'right' if majority == 'left' else 'left'}"
    assert majority == world  # with this seed the listening did not mislead
    assert re.search(r"return \+\d+", out)
