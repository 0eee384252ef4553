"""Export a training checkpoint as shipped weights: the policy, its normaliser and config only
(no optimiser, scheduler or RNG states), with a provenance file beside it.

    python -m ms_graspcorrect.training.export --checkpoint runs/gcbc/checkpoint.pt \
        --out ms_graspcorrect/weights/gcbc_cpu.pt --command "ms-graspcorrect-train-gcbc ..." --eval runs/gcbc/eval.json

The provenance (``<out>.json``) records the training command, the data files and their pair
counts, the git revision the run came from (``run.json``), the steps and the held-out errors.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import torch

from .trainer import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, read_checkpoint


def export(checkpoint: Path, out: Path, command: str = "", eval_json: Path | None = None) -> dict:
    state = read_checkpoint(checkpoint)
    run_json = Path(checkpoint).with_name("run.json")
    extra = state.get("extra", {})
    prov = dict(source=str(checkpoint), step=int(state["step"]), command=command,
                run=json.loads(run_json.read_text()) if run_json.is_file() else None,
                training_seeds={t: len(s) for t, s in extra.get("train_seeds", {}).items()},
                files=extra.get("files"), eval=json.loads(Path(eval_json).read_text())["tasks"] if eval_json else None)
    slim = dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, config=state["config"], model=state["model"],
                step=state["step"], optimizer=None, scheduler=None, extra=dict(provenance=prov))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for path, write in ((out, lambda p: torch.save(slim, p)),
                        (out.with_suffix(".json"), lambda p: p.write_text(json.dumps(prov, indent=1) + "\n"))):
        tmp = path.with_name(f".{path.name}.tmp")
        write(tmp)
        os.replace(tmp, path)
    return prov


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--command", default="", help="the training command, recorded as given")
    ap.add_argument("--eval", type=Path, default=None, help="the run's eval.json (held-out errors), recorded")
    args = ap.parse_args(argv)
    export(args.checkpoint, args.out, args.command, args.eval)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB) and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
