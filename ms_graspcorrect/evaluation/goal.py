"""Goal-image accuracy against the simulator, per task and seed.

For each seed: the noisy expert runs to its grasp moment (the input o_{t(g)}, and o_{t(g)-W});
the true background is rendered there with the robot and the object hidden (used only to score
the inpainting); the clean expert runs to its grasp moment in the same scene (the ground truth:
the real hand-camera image at the reference stable grasp) and closes; the reference contacts are
its pads at t(g), as far apart as once closed (:func:`reference_grasp_pads`), carried along with the
object where the noisy approach pushed it. The composite is built from the noisy frames and the
reference contacts.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ms_graspcorrect.baselines import GraspNoise, ScriptedExpert
from ms_graspcorrect.cameras import CameraFrame, capture
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.goal import GoalComposer, GoalConfig, GoalImage, image_psnr, image_ssim, mask_iou
from ms_graspcorrect.grasp_moment import (HAND_CAMERA, GraspMoment, close_and_read_pads, robot_segmentation_ids,
                                          run_to_grasp)
from ms_graspcorrect.jsonl import append_row, group_by, open_append, read_results

CONFIGS = {
    "telea": GoalConfig(inpainter="telea"),
    "ns": GoalConfig(inpainter="ns"),
    "telea-similarity": GoalConfig(inpainter="telea", object_warp="similarity"),
    "paper": GoalConfig(inpainter="telea", object_warp="similarity", background_motion="static"),
}


@contextlib.contextmanager
def hidden(env, seg_ids):
    """Hide the render bodies of the actors/links with these segmentation ids (CPU sim only)."""
    import sapien

    bodies = []
    for i in seg_ids:
        for obj in env.unwrapped.segmentation_id_map[int(i)]._objs:
            entity = getattr(obj, "entity", obj)
            body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
            if body is not None:
                bodies.append((body, body.visibility))
                body.visibility = 0
    try:
        yield
    finally:
        for body, vis in bodies:
            body.visibility = vis


@dataclass
class GoalCase:
    """One scene: the noisy grasp moment, the true background there, the clean grasp moment."""

    task: str
    seed: int
    noisy: GraspMoment
    true_background: CameraFrame
    clean: GraspMoment
    contacts: np.ndarray
    target_id: int
    robot_ids: np.ndarray
    closed_pads: np.ndarray  # (2, 3) the clean expert's pads once closed
    pushed: float  # how far (m) the noisy approach moved the object before t(g)

    def masks(self, frame: CameraFrame) -> tuple[np.ndarray, np.ndarray]:
        seg = frame.segmentation[0]
        return seg == self.target_id, np.isin(seg, self.robot_ids)


def ground_truth_case(env, task: str, seed: int, noise: GraspNoise) -> GoalCase:
    u = env.unwrapped
    noisy = run_to_grasp(env, ScriptedExpert(env, noise=noise), seed)
    target = int(u.target_segmentation_id[0])  # the variation drawn at this reset
    robot = robot_segmentation_ids(env)
    object_noisy = u.target_actor_pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
    with hidden(env, [*robot, target]):
        background = capture(env, [HAND_CAMERA])[HAND_CAMERA]
    expert = ScriptedExpert(env)
    clean = run_to_grasp(env, expert, seed, pre_frame=False)
    object_clean = u.target_actor_pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
    closed = close_and_read_pads(env, expert)
    # A bad approach can push the object before t(g); carry the contacts with it, so that they
    # stand on the object where the reference grasp stands on it.
    moved = object_noisy @ np.linalg.inv(object_clean)
    ref = reference_grasp_pads(clean.tcp_world, closed)
    contacts = (moved @ np.c_[ref, np.ones(2)].T).T[:, :3]
    return GoalCase(task, seed, noisy, background, clean, contacts, target, robot, closed,
                    float(np.linalg.norm(object_noisy[:3, 3] - object_clean[:3, 3])))


def reference_grasp_pads(tcp_world: np.ndarray, closed_pads: np.ndarray) -> np.ndarray:
    """The pads of the reference grasp in the ground-truth image: at the TCP of t(g), as far apart
    as they end up once closed.

    The closed pads themselves are not used as they are: InsertPeg's ring slides while the jaws
    close, and its closed pads lie up to 7 mm from where the t(g) image shows the ring.
    """
    half = np.linalg.norm(closed_pads[1] - closed_pads[0]) / 2
    local = np.array([[0.0, half, 0.0005, 1.0], [0.0, -half, 0.0005, 1.0]])
    return (tcp_world @ local.T).T[:, :3]


def compose_case(case: GoalCase, composer: GoalComposer, contacts: np.ndarray | None = None) -> GoalImage:
    obj, grip = case.masks(case.noisy.frame)
    pre = case.noisy.pre_frame
    return composer.compose(case.noisy.frame, case.contacts if contacts is None else contacts, case.noisy.tcp_world,
                            obj, grip, pre_frame=pre, pre_object_mask=case.masks(pre)[0])


def score(case: GoalCase, goal: GoalImage) -> dict:
    """IoU of the object's silhouette, PSNR/SSIM of the whole image, inpainting PSNR in the hole."""
    gt = case.clean.frame.rgb[0]
    gt_obj = case.masks(case.clean.frame)[0]
    inp = case.noisy.frame.rgb[0]
    obj, grip = case.masks(case.noisy.frame)
    row = dict(pushed_mm=1000 * case.pushed, input_iou=mask_iou(obj, gt_obj), input_psnr=image_psnr(inp, gt),
               input_ssim=image_ssim(inp, gt))
    if goal.ok:
        row.update(iou=mask_iou(goal.object_mask, gt_obj), psnr=image_psnr(goal.rgb, gt), ssim=image_ssim(goal.rgb, gt),
                   inpaint_psnr=image_psnr(goal.background, case.true_background.rgb[0], obj | grip),
                   seconds=goal.seconds)
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}


