"""Background restoration: fill the pixels the gripper and the object cover.

Two back-ends behind one call, ``inpainter(rgb, mask) -> rgb``:

- :class:`OpenCVInpainter` (Telea or Navier-Stokes): weight-free, the default.
- :class:`LaMaInpainter`: the paper's LaMa (Suvorov et al., 2022) from a local TorchScript file,
  e.g. the ``big-lama.pt`` export that IOPaint / lama-cleaner distribute. Nothing is downloaded;
  a missing or unreadable file is a clear error that names it.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import torch

INPAINTERS = ("telea", "ns", "lama")


class Inpainter(Protocol):
    name: str

    def __call__(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 with the pixels where ``mask`` (H, W) is true filled in."""


def _check(rgb: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rgb, mask = np.asarray(rgb), np.asarray(mask)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"inpainting needs an (H, W, 3) uint8 image; got {rgb.shape} {rgb.dtype}")
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"inpainting mask {mask.shape} does not match the image {rgb.shape[:2]}")
    return np.ascontiguousarray(rgb), mask.astype(bool)


class OpenCVInpainter:
    """``cv2.inpaint`` with the Telea (fast marching) or Navier-Stokes method."""

    def __init__(self, method: str = "telea", radius: float = 3.0):
        flags = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}
        if method not in flags:
            raise ValueError(f"OpenCV inpainting method must be 'telea' or 'ns'; got {method!r}")
        if not radius > 0:
            raise ValueError(f"inpainting radius must be > 0; got {radius}")
        self.name, self._flag, self.radius = method, flags[method], float(radius)

    def __call__(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        rgb, mask = _check(rgb, mask)
        if not mask.any():
            return rgb.copy()
        if mask.all():
            raise ValueError("inpainting mask covers the whole image: there is no background to restore from")
        return cv2.inpaint(rgb, mask.astype(np.uint8), self.radius, self._flag)


class LaMaInpainter:
    """LaMa from a local TorchScript file: ``model(image, mask)`` with image (1, 3, H, W) in [0, 1]
    and mask (1, 1, H, W) in {0, 1}, returning (1, 3, H, W) in [0, 1] (the big-lama.pt interface).

    Sides are padded to a multiple of 8 for the model and cropped back; pixels outside the mask are
    kept from the input.
    """

    name = "lama"

    def __init__(self, weights: str | Path, device: str = "cpu"):
        path = Path(weights).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"LaMa weights not found at {path}. This package downloads nothing: get a TorchScript export of "
                f"LaMa (e.g. big-lama.pt as distributed by IOPaint/lama-cleaner) on a machine with network access "
                f"and pass its local path, or use the weight-free inpainter='telea'."
            )
        try:
            with warnings.catch_warnings():  # torch >= 2.10 marks TorchScript deprecated; LaMa ships as one
                warnings.simplefilter("ignore", DeprecationWarning)
                self.model = torch.jit.load(str(path), map_location=device).eval()
        except Exception as e:  # torch raises RuntimeError/ValueError/zip errors on bad files
            raise ValueError(f"{path} is not a loadable TorchScript LaMa model: {e}") from e
        self.device, self.path = device, path

    @torch.no_grad()
    def __call__(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        rgb, mask = _check(rgb, mask)
        if not mask.any():
            return rgb.copy()
        h, w = mask.shape
        ph, pw = -h % 8, -w % 8
        img = np.pad(rgb, ((0, ph), (0, pw), (0, 0)), mode="reflect")
        m = np.pad(mask, ((0, ph), (0, pw)), mode="reflect")
        x = torch.from_numpy(img).permute(2, 0, 1)[None].float().div(255).to(self.device)
        mt = torch.from_numpy(m)[None, None].float().to(self.device)
        out = self.model(x, mt)
        if not torch.is_tensor(out) or out.shape != x.shape:
            raise ValueError(f"LaMa model {self.path} returned {getattr(out, 'shape', type(out))}; "
                             f"expected a tensor of shape {tuple(x.shape)}")
        pred = (out[0].permute(1, 2, 0).clamp(0, 1) * 255).round().byte().cpu().numpy()[:h, :w]
        res = rgb.copy()
        res[mask] = pred[mask]
        return res


def make_inpainter(name: str = "telea", weights: str | Path | None = None, radius: float = 3.0) -> Inpainter:
    """An inpainter by name: ``telea``, ``ns`` (OpenCV) or ``lama`` (needs ``weights``)."""
    if name == "lama":
        if weights is None:
            raise ValueError("inpainter='lama' needs lama_weights: the path of a local TorchScript LaMa file")
        return LaMaInpainter(weights)
    if name in ("telea", "ns"):
        return OpenCVInpainter(name, radius)
    raise ValueError(f"unknown inpainter {name!r}; choose one of {', '.join(INPAINTERS)}")
