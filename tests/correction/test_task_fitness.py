"""The success model (how likely the task succeeds from a grasp) and the gate that reads it: fitted
on labelled attempts whose answer is known, and scored on real synthetic views."""

from __future__ import annotations

import numpy as np
import pytest

from ms_graspcorrect.correction.grasp_choice import choose_grasp
from ms_graspcorrect.correction.grasp_prior import GraspPrior, ObjectFrame, fit_prior, grasp_features
from ms_graspcorrect.correction.stability import ObjectModel
from ms_graspcorrect.correction.success_model import SuccessModel, fit_success_model, inputs
from tests.correction.synthetic_view import box_view, top_down_tcp

PEG = dict(length=0.2, width=0.04, height=0.04, dark_end=True)


def _attempts(n: int = 600, seed: int = 0):
    """Attempts whose success falls off with the yaw's turn from 90 deg and peaks at across 0.7
    (a peg held toward its tail): P = sigmoid(2 - 0.15 |yaw - 90| - 40 (across - 0.7)^2)."""
    rng = np.random.default_rng(seed)
    yaw, across = rng.uniform(60, 120, n), rng.uniform(0.3, 0.95, n)
    p = 1 / (1 + np.exp(-(2 - 0.15 * np.abs(yaw - 90) - 40 * (across - 0.7) ** 2)))
    ok = rng.random(n) < p
    feats = [dict(yaw=y, across=a, along=np.nan, from_dark=np.nan, from_bright=np.nan) for y, a in zip(yaw, across)]
    return feats, ok


def test_the_model_finds_where_success_peaks_and_how_fast_it_falls():
    feats, ok = _attempts()
    model = fit_success_model(feats, ok)
    assert set(model.centers) == {"yaw", "across"}  # nothing measured the rest
    peak = model.peak()
    assert peak["yaw"] == pytest.approx(90, abs=3)
    assert peak["across"] == pytest.approx(0.7, abs=0.08)  # not the successes' median alone
    p = model.probability(dict(yaw=np.array([90.0, 105.0, 90.0, 90.0]), across=np.array([0.7, 0.7, 0.45, np.nan])))
    assert p[0] > p[1] and p[0] > p[2]
    assert p[3] >= p[2]  # unmeasured adds nothing
    assert model.notes["mean_predicted"] == pytest.approx(model.notes["success_rate"], abs=0.02)
    again = SuccessModel.from_dict(model.to_dict())
    assert again.probability(dict(yaw=np.array([100.0]), across=np.array([0.5])))[0] == pytest.approx(
        model.probability(dict(yaw=np.array([100.0]), across=np.array([0.5])))[0])


def test_a_task_whose_grasp_place_does_not_matter_fits_flat_and_bad_inputs_are_named():
    rng = np.random.default_rng(1)
    feats = [dict(yaw=y, across=a) for y, a in zip(rng.uniform(60, 120, 300), rng.uniform(0, 1, 300))]
    model = fit_success_model(feats, rng.random(300) < 0.8)
    p = model.probability(dict(yaw=np.array([70.0, 90.0]), across=np.array([0.1, 0.9])))
    assert abs(p[0] - p[1]) < 0.1
    with pytest.raises(ValueError, match="successful and failed"):
        fit_success_model(feats, [True] * 300)
    with pytest.raises(ValueError, match="outcomes"):
        fit_success_model(feats, [True, False])


def test_inputs_measure_the_place_along_the_object_once():
    f = dict(yaw=np.array([90.0, 90.0]), across=np.array([0.6, 0.6]), along=np.array([0.1, 0.1]),
             from_dark=np.array([0.15, 0.15]), from_bright=np.array([np.nan, 0.05]))
    x = inputs(f, np.array([True, False]))
    assert x["across"][0] == 0.6 and np.isnan(x["from_bright"][0]) and np.isnan(x["from_dark"][0])
    assert np.isnan(x["across"][1]) and x["from_bright"][1] == 0.05 and np.isnan(x["from_dark"][1])


def test_the_gate_corrects_a_stable_grasp_the_task_fails_from_and_keeps_a_good_one():
    """A peg held near its middle holds (the stability model keeps it), but the success model says
    the task fails from there: the gate corrects it toward the tail; a grasp near the peak is kept."""
    m = ObjectModel.from_view(box_view(**PEG))
    frame = ObjectFrame.from_model(m)
    demos = [(m, top_down_tcp(x, 0.0, 0.02, 90)) for x in (-0.055, -0.06, -0.065, -0.07, -0.075)]
    prior = fit_prior(demos, "peg-task")
    rng = np.random.default_rng(2)
    xs, ok = rng.uniform(-0.095, 0.0, 400), []
    feats = []
    for x in xs:
        f = grasp_features(frame, m, top_down_tcp(x, 0.0, 0.02, 90)[None])
        feats.append({k: float(v[0]) for k, v in inputs(f, True).items()})
        ok.append(rng.random() < 1 / (1 + np.exp(-(2 - 60 * (f["across"][0] - 0.7) ** 2))))
    prior = GraspPrior(**{**prior.__dict__, "success": fit_success_model(feats, ok).to_dict()})
    middle = choose_grasp(m, top_down_tcp(-0.042, 0.0, 0.02, 90), half_span=0.04, prior=prior)
    assert not middle.keep and "unlikely to succeed" in middle.reason, middle.reason
    assert middle.policy["predicted_success"] < middle.policy["predicted_best"] - 0.3
    assert middle.pose[0, 3] == pytest.approx(-0.07, abs=0.012)  # where success peaks, toward the tail
    good = choose_grasp(m, top_down_tcp(-0.068, 0.003, 0.02, 92), half_span=0.04, prior=prior)
    assert good.keep and good.reason == "policy-grasp-stable"
    assert good.policy["predicted_success"] >= good.policy["predicted_best"] - 0.1