def evaluate(tasks, seeds, out: Path, configs: dict[str, GoalConfig] | None = None, noise: GraspNoise | None = None,
             lama_weights: str | None = None, save_images: int = 1, progress: bool = True) -> list[dict]:
    """Compose and score every task x seed x config; rows go to ``out/goals.jsonl`` (resumable).

    With ``lama_weights``, a ``lama`` config (LaMa inpainting) joins the defaults.
    """
    from ms_graspcorrect.tasks import TASK_IDS, V2_TASK_IDS

    unsupported = [t for t in tasks if t not in TASK_IDS + V2_TASK_IDS]
    if unsupported:
        raise ValueError(f"goal evaluation needs a task with a target segmentation id; {unsupported} have none. "
                         f"Available: {', '.join(V2_TASK_IDS + TASK_IDS)}.")
    configs = dict(CONFIGS if configs is None else configs)
    if lama_weights is not None:
        configs["lama"] = replace(GoalConfig(), inpainter="lama", lama_weights=str(lama_weights))
    composers = {name: GoalComposer(cfg) for name, cfg in configs.items()}
    noise = GraspNoise() if noise is None else noise
    out.mkdir(parents=True, exist_ok=True)
    path = out / "goals.jsonl"
    done = {(r["task"], r["seed"], r["config"]) for r in read_results(path)}
    with open_append(path) as f:
        for task in tasks:
            env = make_env(task)
            todo = [s for s in seeds if any((task, s, n) not in done for n in configs)]
            for k, seed in enumerate(tqdm(todo, desc=task, disable=not progress)):
                case = ground_truth_case(env, task, seed, noise)
                for name, composer in composers.items():
                    if (task, seed, name) in done:
                        continue
                    goal = compose_case(case, composer)
                    if k < save_images:
                        goal.save(out / "images" / f"{task}_seed{seed}_{name}")
                    append_row(f, dict(task=task, seed=seed, config=name, ok=goal.ok, reason=goal.reason,
                                       **score(case, goal)))
            env.close()
    return read_results(path)


def summary_table(rows: list[dict]) -> str:
    """Markdown: per task and config, medians of IoU / PSNR / SSIM for the composite and the input."""
    groups = group_by(rows, "task", "config")
    med = lambda rs, k: np.nanmedian([r.get(k, np.nan) for r in rs])  # noqa: E731
    lines = ["| task | config | n | goal made | object IoU median (p10) | PSNR dB | SSIM | inpainting PSNR in the hole | "
             "input o_t(g): IoU / PSNR / SSIM | ms / goal |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (task, cfg), rs in groups.items():
        ious = [r.get("iou", np.nan) for r in rs]
        ms = np.nanmedian([r["seconds"]["total"] * 1000 for r in rs if "seconds" in r] or [np.nan])
        lines.append(f"| {task} | {cfg} | {len(rs)} | {100 * np.mean([r['ok'] for r in rs]):.0f}% | "
                     f"{np.nanmedian(ious):.3f} ({np.nanpercentile(ious, 10):.3f}) | {med(rs, 'psnr'):.2f} | "
                     f"{med(rs, 'ssim'):.3f} | {med(rs, 'inpaint_psnr'):.2f} | {med(rs, 'input_iou'):.3f} / "
                     f"{med(rs, 'input_psnr'):.2f} / {med(rs, 'input_ssim'):.3f} | {ms:.0f} |")
    return "\n".join(lines)


def goal_figure(tasks, seed: int = 0, config: GoalConfig | None = None, noise: GraspNoise | None = None) -> np.ndarray:
    """The paper's Figure 8 for this package: per task, input o_t(g), restored background, composite
    and ground truth."""
    from ms_graspcorrect.visualize import banner, hstack, titled

    composer = GoalComposer(config)
    rows = []
    for task in tasks:
        env = make_env(task)
        case = ground_truth_case(env, task, seed, GraspNoise() if noise is None else noise)
        goal = compose_case(case, composer)
        env.close()
        gt = case.clean.frame.rgb[0]
        tiles = [titled(case.noisy.frame.rgb[0], "input o_t(g)", 200)]
        if goal.ok:
            s = score(case, goal)
            tiles += [titled(goal.background, "restored background", 200),
                      titled(goal.rgb, f"composite (IoU {s['iou']:.2f})", 200)]
        tiles.append(titled(gt, "ground truth", 200))
        rows.append(banner(hstack(tiles), f"{task} seed {seed}" + ("" if goal.ok else f": no goal ({goal.reason})")))
    width = max(r.shape[1] for r in rows)
    return np.concatenate([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows], 0)
