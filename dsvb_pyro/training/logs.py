"""What a run records of each epoch: ``history.json`` beside its checkpoint, and TensorBoard scalars.

Every record of :func:`loop.fit` (the epoch's mean ELBO terms, adversarial loss and accuracy or MSE,
the validation RMSE where there is validation data, the wall time up to that epoch) is appended to the
history and written at once, atomically, so an interrupted run keeps what it logged. With a log
folder, the same numbers go to TensorBoard through ``torch.utils.tensorboard``, one scalar per key
under the method's label (``tensorboard --logdir DIR``).
"""

from __future__ import annotations

from pathlib import Path

from ..files.atomic import write_json


class EpochLog:
    """history.json in `folder` (when given) and TensorBoard scalars in `tensorboard_dir/label` (when given).

    `stage` names the training stage of a two-stage method ("pretrain", "adapt"); its records carry it,
    and their TensorBoard steps continue those of the stage before.
    """

    def __init__(
        self,
        folder: Path | None,
        label: str,
        tensorboard_dir: Path | None = None,
        history: list | None = None,
        on_epoch=None,
    ):
        self.path = Path(folder) / "history.json" if folder is not None else None
        self.on_epoch = on_epoch  # called with each record, after it is written (e.g. to commit a replaced run)
        self.label = label
        self.records: list[dict] = list(history or [])
        self.stage = "train"
        self._writer = None
        self._tb_dir = Path(tensorboard_dir) / label if tensorboard_dir is not None else None

    def begin_stage(self, stage: str) -> None:
        """Records after this belong to `stage` (a stage of a two-stage method: "pretrain", "adapt", ...)."""
        self.stage = stage

    def restore(self, records: list) -> None:
        """The records of the current stage that its checkpoint holds (a resumed stage): they replace the
        log's records of that stage."""
        self.records = [r for r in self.records if r.get("stage") != self.stage] + [
            {**r, "stage": self.stage} for r in records
        ]
        self._write()

    def epoch(self, record: dict) -> None:
        self.records.append({**record, "stage": self.stage})
        self._write()
        if self._tb_dir is not None:
            if self._writer is None:
                from torch.utils.tensorboard import SummaryWriter

                self._writer = SummaryWriter(str(self._tb_dir))
            step = len(self.records)
            for k, v in record.items():
                if k not in ("epoch", "stage") and isinstance(v, (int, float)):
                    self._writer.add_scalar(f"{self.stage}/{k}", float(v), step)
            self._writer.flush()
        if self.on_epoch is not None:
            self.on_epoch(record)

    def _write(self) -> None:
        if self.path is not None:
            write_json(self.path, self.records, indent=1)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
