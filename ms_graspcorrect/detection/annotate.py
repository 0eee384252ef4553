"""PIVOT-style annotated images: numbered circles on the image, chosen ones highlighted."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

CANDIDATE = (255, 255, 255)
CHOSEN = (255, 40, 40)  # red, as in the paper's figures
LEFT_CONTACT = (255, 0, 0)


def annotate(rgb: np.ndarray, points: np.ndarray, chosen: Sequence[int] = (), marked: np.ndarray | None = None,
             scale: int = 4) -> np.ndarray:
    """``rgb`` upscaled by ``scale`` with numbered circles at ``points`` (N, 2) (x, y, pixels).

    Args:
        chosen: ids drawn filled in red (the previous round's picks).
        marked: an (x, y) drawn as a solid red disc (the left jaw's contact, for the right jaw).
    """
    img = cv2.resize(rgb, (rgb.shape[1] * scale, rgb.shape[0] * scale), interpolation=cv2.INTER_CUBIC)
    img = np.ascontiguousarray(img)
    r = max(6, 2 * scale + 2)
    pts = np.asarray(points, dtype=np.float64)
    order = [i for i in range(len(pts)) if i not in chosen] + [i for i in range(len(pts)) if i in chosen]
    for i in order:  # chosen ones last, so overlapping candidates do not hide them
        x, y = pts[i]
        c = (int(round((x + 0.5) * scale)), int(round((y + 0.5) * scale)))
        fill = CHOSEN if i in chosen else (0, 0, 0)
        cv2.circle(img, c, r, fill, -1, cv2.LINE_AA)
        cv2.circle(img, c, r, CANDIDATE, 1, cv2.LINE_AA)
        label = str(i)
        size = 0.32 if len(label) < 2 else 0.28
        (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, size, 1)
        cv2.putText(img, label, (c[0] - tw // 2, c[1] + th // 2), cv2.FONT_HERSHEY_SIMPLEX, size, CANDIDATE, 1, cv2.LINE_AA)
    if marked is not None:
        c = (int(round((marked[0] + 0.5) * scale)), int(round((marked[1] + 0.5) * scale)))
        cv2.circle(img, c, r, LEFT_CONTACT, -1, cv2.LINE_AA)
    return img
