"""RLBench's 20 colours, and painting an actor in one of them per env (its render material only)."""

from __future__ import annotations

import sapien
import torch

#: RLBench's 20 colours (``rlbench/const.py``: ``colors``), in its order.
RLBENCH_COLORS = {
    "red": (1.0, 0.0, 0.0), "maroon": (0.5, 0.0, 0.0), "lime": (0.0, 1.0, 0.0), "green": (0.0, 0.5, 0.0),
    "blue": (0.0, 0.0, 1.0), "navy": (0.0, 0.0, 0.5), "yellow": (1.0, 1.0, 0.0), "cyan": (0.0, 1.0, 1.0),
    "magenta": (1.0, 0.0, 1.0), "silver": (0.75, 0.75, 0.75), "gray": (0.5, 0.5, 0.5), "orange": (1.0, 0.5, 0.0),
    "olive": (0.5, 0.5, 0.0), "purple": (0.5, 0.0, 0.5), "teal": (0.0, 0.5, 0.5), "azure": (0.0, 0.5, 1.0),
    "violet": (0.5, 0.0, 1.0), "rose": (1.0, 0.0, 0.5), "black": (0.0, 0.0, 0.0), "white": (1.0, 1.0, 1.0),
}


def other_colours(target: int, n: int) -> list[int]:
    """``n`` distinct colour indices other than ``target``, drawn with torch's generator."""
    return [c for c in torch.randperm(len(RLBENCH_COLORS)).tolist() if c != target][:n]


def paint(actor, env: int, rgb) -> None:
    """Set every render shape of ``actor`` in env ``env`` to ``rgb`` (collision untouched)."""
    entity = actor._objs[env] if len(actor._objs) > 1 else actor._objs[0]
    body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
    for shape in body.render_shapes:
        shape.material.set_base_color([*rgb, 1.0])
