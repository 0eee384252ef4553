"""Where a re-grasp leaves InsertPeg-v2's ring in the hand, against where the expert's plan has it
(the ring's hole clears the spoke by 1.8 mm a side, and the expert places it open-loop from the
grasp it believes: the reference grasp on the ring as it lay at reset).

    .venv/bin/python benchmarks/ring_in_hand.py --condition with --seeds 0-9 1000-1009
    .venv/bin/python benchmarks/ring_in_hand.py --condition oracle --seeds 0-9 1000-1009

Prints a row per episode: the hook's outcome, the ring's centre in the hand minus where the plan
has it (mm, along the wall (TCP x), across it (TCP y, the closing axis), depth (TCP z)), its yaw
error (deg, modulo its 90 deg symmetry) three steps after the correction's jaws closed (twelve
after a kept grasp's close), how far the hand then is above the correction's target (mm: a hand
held over :data:`HELD_HIGH_MM` above it was stopped on the way down by a finger on the ring), and
the success; then how many re-grasps hold the ring within 2.5 mm in the hand's plane, how many
episodes succeed, and the successes of the re-grasps held high against those at their target. docs/results.md (InsertPeg-v2) and docs/history/results_rounds_1-8.md ("Eighth round") quote it.

Under realistic sensing it also tells where the error comes from (docs/results.md, "Realistic
sensing", fourth round): ``--truth frame`` hands the hook the ring's true centre and axes in
place of the whole view's frame, ``--truth look`` the ring's true move at the second look in
place of the measured one (diagnostics only: the hook never reads the simulator's poses), and a
last table counts successes by how far along the wall the ring sits in the hand:

    .venv/bin/python benchmarks/ring_in_hand.py --condition with-realistic --seeds 0-9 1000-1009 2000-2009
    .venv/bin/python benchmarks/ring_in_hand.py --condition with-realistic --truth look --seeds 0-9 1000-1009 2000-2009

``--open-as-assessed`` (diagnostics too) has the re-grasp open the jaws only as wide as the
stability model judged the grasp with (the fingers' opening at t(g)), not to the policy's last
open command: what the exact hook's InsertPeg-v2 successes owe to an inner finger that comes down
on the ring's far wall (docs/results.md, "What InsertPeg-v2's exact gain is made of").
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import replace

import numpy as np
import torch

from ms_graspcorrect.correction import hook as hook_module
from ms_graspcorrect.correction import look_again, seeing

from ms_graspcorrect.baselines.policies import load_policy
from ms_graspcorrect.tasks.stock import grasp_spec
from ms_graspcorrect.envs import episode_steps, make_env
from ms_graspcorrect.evaluation.with_without import hook_for

TASK = "InsertPeg-v2"
#: A re-grasp whose TCP ends this far (mm) above its target once the jaws closed was stopped on the
#: way down: a finger came down on the ring (its far wall, for the finger that goes into the hole).
HELD_HIGH_MM = 3.0


def _matrix(pose) -> np.ndarray:
    return pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)


def _ring_error(tcp: np.ndarray, ring: np.ndarray, planned: np.ndarray) -> list[float]:
    now = np.linalg.inv(tcp) @ ring
    yaw = lambda m: np.degrees(np.arctan2(m[1, 0], m[0, 0]))  # noqa: E731
    d = (now[:3, 3] - planned[:3, 3]) * 1000
    return [round(float(v), 1) for v in d] + [round(float((yaw(now) - yaw(planned) + 45) % 90 - 45), 1)]


def plant_truth(kinds: list[str], ring_at_reset, ring_now) -> None:
    """Replace the hook's measured frame (``"frame"``: centre and axes of the whole view) and the
    second look's measured move (``"look"``) by the ring's true ones (``ring_at_reset()``,
    ``ring_now()``: its pose (4, 4) at reset and now)."""
    look_back = seeing.look_back

    def true_frame(*a, **kw):
        frame, k = look_back(*a, **kw)
        ring = ring_at_reset()
        yaw = np.arctan2(ring[1, 0], ring[0, 0])
        axes = [np.array([np.cos(yaw + q * np.pi / 2), np.sin(yaw + q * np.pi / 2)]) for q in range(4)]
        major = max(axes, key=lambda m: float(m @ frame.major)) if frame.period_deg is not None else frame.major
        return replace(frame, center=ring[:2, 3].copy(), major=major), k

    def true_move(look, model):
        now, ring = ring_now(), ring_at_reset()
        move = now @ np.linalg.inv(ring)
        c = np.asarray(look["frame"].center)
        return move[:2, :2] @ c + move[:2, 3] - c, float(np.degrees(np.arctan2(move[1, 0], move[0, 0]))), "true move"

    if "frame" in kinds:
        seeing.look_back = true_frame
    if "look" in kinds:
        look_again.object_move = true_move


def open_as_assessed(env) -> None:
    """Diagnostics: the re-grasp opens the jaws only as wide as the stability model judged it (the
    fingers' opening at t(g), ``half_span``), not to the policy's last open command (22.5 mm a
    finger, where the policy's own fingers had lagged to 18-20 mm). Both of the correction's
    plans (the first and the second look's) are patched; the hook itself is unchanged."""
    u = env.unwrapped
    cfg = u.agent.controller.controllers["gripper"].config
    at_grasp = {}
    plan = hook_module.plan_regrasp

    def narrower(env_, ik, b, tcp, corrected, opening, close_cmd, *a, retreat: bool = True, **kw):
        if retreat:  # the correction's first plan, made at t(g)
            at_grasp[b] = float(u.agent.robot.get_qpos()[b, -2:].mean())
        cmd = 2 * (at_grasp[b] - cfg.lower) / (cfg.upper - cfg.lower) - 1
        return plan(env_, ik, b, tcp, corrected, min(opening, cmd), close_cmd, *a, retreat=retreat, **kw)

    hook_module.plan_regrasp = look_again.plan_regrasp = narrower


def seeds_of(specs: list[str]) -> list[int]:
    out = []
    for s in specs:
        lo, _, hi = s.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--condition", default="with")
    p.add_argument("--policy", default="expert")
    p.add_argument("--seeds", nargs="+", default=["0-9"])
    p.add_argument("--truth", nargs="*", default=[], choices=["frame", "look"],
                   help="diagnostics: the ring's true frame and/or second-look move in place of the measured ones")
    p.add_argument("--open-as-assessed", action="store_true",
                   help="diagnostics: the re-grasp opens the jaws only as wide as the stability model judged it")
    args = p.parse_args()
    env = make_env(TASK, max_episode_steps=episode_steps(TASK))
    u = env.unwrapped
    hook = hook_for(env, args.condition)
    policy = load_policy(args.policy, hook, TASK)
    at_reset = {}
    plant_truth(args.truth, lambda: at_reset["ring"], lambda: _matrix(u.ring.pose))
    if args.open_as_assessed:
        open_as_assessed(env)
    held, regrasps, wins, n = 0, 0, 0, 0
    by_along = Counter()  # (|along| mm, rounded down, at most 4; success) of re-grasps on the planned wall
    by_height = Counter()  # (the hand held above its target; success) of re-grasps on the planned wall
    print("| seed | outcome | ring in hand - planned (mm: along, across, depth; deg) | hand above its target (mm) | success |")
    print("|---|---|---|---|---|")
    for seed in seeds_of(args.seeds):
        obs, _ = hook.reset(seed=seed, options=dict(reconfigure=True))
        policy.reset(seed)
        at_reset["ring"] = _matrix(u.ring.pose)
        planned = np.linalg.inv(_matrix(grasp_spec(u).reference_grasp())) @ at_reset["ring"]
        outcome, error, measure_at, info, target_z, above = None, None, None, {}, None, None
        for t in range(episode_steps(TASK) + 30):
            action = torch.zeros(1, 8) if hook.correcting.any() else policy.act(obs)
            obs, _, term, trunc, info = hook.step(action)
            for rec in info.get("graspcorrect", []):
                if rec["outcome"] != "pending" and outcome is None:
                    outcome = rec["outcome"]
                    measure_at = t + (3 if outcome == "corrected" else 12)
                    target_z = rec["corrected_tcp"][2][3] if rec.get("corrected_tcp") else None
            if t == measure_at:
                error = _ring_error(_matrix(u.agent.tcp.pose), _matrix(u.ring.pose), planned)
                if target_z is not None:
                    above = round((float(u.agent.tcp.pose.p[0, 2]) - target_z) * 1000, 1)
            if bool(term.any() or trunc.any()):
                break
        ok = bool(info["success"][0])
        n, wins = n + 1, wins + ok
        if outcome == "corrected" and error is not None:
            regrasps += 1
            held += float(np.hypot(error[0], error[1])) <= 2.5
            if abs(error[1]) < 5:  # on the wall the plan has (not the far one: 40 mm across)
                by_along[(min(int(abs(error[0])), 4), ok)] += 1
                if above is not None:
                    by_height[(above > HELD_HIGH_MM, ok)] += 1
        print(f"| {seed} | {outcome} | {error} | {above} | {ok} |", flush=True)
    print(f"\n{args.condition}{' with the true ' + ' and '.join(args.truth) if args.truth else ''}: {wins} of {n} "
          f"succeed; {held} of {regrasps} re-grasps hold the ring within 2.5 mm (in the hand's plane) of where the plan has it")
    print("\n| ring along the wall, off the plan (mm) | 0-1 | 1-2 | 2-3 | 3-4 | 4+ |\n|---|---|---|---|---|---|")
    print("| re-grasps on the planned wall that succeed | " + " | ".join(
        f"{by_along[(b, True)]} of {by_along[(b, True)] + by_along[(b, False)]}" for b in range(5)) + " |")
    print(f"\n| re-grasps on the planned wall | hand held over {HELD_HIGH_MM:.0f} mm above its target | at its target |"
          "\n|---|---|---|\n| succeed | " + " | ".join(
              f"{by_height[(h, True)]} of {by_height[(h, True)] + by_height[(h, False)]}" for h in (True, False)) + " |")
    hook.close()


if __name__ == "__main__":
    main()
