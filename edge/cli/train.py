"""What the host knows of ``watchpose train`` without importing ``models/``.

The command itself is the ``models`` package's (:mod:`models.command`, registered through
``watchpose_register_commands`` as the ``train`` entry point): the one seam between the
host and the training code. A host command that runs it (``new-object``'s train stage,
``command(args, ["train", …])``) needs only these two facts of its contract.
"""

from __future__ import annotations

import importlib.util

from edge.errors import ConfigError

# What a run leaves in --out after every epoch; `train --resume` continues it
# (models.train.CHECKPOINT; tests/test_train_tiny.py ties the two).
CHECKPOINT = "checkpoint.pt"


def require_torch() -> None:
    """One line (exit 2) when the training extra is missing, before anything runs."""
    if importlib.util.find_spec("torch") is None:
        raise ConfigError(
            "watchpose train needs torch, which is not installed: install the training "
            "extra (scripts/setup.sh train, or pip install -e '.[train]')"
        )
