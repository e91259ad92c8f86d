"""Export a trained network for shipping: fp16 storage (the loader casts back to float32),
training provenance in the metadata, sha256 printed.

    python -m idol_core.train.export RUN/model.safetensors idol_core/assets/models/tiny.safetensors \\
        [--run RUN] [--float32]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch


def export_model(src: Path, dst: Path, half: bool = True, run_dir: Path | None = None) -> str:
    from ..model.checkpoint import load_checkpoint, read_checkpoint_metadata, save_state
    from .lpips import sha256_file

    net = load_checkpoint(src)
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in net.state_dict().items()}
    meta = {k: v for k, v in read_checkpoint_metadata(src).items() if k not in ("format", "format_version", "idol_config")}
    meta["storage"] = "float16" if half else "float32"
    if run_dir is not None and (run_dir / "config.json").is_file():
        meta["train_config"] = json.dumps(json.loads((run_dir / "config.json").read_text()), sort_keys=True)
    save_state(state, net.config, dst, metadata={"idol_export": json.dumps(meta, sort_keys=True)})
    back = load_checkpoint(dst)  # round trip: same architecture, weights within fp16 rounding
    for (k, a), b in zip(net.state_dict().items(), back.state_dict().values()):
        if a.is_floating_point() and not torch.allclose(a, b, rtol=2e-3, atol=1e-4 if half else 0):
            raise RuntimeError(f"export round trip changed {k}")
    return sha256_file(dst)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="export a trained IdolNet checkpoint for shipping")
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--run", help="the training run folder (its config.json goes into the metadata)")
    ap.add_argument("--float32", action="store_true", help="keep float32 storage")
    a = ap.parse_args(argv)
    digest = export_model(Path(a.src), Path(a.dst), half=not a.float32, run_dir=Path(a.run) if a.run else None)
    print(f"{a.dst}: {Path(a.dst).stat().st_size / 1e6:.2f} MB, sha256 {digest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
