"""The bundled mediapipe models (Apache-2.0, from the mediapipe 0.10.21 wheel; see
assets/mediapipe/README.md), checked against their pinned sha256 and loaded once as torch
graphs."""
from __future__ import annotations

import hashlib
import threading
from pathlib import Path

from ..errors import DetectionError
from . import tflite
from .graph import TfliteGraph

MODEL_DIR = Path(__file__).resolve().parent.parent / "assets" / "mediapipe"

SHA256 = {
    "pose_detection": "9ba9dd3d42efaaba86b4ff0122b06f29c4122e756b329d89dca1e297fd8f866c",
    "pose_landmark_full": "e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f",
    "palm_detection_full": "1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54",
    "hand_landmark_full": "11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3",
}

_LOCK = threading.Lock()
_GRAPHS: dict[str, TfliteGraph] = {}


def graph(name: str) -> TfliteGraph:
    """The torch graph of one bundled model (cached; thread-safe)."""
    with _LOCK:
        if name not in _GRAPHS:
            path = MODEL_DIR / f"{name}.tflite"
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise DetectionError(f"detector model missing: {path} ({exc.strerror})") from None
            if hashlib.sha256(data).hexdigest() != SHA256[name]:
                raise DetectionError(f"detector model {path} does not match its pinned sha256")
            _GRAPHS[name] = TfliteGraph(tflite.load(data)).eval()
        return _GRAPHS[name]
