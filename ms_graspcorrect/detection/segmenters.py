"""Where the target's mask comes from: the simulator's segmentation (default) or a text segmenter.

Both implement :class:`Segmenter`. :class:`LangSAMSegmenter` (the paper's choice) loads local
weights only: nothing can be downloaded at run time here. It needs the ``lang-sam`` package, which
this project does not install; :meth:`LangSAMSegmenter.__init__` says so clearly when it is missing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from ms_graspcorrect.cameras import CameraFrame


class Segmenter(Protocol):
    name: str

    def mask(self, frame: CameraFrame, text: str, b: int = 0) -> np.ndarray:
        """(H, W) bool mask of the object ``text`` names in env ``b``'s frame."""


class SimSegmenter:
    """The camera's segmentation image compared with the target's per-scene id."""

    name = "simulator-segmentation"

    def __init__(self, target_ids):
        self.target_ids = np.asarray(target_ids).reshape(-1)

    def mask(self, frame: CameraFrame, text: str = "", b: int = 0) -> np.ndarray:
        return frame.segmentation[b] == int(self.target_ids[b])


class LangSAMSegmenter:
    """GroundingDINO + SAM through ``lang_sam``, from local checkpoint files.

    Args:
        sam_checkpoint: path of the SAM weights (e.g. ``sam_vit_h_4b8939.pth``).
        groundingdino_checkpoint: path of the GroundingDINO weights.
    """

    name = "langsam"

    def __init__(self, sam_checkpoint: str | Path, groundingdino_checkpoint: str | Path, box_threshold: float = 0.3):
        missing = [str(p) for p in (sam_checkpoint, groundingdino_checkpoint) if not Path(p).is_file()]
        if missing:
            raise FileNotFoundError(f"LangSAM weights not found: {', '.join(missing)}. Download them on a machine "
                                    "with network access and pass their local paths.")
        try:
            from lang_sam import LangSAM  # type: ignore[import-not-found]
        except ImportError as e:
            raise ImportError("LangSAMSegmenter needs the `lang-sam` package (pip install lang-sam); "
                              "the default SimSegmenter needs nothing") from e
        self.model = LangSAM(sam_type="vit_h", ckpt_path=str(sam_checkpoint))
        self.groundingdino_checkpoint = str(groundingdino_checkpoint)
        self.box_threshold = box_threshold

    def mask(self, frame: CameraFrame, text: str, b: int = 0) -> np.ndarray:
        from PIL import Image

        masks, _, _, scores = self.model.predict(Image.fromarray(frame.rgb[b]), text, box_threshold=self.box_threshold)
        if len(masks) == 0:
            return np.zeros(frame.rgb.shape[1:3], bool)
        return np.asarray(masks[int(np.argmax(scores))], dtype=bool)
