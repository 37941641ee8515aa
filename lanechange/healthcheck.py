"""The container's HEALTHCHECK: probe the bridge's /healthz on the port it really listens on.

`lanechange serve` records where it listens in $LANECHANGE_HEALTH_FILE (the image sets it to a
file on /tmp), so a bridge started on another port (--port, LANECHANGE_SERVE_PORT, a config
file) is probed there, not on 4567. Containers that run no bridge (mock-sim, train, Ray) get
no such file; compose disables the check for them.

    python -m lanechange.healthcheck     # exit 0: healthy; 1: not (one line on stderr)
"""

from __future__ import annotations

import json
import logging
import os
import sys
import urllib.request
from pathlib import Path

STATE_ENV = "LANECHANGE_HEALTH_FILE"
WILDCARDS = ("0.0.0.0", "::", "")

log = logging.getLogger("bridge")


def probe_host(host: str) -> str:
    """Where a local probe reaches a server bound to `host` (a wildcard: loopback)."""
    if host in WILDCARDS:
        return "[::1]" if host == "::" else "127.0.0.1"
    return f"[{host}]" if ":" in host else host


def announce(host: str, port: int) -> Path | None:
    """Write {host, port, pid} to $LANECHANGE_HEALTH_FILE when it is set; returns the path."""
    target = os.environ.get(STATE_ENV)
    if not target:
        return None
    path = Path(target)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"host": host, "port": port, "pid": os.getpid()}) + "\n")
        os.replace(tmp, path)
    except OSError as error:
        log.warning("cannot write %s for the healthcheck: %s", path, error.strerror or error)
        return None
    return path


def warn_if_wildcard(host: str) -> None:
    """Binding every interface is safe only behind a loopback-published container port."""
    if host in WILDCARDS:
        log.warning(
            "listening on all interfaces (%s): fine inside a container whose port is published "
            "on 127.0.0.1; on a host (or with --network host) use --host 127.0.0.1",
            host or "*",
        )


def check(timeout_s: float = 2.0) -> tuple[bool, str]:
    """(healthy, reason) for the bridge recorded in $LANECHANGE_HEALTH_FILE."""
    target = os.environ.get(STATE_ENV)
    if not target:
        return False, f"{STATE_ENV} is not set: no bridge to probe in this container"
    try:
        state = json.loads(Path(target).read_text())
        host, port = str(state["host"]), int(state["port"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        return False, f"no bridge has started here ({target}: {error})"
    url = f"http://{probe_host(host)}:{port}/healthz"
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as reply:
            status = json.load(reply).get("status")
    except (OSError, ValueError) as error:
        return False, f"{url}: {error}"
    return status == "ok", f"{url}: status {status!r}"


def main() -> int:
    healthy, reason = check()
    print(reason, file=sys.stdout if healthy else sys.stderr)
    return 0 if healthy else 1


if __name__ == "__main__":
    raise SystemExit(main())
