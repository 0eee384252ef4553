"""The benchmarks that read rows run on the rows the docs cite."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_sensing_pairs_reads_the_cited_rows():
    out = subprocess.run([sys.executable, "benchmarks/sensing_pairs.py", "docs/results/realistic_sensing_round6",
                          "docs/results/realistic_sensing_round3/exact"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    tables = [line for line in out.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert len(tables) == 2
    looks, grasps = (int(t.split("|")[1]) for t in tables)
    assert looks > 100 and grasps > 100  # most of 420 episodes pair
