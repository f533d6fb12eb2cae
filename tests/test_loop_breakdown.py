"""benchmarks/loop_breakdown.py times the real loop by inserting timers at anchor lines of the real
sources (controllers/step.py, swarmsim/loop/stepper.py). An edit there that moves an anchor stops
the script with the anchor's text (never a silently wrong figure); this test finds that at once,
from the texts alone (nothing compiled), instead of at the next benchmark run."""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "loop_breakdown.py"
if str(_PATH.parent) not in sys.path:
    sys.path.append(str(_PATH.parent))  # it imports step_cost from beside it, as a script does
_spec = importlib.util.spec_from_file_location("loop_breakdown", _PATH)
breakdown = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(breakdown)


@pytest.mark.parametrize("build", ["timed_step_source", "timed_stepper_source"])
def test_every_anchor_is_in_the_sources_and_the_timed_copy_parses(build):
    src = getattr(breakdown, build)()
    ast.parse(src)
    assert "now(TB)" in src and "ACC[" in src


def test_a_moved_anchor_stops_the_script_with_its_text():
    text = (breakdown.ROOT / "controllers" / "step.py").read_text()
    with pytest.raises(SystemExit, match="found 0 times"):
        breakdown._insert(text.replace("n_reg = st.n_registered[0]", "n_reg = st.n_registered[ 0]"),
                          "n_reg = st.n_registered[0]", "t0 = now(TB)", before=True)
