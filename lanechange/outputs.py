"""Fail at start, in one line, when an output folder cannot be written.

A container's bind mount owned by another uid (or a read-only one) would otherwise be found
only when the first result is written, after the work is done.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from lanechange.errors import CliError


def check_writable(folder: Path, option: str) -> None:
    """Create `folder` if needed and prove a file can be written there, or raise `CliError`."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, name = tempfile.mkstemp(prefix=".write-check-", dir=folder)
        os.close(handle)
        os.unlink(name)
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise CliError(
            f"cannot write to {folder} ({option}): {reason}; make it writable for uid "
            f"{os.getuid()} (in Docker: a named volume, or chown the bind mount)"
        ) from None
