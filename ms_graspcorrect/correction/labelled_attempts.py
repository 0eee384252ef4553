"""A task's grasp prior fitted from demonstrations as ManiSkill trajectories give them
(:func:`.trajectory_grasps.trajectory_grasps`), with or without their outcomes: with them, also a
success model from the labelled attempts (``ms-graspcorrect-fit-prior --outcomes``)."""

from __future__ import annotations

from .grasp_prior import ObjectFrame, fit_prior, grasp_features
from .success_model import fit_success_model, inputs


def demonstration(grasp: tuple) -> tuple:
    """:func:`fit_prior`'s sample from one of :func:`.demonstrations.trajectory_grasps`' grasps."""
    model, tcp, info = grasp
    return model, tcp, info.get("frame"), info.get("closed_tcp"), info.get("base_yaw"), info.get("target")


def fit_with_outcomes(grasps: list, task: str, source: str = ""):
    """A task's prior and success model from labelled attempts: ``grasps`` as
    :func:`.demonstrations.trajectory_grasps` returns them (each info with the episode's
    ``success``, the jaws' ``half_span`` and the object's ``frame``).

    The prior comes from the successful attempts (their medians, and spread tolerances at least
    the floors: the bounds of last resort, :data:`.grasp_prior.FLOORS`); the success model from
    every attempt whose grasp the stability model calls stable and the prior accepts (the gate
    asks the model about those only)."""
    from .stability import assess

    outcomes = [info.get("success") for _, _, info in grasps]
    if any(o is None for o in outcomes):
        raise ValueError(f"{task}: the attempts do not record each episode's success")
    outcomes = [bool(o) for o in outcomes]
    prior = fit_prior([demonstration(g) for g, ok in zip(grasps, outcomes) if ok],
                      task, source,
                      absolute_at_centre=True)
    feats, ys, unstable = [], [], 0
    for (model, tcp, info), ok in zip(grasps, outcomes):
        frame = info.get("frame") or ObjectFrame.from_model(model)
        if not assess(model, tcp[None], info["half_span"], round_object=frame.period_deg is None).stable[0]:
            unstable += 1
            continue
        f = grasp_features(frame, model, tcp[None])
        if not prior.accepts(f, frame, model.complete)[0]:
            continue
        feats.append({k: float(v[0]) for k, v in inputs(f, model.complete or frame.measurable).items()})
        ys.append(ok)
    prior.notes.update(attempts=len(grasps), successes=sum(outcomes), unstable_attempts=unstable,
                       modelled_attempts=len(ys))
    if len(set(ys)) < 2:  # nothing to tell success from failure by: the prior alone
        prior.notes["success_model"] = (f"not fitted: the {len(ys)} stable attempts inside the prior all "
                                        f"{'succeeded' if ys and ys[0] else 'failed'}; record more attempts")
        return prior
    absolute = () if prior.signed else ("across",)
    prior.success = fit_success_model(feats, ys, prior.yaw_period, absolute=absolute).to_dict()
    prior.tolerance_from = "spread, with a success model"
    return prior
