"""Training curves as TensorBoard scalars, beside a run's CSV logs (``uavmec train --tensorboard``).

`drl.runs.train` writes, with its `tensorboard` directory, one point per training episode
(its step: the episode number) from each ``log.csv`` row, and one per checkpoint from each
``greedy.csv`` row:

- ``train/return``, ``train/cost``, ``train/energy_j``, ``train/delay_s``, ``train/violations``
  (violated slots of every kind, summed), ``train/noise_scale``, ``train/critic_loss`` and
  ``train/actor_loss`` (after the first update);
- ``greedy/cost``, ``greedy/energy_j``, ``greedy/delay_s``, ``greedy/violations``.

The values are the logs' own (read back from their rows), so the run is the same with or
without TensorBoard. It needs the optional ``tensorboard`` package (torch's ``SummaryWriter``
writes through it): ``pip install -e ".[tensorboard]"``.
"""

from __future__ import annotations

from pathlib import Path

from model.evaluate import VIOLATION_KINDS

__all__ = ["EPISODE_SCALARS", "GREEDY_SCALARS", "INSTALL_HINT", "TensorBoardLog",
           "summary_writer_class"]  # fmt: skip

INSTALL_HINT = 'pip install -e ".[tensorboard]"'
# TensorBoard's tag of each log column it plots (the violations are summed over their kinds).
EPISODE_SCALARS = {
    "return": "train/return",
    "cost": "train/cost",
    "energy_j": "train/energy_j",
    "delay_s": "train/delay_s",
    "noise_scale": "train/noise_scale",
    "critic_loss": "train/critic_loss",
    "actor_loss": "train/actor_loss",
}
GREEDY_SCALARS = {"cost": "greedy/cost", "energy_j": "greedy/energy_j", "delay_s": "greedy/delay_s"}


def summary_writer_class():
    """torch's ``SummaryWriter``; ImportError naming the extra to install if the
    ``tensorboard`` package is missing."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as error:
        raise ImportError(
            "TensorBoard logging (--tensorboard) needs the optional tensorboard package, which "
            f"is not installed here ({error}); install the extra: {INSTALL_HINT}"
        ) from None
    return SummaryWriter


class TensorBoardLog:
    """One run's TensorBoard event file in `log_dir` (created), fed with its log rows."""

    def __init__(self, log_dir) -> None:
        self.log_dir = Path(log_dir)
        self.writer = summary_writer_class()(log_dir=str(self.log_dir))

    def _scalars(self, row: dict, tags: dict, prefix: str) -> None:
        step = int(row["episode"])
        for column, tag in tags.items():
            if row.get(column, "") != "":  # no loss before the first update
                self.writer.add_scalar(tag, float(row[column]), step)
        violations = sum(int(row[f"violations_{kind}"]) for kind in VIOLATION_KINDS)
        self.writer.add_scalar(f"{prefix}/violations", violations, step)

    def episode(self, row: dict) -> None:
        """A training episode's ``log.csv`` row."""
        self._scalars(row, EPISODE_SCALARS, "train")

    def greedy(self, row: dict) -> None:
        """A checkpoint's ``greedy.csv`` row (its greedy plan), flushed to disk."""
        self._scalars(row, GREEDY_SCALARS, "greedy")
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
