"""The examples of docs/python.md run, and the numbers the guide quotes are what they print
today (so the guide is rechecked whenever the code under it changes)."""

import re
import subprocess
import sys

from conftest import ROOT

EXAMPLES = ROOT / "crates" / "outerloop-py" / "examples"
GUIDE = ROOT / "docs" / "python.md"


def example(name, *args):
    p = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, cwd=ROOT
    )
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_the_fig5_example_prints_what_the_guide_shows():
    out = example("fig5.py").strip()
    guide = GUIDE.read_text()
    block = guide.split("prints (`.venv/bin/python crates/outerloop-py/examples/fig5.py`")[1]
    shown = block.split("```text\n")[1].split("```")[0].strip()
    assert out == shown


def test_the_own_loop_example_replays_the_simulator_exactly():
    assert "largest difference to the simulator: 0.0 rad" in example("own_loop.py")


def test_the_guides_kappa_table_is_what_the_sweep_gives():
    out = example("kappa_sweep.py", "--no-plot")
    measured = {}
    law = None
    for line in out.splitlines():
        m = re.match(r"(\S+): (certified|not certified)", line)
        if m:
            law = m.group(1)
        m = re.match(r"\s+κ̂ = (\S+): RMS\s+(\S+)", line)
        if m:
            v = m.group(2)
            measured[(law, float(m.group(1)))] = "diverged" if v == "—" else v
    table = GUIDE.read_text().split("| κ̂ |")[1].split("\n\n")[0].splitlines()
    kappas = [float(k) for k in table[0].strip(" |").split("|")]
    names = {"eq6": "eq6", "eq6, start-up smoothed": "eq6,smooth", "adaptive+ff": "adaptive+ff"}
    rows = 0
    for row in table[2:]:
        cells = [c.strip() for c in row.strip(" |").split("|")]
        law = names[cells[0]]
        for k, v in zip(kappas, cells[1:]):
            assert measured[(law, k)] == v, (law, k, measured[(law, k)], v)
        rows += 1
    assert rows == 3
    assert "eq6: certified stable for κ̂ in [0.00, 3.08]" in out
