"""Which episodes a change of the hook changed: two sets of rows of the same condition, paired by
task and seed, compared field by field (timings and the run's id left out).

    python benchmarks/rows_changed.py with-realistic --old OLD_ROWS ... --new NEW_ROWS ...

Each ROWS is an episodes.jsonl file or a folder holding one (a folder that holds none, such as a
round's root of per-task folders, is an error: pass ``ROOT/*/*``). ``--fields`` compares those fields
only (e.g. ``success outcome reason step shift_mm turn_deg``, where a round added fields to the
records). Prints how many episodes pair, how many differ, their transitions (old -> new) and, with ``--mentioning TEXT``, how many of the old
rows mention TEXT (e.g. a reason the change removes) and whether those are the ones that differ.
docs/results.md (seventh round) quotes it. Reads rows only: a second.
"""

from __future__ import annotations

import argparse
import json

from sensing_table import _rows as read_rows  # a file or a folder each; the first listed wins

#: Fields that differ between two runs of the same behaviour.
UNSTABLE = ("seconds", "run")


def rows(paths: list[str], condition: str, fields: list[str] | None = None) -> dict[tuple[str, int], dict]:
    keep = lambda k: k not in UNSTABLE if fields is None else (k in fields or k == "success")  # noqa: E731
    return {(r["task"], r["seed"]): {k: v for k, v in r.items() if keep(k)}
            for r in read_rows(paths) if r["condition"] == condition}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("condition")
    ap.add_argument("--old", nargs="+", required=True)
    ap.add_argument("--new", nargs="+", required=True)
    ap.add_argument("--mentioning", default=None)
    ap.add_argument("--fields", nargs="+", default=None,
                    help="compare these fields only (--mentioning then searches these fields only too)")
    args = ap.parse_args()
    old, new = rows(args.old, args.condition, args.fields), rows(args.new, args.condition, args.fields)
    keys = sorted(set(old) & set(new))
    changed = [k for k in keys if old[k] != new[k]]
    fs = [k for k in changed if not old[k]["success"] and new[k]["success"]]
    sf = [k for k in changed if old[k]["success"] and not new[k]["success"]]
    print(f"{len(keys)} episodes paired, {len(changed)} differ; failure -> success {len(fs)}, success -> failure {len(sf)}")
    for name, ks in (("failure -> success", fs), ("success -> failure", sf)):
        if ks:
            print(f"  {name}: " + ", ".join(f"{t} {s}" for t, s in ks))
    if args.mentioning is not None:
        hit = {k for k in keys if args.mentioning in json.dumps(old[k])}
        print(f"{len(hit)} old rows mention {args.mentioning!r}; the rows that differ are exactly those: {hit == set(changed)}")


if __name__ == "__main__":
    main()
