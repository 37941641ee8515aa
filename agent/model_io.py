"""Inference weights on disk: a safetensors file plus a JSON manifest with its sha256.

`<name>.safetensors` holds only the online Q-network's state_dict (no code can run on load);
`<name>.json` beside it records the format, the sha256 and the size, and whatever the trainer
wants to say about how it was made. Loading checks the size cap (safetensors' header is read
before anything else; we refuse large files outright as a DoS guard), then the sha256, then
that the keys and shapes are exactly the network's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import safetensors.torch

from agent.checkpoint import atomic_write_bytes, atomic_write_json, sha256_of
from agent.network import QNetwork

MODEL_FORMAT = "lanechange-dqn-qnetwork/1"
MAX_MODEL_BYTES = 16 * 1024 * 1024  # the network is ~0.3 MB
MODELS_DIR = Path(__file__).resolve().parent / "models"
DEFAULT_MODEL = MODELS_DIR / "rule-based-dqn.safetensors"
# The paper's setup (`lanechange train --preset paper`), shipped for the paper-rule-based-dqn row.
PAPER_MODEL = MODELS_DIR / "paper-rule-based-dqn.safetensors"


class ModelError(ValueError):
    """A model file that is missing, too large, unverified or not this network."""


def manifest_path(model: Path) -> Path:
    return model.with_suffix(".json")


def export(network: QNetwork, path: Path, info: dict[str, Any] | None = None) -> Path:
    """Write `path` (weights) then its manifest, each atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in network.state_dict().items()}
    atomic_write_bytes(path, safetensors.torch.save(tensors))
    manifest = {
        "format": MODEL_FORMAT,
        "file": path.name,
        "sha256": sha256_of(path),
        "bytes": path.stat().st_size,
        "network": network.architecture(),
        "info": info or {},
    }
    atomic_write_json(manifest_path(path), manifest)
    return path


def read_manifest(path: Path) -> dict[str, Any]:
    try:
        manifest = json.loads(manifest_path(path).read_text())
    except FileNotFoundError as error:
        raise ModelError(
            f"no manifest {manifest_path(path)} beside {path}; models come from `lanechange train`"
        ) from error
    except (OSError, ValueError) as error:
        raise ModelError(f"cannot read the manifest of {path}: {error}") from error
    if not isinstance(manifest, dict) or manifest.get("format") != MODEL_FORMAT:
        raise ModelError(f"{manifest_path(path)} is not a {MODEL_FORMAT} manifest")
    return manifest


def load(path: Path | None = None) -> QNetwork:
    """Load and verify a model (the shipped one when `path` is None); eval mode, CPU."""
    path = DEFAULT_MODEL if path is None else Path(path)
    if not path.is_file():
        raise ModelError(f"model file {path} not found")
    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise ModelError(f"model file {path} is {size} bytes, more than {MAX_MODEL_BYTES}")
    manifest = read_manifest(path)
    if sha256_of(path) != manifest.get("sha256"):
        raise ModelError(f"model file {path} does not match the sha256 in its manifest")
    try:
        tensors = safetensors.torch.load_file(str(path))
    except Exception as error:  # safetensors raises its own error types for bad headers
        raise ModelError(f"model file {path} is not a valid safetensors file: {error}") from error
    shape = manifest.get("network", {})  # absent in files from before the dueling option
    try:
        network = QNetwork(int(shape.get("vector_size", 3)), bool(shape.get("dueling", False)))
    except (TypeError, ValueError, RuntimeError) as error:
        raise ModelError(f"{manifest_path(path)} has a bad network entry: {error}") from error
    try:
        network.load_state_dict(tensors, strict=True)
    except RuntimeError as error:
        raise ModelError(f"model file {path} does not fit this Q-network: {error}") from error
    network.eval()
    return network


def ship(source: Path, destination: Path = DEFAULT_MODEL) -> Path:
    """Verify a trained model and re-export it under `destination` (with its own manifest)."""
    info = read_manifest(source).get("info", {})
    return export(load(source), destination, {**info, "shipped_from": str(source)})


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (2, 3):
        print("usage: python -m agent.model_io TRAINED.safetensors [DEST.safetensors]")
        raise SystemExit(2)
    dest = Path(sys.argv[2]) if len(sys.argv) == 3 else DEFAULT_MODEL
    shipped = ship(Path(sys.argv[1]), dest)
    print(f"shipped {shipped} sha256 {read_manifest(shipped)['sha256']}")
