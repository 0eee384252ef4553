"""A noisy mask's shrunken outline judged at the object's known size (``GraspPrior.sizes``, fitted
from the demonstrations' whole views): on views whose answers are known (a box seen straight down
by a pinhole camera)."""

from __future__ import annotations

import json

import pytest

from ms_graspcorrect.correction.grasp_choice import choose_grasp
from ms_graspcorrect.correction.grasp_prior import GraspPrior, fit_prior
from ms_graspcorrect.correction.stability import ObjectModel
from tests.correction.synthetic_view import box_view, top_down_tcp

SIDE = 0.02  # a 2 cm square block's top, as SortShape-v2's shapes


def _block(side: float) -> ObjectModel:
    return ObjectModel.from_view(box_view(side, side, 0.02, focal=600.0))


def _prior():
    """Centred demonstration grasps on the 2 cm block (named), and on pegs the task draws at
    lengths from 15 to 25 cm (their size varies, so none is fitted)."""
    block = [(_block(SIDE), top_down_tcp(0.0, 0.0, 0.01, 90), None, None, 0.0, "block")] * 4
    pegs = [(ObjectModel.from_view(box_view(n, 0.03, 0.03)), top_down_tcp(0.0, 0.0, 0.015, 90), None, None, 0.0, "peg")
            for n in (0.15, 0.18, 0.21, 0.25)]
    return fit_prior(block + pegs, "sizes")


def test_sizes_are_fitted_only_for_objects_the_demonstrations_saw_at_one_size():
    prior = _prior()
    assert set(prior.sizes) == {"block"}
    assert prior.sizes["block"] == pytest.approx(1000 * SIDE, abs=1.0)


def test_a_shrunken_outline_is_judged_at_the_objects_known_size_under_imperfect_sensing():
    """A grasp 9 mm off the block's middle along the closing line: inside the 2 cm block (along 0.9
    of its half side) but past the edge of a 16 mm outline, as a segmenter that lost 2 mm of each
    side leaves it. At the known size it is accepted and kept; exact sensing (``known_size`` off)
    judges the outline as seen, and an outline larger than the object (bled into a neighbour) or
    far smaller (not the object's) is not rescaled."""
    prior = _prior()
    grasp = top_down_tcp(0.0, 0.009, 0.01, 90)
    shrunk = _block(0.016)
    seen = choose_grasp(shrunk, grasp, half_span=0.04, prior=prior, target="block")
    assert not seen.policy["prior_ok"] and seen.policy["object"]["size_scale"] == 1.0
    sized = choose_grasp(shrunk, grasp, half_span=0.04, prior=prior, target="block", known_size=True)
    assert sized.policy["prior_ok"], sized.policy
    assert sized.policy["object"]["size_scale"] == pytest.approx(SIDE / 0.016, rel=0.08)
    assert sized.policy["features"]["along"] == pytest.approx(0.9, abs=0.08)
    for side in (0.024, 0.012):  # bled, or a third of it missing: as seen
        other = choose_grasp(_block(side), grasp, half_span=0.04, prior=prior, target="block", known_size=True)
        assert other.policy["object"]["size_scale"] == 1.0
    unknown = choose_grasp(shrunk, grasp, half_span=0.04, prior=prior, target="peg", known_size=True)
    assert unknown.policy["object"]["size_scale"] == 1.0 and not unknown.policy["prior_ok"]


def test_a_correction_on_a_shrunken_outline_is_planned_on_the_outline_as_seen():
    """The known size is the benefit of the doubt owed to the policy's grasp, not a licence to aim
    outside what is seen: a grasp turned 45 deg (outside the prior's yaw either way) is corrected to
    the same target with and without it."""
    prior, shrunk = _prior(), _block(0.016)
    turned = top_down_tcp(0.0, 0.004, 0.01, 90 + 45)
    seen = choose_grasp(shrunk, turned, half_span=0.04, prior=prior, target="block")
    sized = choose_grasp(shrunk, turned, half_span=0.04, prior=prior, target="block", known_size=True)
    assert not seen.keep and not sized.keep and sized.policy["object"]["size_scale"] > 1.0
    assert (seen.pose == sized.pose).all()


def test_a_prior_file_without_sizes_still_loads(tmp_path):
    """Priors fitted before sizes were (and users' own) load with none: nothing is rescaled."""
    prior = _prior()
    path = prior.save(tmp_path / "p.json")
    data = json.loads(path.read_text())
    del data["sizes"]
    path.write_text(json.dumps(data))
    loaded = GraspPrior.load(path)
    assert loaded.sizes == {} and loaded.along == prior.along


def test_every_shipped_prior_with_sizes_only_ever_accepts_more_at_the_known_size():
    """A reading scaled toward the object's middle stays inside a tolerance that takes the middle
    in: true of every shipped prior that carries sizes (docs/hook.md, "Objects' sizes")."""
    from ms_graspcorrect.correction.grasp_prior import PRIOR_DIR

    with_sizes = [GraspPrior.load(p) for p in sorted(PRIOR_DIR.glob("*.json"))]
    with_sizes = [p for p in with_sizes if p.sizes]
    assert len(with_sizes) >= 10
    for prior in with_sizes:
        for med, tol in (prior.across, (abs(prior.across[0]), prior.across[1]), prior.along):  # signed or folded
            assert med - tol <= 0.0 <= med + tol, (prior.task, med, tol)
