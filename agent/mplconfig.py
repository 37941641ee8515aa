"""Give matplotlib a writable config folder before it is imported.

matplotlib wants ~/.config/matplotlib (or $MPLCONFIGDIR); under a read-only root (the
container's) or an unwritable HOME it warns and makes a random temp folder each run. We point
MPLCONFIGDIR at one fixed folder under the temp dir instead, only when the user set none.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

ENV = "MPLCONFIGDIR"


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK)


def ensure_config_dir() -> Path | None:
    """Set MPLCONFIGDIR to `<tmp>/matplotlib-<uid>` when the default is not writable; returns
    the folder set, or None when nothing had to change."""
    if os.environ.get(ENV):
        return None
    default = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "matplotlib"
    if _writable(default):
        return None
    fallback = Path(tempfile.gettempdir()) / f"matplotlib-{os.getuid()}"
    if _writable(fallback):
        os.environ[ENV] = str(fallback)
        return fallback
    return None
