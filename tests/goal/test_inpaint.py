"""Inpainting back-ends: OpenCV on real pixels, LaMa plumbing on a TorchScript model made here."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_graspcorrect.goal import LaMaInpainter, OpenCVInpainter, make_inpainter
from ms_graspcorrect.goal.metrics import image_psnr, image_ssim, mask_iou

# torch 2.13 marks torch.jit.script and torch.jit.load deprecated; LaMa exports are TorchScript.
pytestmark = [pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning"),
              pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")]


def _gradient(h=48, w=40):
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 5, y * 4, 100 + 0 * x], -1).astype(np.uint8)


@pytest.mark.parametrize("method", ["telea", "ns"])
def test_opencv_fills_the_hole_from_its_surroundings(method):
    img = _gradient()
    hole = np.zeros(img.shape[:2], bool)
    hole[18:28, 14:24] = True
    damaged = img.copy()
    damaged[hole] = 0
    out = OpenCVInpainter(method)(damaged, hole)
    assert np.array_equal(out[~hole], img[~hole])
    # A smooth gradient is restored to within a few grey levels, far from the black it had.
    assert np.abs(out[hole].astype(int) - img[hole]).mean() < 8
    assert image_psnr(out, img, hole) > 25


def test_opencv_rejects_bad_inputs():
    inp = OpenCVInpainter()
    with pytest.raises(ValueError, match="does not match"):
        inp(_gradient(), np.zeros((10, 10), bool))
    with pytest.raises(ValueError, match="uint8"):
        inp(_gradient().astype(np.float32), np.zeros((48, 40), bool))
    with pytest.raises(ValueError, match="whole image"):
        inp(_gradient(), np.ones((48, 40), bool))
    with pytest.raises(ValueError, match="telea"):
        OpenCVInpainter("lama")
    # Nothing to fill: the image comes back unchanged (a copy).
    img = _gradient()
    assert np.array_equal(inp(img, np.zeros((48, 40), bool)), img)


def test_make_inpainter_names_the_choices():
    with pytest.raises(ValueError, match="telea, ns, lama"):
        make_inpainter("diffusion")
    with pytest.raises(ValueError, match="lama_weights"):
        make_inpainter("lama")


def test_lama_missing_or_corrupt_file_is_a_clear_error(tmp_path):
    missing = tmp_path / "big-lama.pt"
    with pytest.raises(FileNotFoundError, match="big-lama.pt"):
        LaMaInpainter(missing)
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a torchscript archive")
    with pytest.raises(ValueError, match="corrupt.pt"):
        LaMaInpainter(bad)


class _MeanFill(torch.nn.Module):
    """Stands in for LaMa's interface: fills the mask with the mean colour of the rest."""

    def forward(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        keep = 1 - mask
        mean = (image * keep).sum((2, 3), keepdim=True) / keep.sum((2, 3), keepdim=True)
        return image * keep + mean * mask


def test_lama_runs_a_local_torchscript_model(tmp_path):
    path = tmp_path / "lama.pt"
    torch.jit.script(_MeanFill()).save(str(path))
    inp = make_inpainter("lama", weights=path)
    img = _gradient(45, 37)  # not multiples of 8: padded for the model, cropped back
    hole = np.zeros(img.shape[:2], bool)
    hole[10:20, 5:15] = True
    out = inp(img, hole)
    assert out.shape == img.shape
    assert np.array_equal(out[~hole], img[~hole])
    assert not np.array_equal(out[hole], img[hole])
    assert np.abs(out[hole].astype(float).mean(0) - img.reshape(-1, 3).mean(0)).max() < 20


def test_lama_wrong_output_shape_is_named(tmp_path):
    class Wrong(torch.nn.Module):
        def forward(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
            return image[:, :1]

    path = tmp_path / "wrong.pt"
    torch.jit.script(Wrong()).save(str(path))
    with pytest.raises(ValueError, match="wrong.pt"):
        LaMaInpainter(path)(_gradient(), np.eye(48, 40, dtype=bool))


def test_metrics():
    a = _gradient()
    noisy = np.clip(a + np.random.default_rng(0).normal(0, 20, a.shape), 0, 255).astype(np.uint8)
    assert image_psnr(a, a) == float("inf") and image_ssim(a, a) == pytest.approx(1.0)
    assert 15 < image_psnr(a, noisy) < 30 and image_ssim(a, noisy) < 0.9
    m = np.zeros((4, 4), bool)
    m[:2] = True
    assert mask_iou(m, m) == 1.0 and mask_iou(m, ~m) == 0.0 and mask_iou(m, np.ones((4, 4), bool)) == 0.5
    with pytest.raises(ValueError, match="shape"):
        mask_iou(m, np.ones((3, 3), bool))
