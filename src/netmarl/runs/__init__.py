"""Run folders: layout, lock, config, atomic checkpoints, RNG states and logs.

One module per job, all re-exported here: :mod:`.layout` (the folder, its lock and its config),
:mod:`.checkpoints` (checkpoint files and RNG states), :mod:`.logs` (``train.csv`` and
TensorBoard) and :mod:`.files` (atomic writes and the file lock they share).

One training run lives in ``runs/<scenario>/<algo>/seed<k>/``::

    config.yaml      the full resolved config (YAML, safe loader only)
    train.csv        one row per episode (CsvLog)
    tb/              TensorBoard scalars (ScalarLog)
    checkpoints/     ckpt_<step:010d>.pt, written atomically, loaded with weights_only=True
    eval/            evaluation results
    conditions/      evaluations under changed env settings, one folder each (netmarl.evaluate)
    .lock            flock()-ed by the process that trains in the folder

Every failure a user can cause (unwritable folder, a path escaping the run root, a config that does
not match the run being resumed, a corrupted checkpoint, a folder in use) is one readable line
naming the file (docs/reliability.md). Nothing here keeps global state.

Example:
    >>> import tempfile
    >>> root = tempfile.mkdtemp()
    >>> run = RunDir.standard(root, "cacc_catchup", "imagcomm", seed=0)
    >>> with run.lock():
    ...     _ = run.write_config({"seed": 0, "algo": {"lr": 0.001}})
    ...     path = run.save_checkpoint({"step": 10}, step=10)
    >>> run.load_checkpoint()["step"]
    10
"""


from netmarl.runs.checkpoints import (
    CHECKPOINT_RE,
    CheckpointError,
    LoadedCheckpoint,
    rng_state,
    set_rng_state,
)
from netmarl.runs.files import FileLock, RunDirError, replaced_file, replaced_folder, resolve_under
from netmarl.runs.layout import RunDir, RunLockedError
from netmarl.runs.logs import CsvLog, ScalarLog, upgrade_csv_header

__all__ = [
    "CHECKPOINT_RE",
    "CheckpointError",
    "CsvLog",
    "FileLock",
    "LoadedCheckpoint",
    "RunDir",
    "RunDirError",
    "RunLockedError",
    "ScalarLog",
    "replaced_file",
    "replaced_folder",
    "resolve_under",
    "upgrade_csv_header",
    "rng_state",
    "set_rng_state",
]
