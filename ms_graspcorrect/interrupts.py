"""Stopping long runs cleanly: a signal asks a training loop to stop at the end of its step, so
that it writes a checkpoint first (GCBC's trainer, the Diffusion Policy baseline)."""

from __future__ import annotations

import signal
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def stop_signals():
    """While training: SIGINT (Ctrl-C) and SIGTERM ask the loop to stop at the end of its step
    (it then writes a checkpoint) instead of killing it; a second one kills as usual. Yields a
    one-item list that holds the signal's name once one came. In the main thread only (elsewhere
    signals cannot be caught, and nothing is installed)."""
    import threading

    got: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def ask(signum, frame):
        if got:  # the second: as without the handler
            raise KeyboardInterrupt
        got.append(signal.Signals(signum).name)

    old = {sig: signal.signal(sig, ask) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield got
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by a signal, its checkpoint written: ``step`` and ``checkpoint`` say where."""

    def __init__(self, step: int, checkpoint: Path, signal_name: str):
        super().__init__(f"{signal_name} at step {step}: checkpoint written to {checkpoint}")
        self.step, self.checkpoint, self.signal_name = step, checkpoint, signal_name
