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


def test_sensing_table_marks_each_task_against_the_bar_and_counts_them():
    out = subprocess.run([sys.executable, "benchmarks/sensing_table.py",
                          *(f"docs/results/realistic_sensing_round6/{d}" for d in ("v1", "v2", "stock")),
                          *(f"docs/results/realistic_sensing_round3/exact/{d}" for d in ("v1", "v2", "stock"))],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| ") and "-v" in line.split("|")[1]]
    assert len(rows) == 14
    for r in rows:  # met exactly when at most one success is lost and 75 % of the exact gain is kept
        n, (without, exact, real), lost = int(r[3]), (float(r[i].strip(" *")) for i in (4, 5, 6)), int(r[8].split("/")[1])
        gain_e, gain_r = round((exact - without) * n / 100), round((real - without) * n / 100)
        assert r[13].strip() == ("met" if lost <= 1 and (gain_e <= 0 or gain_r >= 0.75 * gain_e) else "not met")
    total = next(line for line in out.splitlines() if line.startswith("| all"))
    assert f"{sum(r[13].strip() == 'met' for r in rows)} of 14" in total


def test_rows_changed_pairs_two_rounds_and_finds_the_rows_a_reason_marks():
    old, new = "docs/results/realistic_sensing_round6", "docs/results/realistic_sensing_round7"
    out = subprocess.run([sys.executable, "benchmarks/rows_changed.py", "with-realistic",
                          "--old", *(f"{old}/{d}" for d in ("v1", "v2", "stock")),
                          "--new", *(f"{new}/{d}" for d in ("v1", "v2", "stock")),
                          "--mentioning", "second view keeps"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    first = out.splitlines()[0].split()
    paired, differ = int(first[0]), int(first[3])
    assert paired == 420 and 0 < differ < paired
    assert out.rstrip().endswith("True")  # the rows that differ are the ones a second view had kept
    same = subprocess.run([sys.executable, "benchmarks/rows_changed.py", "with-realistic", "--old", f"{new}/v1",
                           "--new", f"{new}/v1"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert same.startswith("150 episodes paired, 0 differ")


def test_a_folder_without_rows_is_an_error_not_an_empty_pairing():
    """A round's root folder holds its rows one level down (``round12/dev/InsertPeg-v2``): read as
    rows it paired nothing, silently ("0 episodes paired"). Now it is an error naming the folder."""
    out = subprocess.run([sys.executable, "benchmarks/rows_changed.py", "with-realistic",
                          "--old", "docs/results/realistic_sensing_round11", "--new", "docs/results/realistic_sensing_round12"],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode != 0 and "realistic_sensing_round11: no episodes.jsonl there" in out.stderr
    assert "episodes paired" not in out.stdout


def test_known_size_reads_the_cited_rows_and_counts_the_rescaled_frames():
    out = subprocess.run([sys.executable, "benchmarks/known_size.py", "--exact", "docs/results/realistic_sensing_round8/shapes",
                          "--before", "docs/results/realistic_sensing_round9/b",
                          "--after", "docs/results/realistic_sensing_round10/dev_a"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    row = next(line.split("|") for line in out.splitlines() if line.startswith("| SortShape-v2"))
    episodes, rescaled, scale = int(row[2]), int(row[3]), float(row[4])
    assert episodes > 20 and 0 < rescaled <= episodes and 1.0 < scale <= 1.5
    agree = [int(v) for v in row[7].split("->")]
    assert all(0 <= v <= episodes for v in agree)


def test_verdict_features_pairs_the_cited_rows_and_lists_the_changed_verdicts():
    r10 = "docs/results/realistic_sensing_round10/"
    rows = [r10 + f for f in ("set9_a", "set9_b", "set9_a_stock", "set9_b_stock")]
    out = subprocess.run([sys.executable, "benchmarks/verdict_features.py", "--exact", *rows, "--realistic", *rows,
                          "--without", *rows], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert 100 < int(out.split()[0]) <= 140  # grasps judged at the same step, of 140 episodes
    row = next(line.split("|") for line in out.splitlines() if line.startswith("| StackCube-v1"))
    median = float(row[3].split()[0])  # the overlap read on noisy depth: the top's highest points rise
    assert 0.0 < median < 2.0
    assert "- PickCube-v1 9001: too-shallow" in out and "; 0 / 1 / 0" in out


def test_the_eleventh_rounds_changed_rows_are_the_ones_whose_grasp_moment_was_looked_at_again():
    """docs/results.md, eleventh round: of the realistic rows rerun, those that differ from the
    tenth round's are episodes whose grasp moment took more than one frame, and every row that
    records taking more than one frame differs (the only way the change can alter an episode)."""
    import json

    r10, r11 = ROOT / "docs/results/realistic_sensing_round10", ROOT / "docs/results/realistic_sensing_round11"
    fields = ("success", "first_success_step", "outcome", "reason", "step", "shift_mm", "turn_deg", "chosen_grasp",
              "look_again", "grasps")

    def rows(folders):
        out = {}
        for f in folders:
            for line in (f / "episodes.jsonl").read_text().splitlines():
                r = json.loads(line)
                if r["condition"] == "with-realistic":
                    out[(r["task"], r["seed"])] = r
        return out

    old = rows([r10 / f for f in ("set9_a", "set9_b", "set9_a_stock", "set9_b_stock", "heldout_a", "heldout_b")])
    new = rows([r11 / f for f in ("set9_a", "set9_b", "set9_a_stock", "set9_b_stock")] + sorted((r11 / "heldout").iterdir()))
    assert len(set(old) & set(new)) == 340  # seed set 9's 140 and the Table 1 tasks' 200 on seed sets 3-4
    changed = {k for k in set(old) & set(new) if any(old[k].get(f) != new[k].get(f) for f in fields)}
    looked = {k for k, r in new.items() if (r.get("perception") or {}).get("trigger_looks", 1) > 1}
    recorded = {k for k, r in new.items() if r.get("perception") is not None}
    assert looked and looked <= changed and changed & recorded == looked
    assert all(seed == 9004 for _, seed in changed - recorded)  # rows that record nothing: 9004's


def test_sensing_table_judges_the_bar_on_two_noise_draws_together():
    """``--second-draw``: each draw's realistic success and losses, and the bar over both draws'
    episodes (twice the episodes: at most 2 losses in 60, 75 % of twice the exact gain)."""
    r12, c12 = "docs/results/realistic_sensing_round12/dev", "docs/results/realistic_sensing_round12_seed1/round12_code"
    out = subprocess.run([sys.executable, "benchmarks/sensing_table.py", f"{r12}/InsertPeg-v2", f"{r12}/PegInsertionSide-v1",
                          "docs/results/realistic_sensing_round8/rings", "docs/results/realistic_sensing_round3/exact/v2",
                          "docs/results/realistic_sensing_round3/exact/stock",
                          "--second-draw", f"{c12}/s0", f"{c12}/peg_s0"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    first, second = out.split("Two draws")
    rows = [line.split("|") for line in second.splitlines() if line.startswith("| ") and "-v" in line.split("|")[1]]
    assert [r[1].strip() for r in rows] == ["InsertPeg-v2", "PegInsertionSide-v1"]
    single = {line.split("|")[1].strip(): line.split("|") for line in first.splitlines() if line.startswith("| ")}
    for r in rows:
        n, (l0, l1), both = int(r[3]), (int(v) for v in r[6].split("/")), int(r[9])
        assert n == 30 and both == l0 + l1
        assert l0 == int(single[r[1].strip()][8].split("/")[1])  # draw 0 is the first table's realistic rows
        kept = float(r[8].strip(" *"))
        assert r[10].strip() == ("met" if both <= 2 and kept >= 0.75 else "not met")
