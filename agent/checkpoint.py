"""Checkpoints that survive a kill at any moment and load without executing code.

Layout under a run's checkpoint folder:

    latest.json             {"checkpoint": "ep-000012"}   flipped last, atomically
    ep-000012/weights.safetensors   online + target nets, Adam tensors, torch RNG state
    ep-000012/replay.npz            the split replay buffer (numpy arrays, no pickle)
    ep-000012/state.json            config, counters, Adam hyper-parameters, numpy RNG state,
                                    the caller's trainer state and the sha256 of the two files

Every file is written to a temp file in the same folder, flushed, fsynced, renamed over its
name (os.replace is atomic on POSIX) and its folder fsynced. A checkpoint folder is complete
before `latest.json` points to it, and the previous folder is deleted only after the flip, so
whichever instant a kill lands, `latest.json` names a complete, verified checkpoint (RELIABILITY
§8). Stale `*.tmp` files (a kill skips cleanup) are removed when a run opens the folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np
import safetensors.torch
import torch

from agent.dqn import DQN, DQNConfig
from agent.replay import SplitReplayBuffer

LATEST = "latest.json"
WEIGHTS = "weights.safetensors"
REPLAY = "replay.npz"
STATE = "state.json"
FORMAT = "lanechange-dqn-checkpoint/1"
KEEP_LAST = 2


class CheckpointError(ValueError):
    """A checkpoint that is missing, incomplete or does not match its recorded hashes."""


def fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write `path` through `write(handle)` so that it is either the old file or the new one."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, lambda handle: handle.write(data))


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode())


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def clean_stale(root: Path) -> list[Path]:
    """Remove the temp files a killed save left behind; returns what was removed."""
    removed: list[Path] = []
    if not root.is_dir():
        return removed
    for tmp in root.rglob("*.tmp"):
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def _tensors(dqn: DQN) -> tuple[dict[str, torch.Tensor], list[dict[str, Any]]]:
    tensors: dict[str, torch.Tensor] = {}
    for prefix, net in (("online", dqn.online), ("target", dqn.target)):
        for key, value in net.state_dict().items():
            tensors[f"{prefix}.{key}"] = value.detach().cpu().contiguous()
    optim = dqn.optimizer.state_dict()
    for index, state in optim["state"].items():
        for key, value in state.items():
            tensors[f"optim.{index}.{key}"] = torch.as_tensor(value).detach().cpu().contiguous()
    tensors["rng.torch"] = torch.get_rng_state()
    for name, value in tensors.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"refusing to save non-finite tensor {name}")
    return tensors, optim["param_groups"]


def save(
    root: Path,
    tag: str,
    dqn: DQN,
    replay: SplitReplayBuffer,
    rng: np.random.Generator,
    trainer: dict[str, Any],
) -> Path:
    """Write checkpoint `tag` under `root`, flip `latest.json` to it, prune older ones."""
    root.mkdir(parents=True, exist_ok=True)
    folder = root / tag
    current = latest(root)
    if current is not None and current.name == tag:
        raise CheckpointError(f"checkpoint {tag} is the latest one; save under a new tag")
    if folder.exists():
        shutil.rmtree(folder)  # left by a save that a kill interrupted: never the latest
    folder.mkdir()
    tensors, param_groups = _tensors(dqn)
    atomic_write_bytes(folder / WEIGHTS, safetensors.torch.save(tensors))
    atomic_write(folder / REPLAY, lambda handle: replay.save_to(handle))
    state = {
        "format": FORMAT,
        "config": dqn.config.to_dict(),
        "counters": dqn.counters(),
        "optimizer_param_groups": param_groups,
        "numpy_rng": rng.bit_generator.state,
        "trainer": trainer,
        "torch_version": torch.__version__,
        "sha256": {WEIGHTS: sha256_of(folder / WEIGHTS), REPLAY: sha256_of(folder / REPLAY)},
    }
    atomic_write_json(folder / STATE, state)
    fsync_dir(root)
    atomic_write_json(root / LATEST, {"checkpoint": tag})
    _prune(root, keep=tag)
    return folder


def _prune(root: Path, keep: str) -> None:
    folders = sorted(p for p in root.iterdir() if p.is_dir() and p.name != keep)
    for old in folders[: max(len(folders) - (KEEP_LAST - 1), 0)]:
        shutil.rmtree(old, ignore_errors=True)


def latest(root: Path) -> Path | None:
    """The folder `latest.json` names, or None when the run has no checkpoint yet."""
    pointer = root / LATEST
    if not pointer.is_file():
        return None
    try:
        tag = json.loads(pointer.read_text())["checkpoint"]
    except (ValueError, KeyError, TypeError) as error:
        raise CheckpointError(f"{pointer} is not a checkpoint pointer: {error}") from error
    if not isinstance(tag, str) or "/" in tag or tag.startswith("."):
        raise CheckpointError(f"{pointer} names an invalid checkpoint {tag!r}")
    return root / tag


def load(folder: Path, device: str = "cpu") -> tuple[DQN, SplitReplayBuffer, dict[str, Any]]:
    """Load a checkpoint folder; returns the DQN, the replay and the state record (whose
    "numpy_rng" entry restores the caller's generator and "trainer" entry its own state)."""
    try:
        state = json.loads((folder / STATE).read_text())
    except (OSError, ValueError) as error:
        raise CheckpointError(f"cannot read {folder / STATE}: {error}") from error
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{folder} is not a {FORMAT} checkpoint")
    for name, digest in state["sha256"].items():
        if not (folder / name).is_file() or sha256_of(folder / name) != digest:
            raise CheckpointError(f"{folder / name} is missing or does not match its sha256")
    tensors = safetensors.torch.load_file(str(folder / WEIGHTS))
    dqn = DQN(DQNConfig(**state["config"]), device=device)
    for prefix, net in (("online", dqn.online), ("target", dqn.target)):
        net.load_state_dict(
            {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
        )
    optim_state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, index, name = key.split(".", 2)
            optim_state.setdefault(int(index), {})[name] = value
    dqn.load_optimizer_state(
        {"state": optim_state, "param_groups": state["optimizer_param_groups"]}
    )
    torch.set_rng_state(tensors["rng.torch"])
    dqn.set_counters(state["counters"])
    replay = SplitReplayBuffer.load(folder / REPLAY)
    return dqn, replay, state


def restore_rng(state: dict[str, Any]) -> np.random.Generator:
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = state["numpy_rng"]
    return rng
