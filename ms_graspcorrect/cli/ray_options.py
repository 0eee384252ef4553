"""The options every command that runs on Ray shares (the extra ``ms-graspcorrect[ray]``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RayOptions:
    ray: bool = False
    """Run on a local Ray started in this process (the extra ms-graspcorrect[ray]): one worker per
    CPU, or --ray-workers; this process alone writes the results."""
    ray_address: str | None = None
    """Run on the Ray cluster at this address (`ray start --head` prints it)."""
    ray_workers: int | None = None
    """How many Ray workers (implies --ray; default: the CPUs Ray offers)."""

    def ray_options(self) -> dict | None:
        """:func:`~ms_graspcorrect.distributed.run_on_ray`'s options, or None (serial)."""
        if not (self.ray or self.ray_address or self.ray_workers):
            return None
        return dict(address=self.ray_address, workers=self.ray_workers)
