"""HuGe100K-compatible multi-view data: our writer layout, a reader for ours AND for the
authors' released layout, the split rule, and a torch Dataset for training (no bpy).

Ours (no pickle anywhere; see docs/DATASET.md):

    <root>/dataset.json                 settings of the run (seed, resolution, views, renderer, ...)
    <root>/index.json                   subjects (sorted by index) with their split
    <root>/<name>/ref.png               reference (front) image, RGB on white
    <root>/<name>/views/000.png ...     the ring views, RGB on white (or views.mp4, H.264, as the authors)
    <root>/<name>/masks/000.png ...     the alpha of each view (8-bit grey)
    <root>/<name>/params.npz            smpl_params [189] (IDOL-FACTS order) + the named arrays,
                                        cameras [V, 4, 4] OpenCV world-to-camera, intrinsics [V, 4] fx fy cx cy
    <root>/<name>/meta.json             recipe, timings, "complete": true (written last)

Authors' (HuGe100K): <root>/flux_batchN|deepfashion/imagesM/videos/<name>.jpg (reference) and
<name>.mp4 (24 views), <root>/.../imagesM/param/<name>.npy: a pickled dict with smpl_params
(189) and poses (24 x [world-to-camera 4x4, [fx, fy, cx, cy]]); read with the restricted
unpickler (idol_core.io.safe_pickle), never plain pickle.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import IdolError
from ..io.atomic import atomic_path, write_text_atomic
from ..io.images import read_image, write_image

SUBJECT_FORMAT = "idol-huge100k-subject"
INDEX_FORMAT = "idol-huge100k-index"
DATASET_FORMAT = "idol-huge100k-dataset"
VERSION = 1
SPLITS = ("train", "val", "test")

# The 189-value flat parameter vector (IDOL-FACTS.md), in order.
VECTOR_LAYOUT: tuple[tuple[str, int], ...] = (
    ("scale", 1), ("transl", 3), ("global_orient", 3), ("body_pose", 63), ("betas", 10),
    ("left_hand_pose", 45), ("right_hand_pose", 45), ("jaw_pose", 3), ("leye_pose", 3), ("reye_pose", 3),
    ("expression", 10),
)
VECTOR_SIZE = sum(n for _, n in VECTOR_LAYOUT)
assert VECTOR_SIZE == 189


class DatasetError(IdolError):
    """A dataset folder or file is missing, malformed or inconsistent."""


# --------------------------------------------------------------------------- parameters

def params_to_vector(params: dict) -> np.ndarray:
    """Named SMPL-X parameters -> the [189] vector. Missing entries are zero (scale: 1);
    betas / expression are cut or zero-padded to 10."""
    out = []
    for key, n in VECTOR_LAYOUT:
        if key in params:
            v = np.asarray(params[key], np.float64).reshape(-1)
        else:
            v = np.ones(1) if key == "scale" else np.zeros(n)
        v = np.concatenate([v[:n], np.zeros(max(0, n - v.size))])
        out.append(v)
    return np.concatenate(out)


def vector_to_params(vec: np.ndarray) -> dict[str, np.ndarray]:
    """[189] vector -> named arrays (the inverse of params_to_vector)."""
    vec = np.asarray(vec, np.float64).reshape(-1)
    if vec.size != VECTOR_SIZE:
        raise DatasetError(f"smpl_params has {vec.size} values, expected {VECTOR_SIZE}")
    out, i = {}, 0
    for key, n in VECTOR_LAYOUT:
        out[key] = vec[i:i + n].copy()
        i += n
    return out


# --------------------------------------------------------------------------- split

def split_counts(n: int) -> tuple[int, int]:
    """(validation, test) sizes for n subjects. The paper: the last 50 test, the 10 before them
    validation. Small datasets keep the paper's proportions (one test per 12 subjects, one
    validation per 60), which reach exactly 50 / 10 at n = 600 and stay there above it; below
    12 subjects everything is training data."""
    n = int(n)
    return min(10, n // 60), min(50, n // 12)


def split_of(index: int, n: int) -> str:
    """Split of the subject at position `index` (0-based, in dataset order) of n."""
    n_val, n_test = split_counts(n)
    if index >= n - n_test:
        return "test"
    if index >= n - n_test - n_val:
        return "val"
    return "train"


# --------------------------------------------------------------------------- writing (ours)

def write_mask(path: str | os.PathLike, alpha: np.ndarray) -> Path:
    """[H, W] alpha in [0, 1] -> 8-bit single-channel PNG (atomic)."""
    import OpenImageIO as oiio

    a = (np.clip(np.asarray(alpha, np.float32), 0, 1) * 255 + 0.5).astype(np.uint8)
    p = Path(path)
    with atomic_path(p, suffix=".png") as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        ok = out.open(str(tmp), oiio.ImageSpec(a.shape[1], a.shape[0], 1, oiio.UINT8))
        ok = ok and out.write_image(np.ascontiguousarray(a[..., None]))  # [H, W, 1]: OIIO misreads a 2-D array
        out.close()
        if not ok:
            raise DatasetError(f"writing {p.name} failed")
        os.chmod(tmp, 0o644)
    return p


def write_views_mp4(path: str | os.PathLike, frames: Sequence[np.ndarray], fps: int = 15, crf: int = 18) -> Path:
    """Views [H, W, 3] float in [0, 1] -> H.264 mp4 (one frame per view, as HuGe100K), atomically."""
    import av

    p = Path(path)
    frames = [np.asarray(f) for f in frames]
    h, w = frames[0].shape[:2]
    with atomic_path(p, suffix=".mp4") as tmp:
        with av.open(str(tmp), "w", format="mp4") as c:
            s = c.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=fps)
            s.width, s.height, s.pix_fmt = w + (w % 2), h + (h % 2), "yuv420p"
            s.options = {"crf": str(crf)} if s.codec_context.name == "libx264" else {}
            for f in frames:
                a = (np.clip(f, 0, 1) * 255 + 0.5).astype(np.uint8)
                if a.shape[0] != s.height or a.shape[1] != s.width:
                    a = np.pad(a, ((0, s.height - h), (0, s.width - w), (0, 0)), mode="edge")
                for pkt in s.encode(av.VideoFrame.from_ndarray(a, format="rgb24")):
                    c.mux(pkt)
            for pkt in s.encode():
                c.mux(pkt)
        os.chmod(tmp, 0o644)
    return p


def read_video_frames(path: str | os.PathLike, frames: Sequence[int] | None = None) -> np.ndarray:
    """mp4 -> [V, H, W, 3] float32 in [0, 1] (PyAV); `frames` picks some (in the order given)."""
    import av

    try:
        with av.open(str(path)) as c:
            all_frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    except (av.error.FFmpegError, OSError) as e:  # type: ignore[attr-defined]
        raise DatasetError(f"cannot read video {Path(path).name}: {e}") from None
    if not all_frames:
        raise DatasetError(f"video {Path(path).name} has no frames")
    pick = range(len(all_frames)) if frames is None else frames
    try:
        return np.stack([all_frames[i] for i in pick]).astype(np.float32) / 255.0
    except IndexError:
        raise DatasetError(f"video {Path(path).name} has {len(all_frames)} frames, asked for {list(pick)}") from None


def write_subject(folder: Path, reference: np.ndarray, views: Sequence[np.ndarray], masks: Sequence[np.ndarray] | None,
                  params: dict, cameras: np.ndarray, intrinsics: np.ndarray, meta: dict, views_format: str = "png",
                  extra_arrays: dict | None = None) -> None:
    """Write one subject's files into `folder` (the caller renames the finished folder into place;
    meta.json, with "complete": true, is written last)."""
    folder.mkdir(parents=True, exist_ok=True)
    write_image(folder / "ref.png", reference)
    files = {"reference": "ref.png"}
    if views_format in ("png", "both"):
        (folder / "views").mkdir(exist_ok=True)
        for i, v in enumerate(views):
            write_image(folder / "views" / f"{i:03d}.png", v)
        files["views"] = [f"views/{i:03d}.png" for i in range(len(views))]
    if views_format in ("mp4", "both"):
        write_views_mp4(folder / "views.mp4", views)
        files["video"] = "views.mp4"
    if views_format not in ("png", "mp4", "both"):
        raise ValueError(f"views_format must be png, mp4 or both, got {views_format!r}")
    if masks is not None:
        (folder / "masks").mkdir(exist_ok=True)
        for i, a in enumerate(masks):
            write_mask(folder / "masks" / f"{i:03d}.png", a)
        files["masks"] = [f"masks/{i:03d}.png" for i in range(len(masks))]
    arrays = {k: np.asarray(v) for k, v in params.items()}
    arrays["smpl_params"] = params_to_vector(params)
    arrays["cameras"] = np.asarray(cameras, np.float64)
    arrays["intrinsics"] = np.asarray(intrinsics, np.float64)
    arrays.update({k: np.asarray(v) for k, v in (extra_arrays or {}).items()})
    with atomic_path(folder / "params.npz", suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    files["params"] = "params.npz"
    meta = {"format": SUBJECT_FORMAT, "version": VERSION, **meta, "num_views": len(views), "files": files, "complete": True}
    write_text_atomic(folder / "meta.json", json.dumps(meta, indent=1, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def read_meta(folder: Path) -> dict | None:
    """meta.json of a complete subject folder, or None (missing, unreadable, incomplete, or
    files it lists are missing)."""
    try:
        meta = json.loads((Path(folder) / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("format") != SUBJECT_FORMAT or meta.get("complete") is not True:
        return None
    files = meta.get("files", {})
    listed = [files.get("reference"), files.get("params"), files.get("video"), *files.get("views", []), *files.get("masks", [])]
    if not all((Path(folder) / f).is_file() for f in listed if f):
        return None
    return meta


def build_index(root: Path, num_subjects: int | None = None) -> dict:
    """index.json contents from the complete subject folders under root (sorted by index). The
    split uses the dataset's declared size (dataset.json num_subjects) when known, so a subject's
    split does not change while shards are still running."""
    root = Path(root)
    subjects = []
    for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        meta = read_meta(d)
        if meta is not None:
            subjects.append({"name": d.name, "index": int(meta.get("index", len(subjects))), "num_views": meta["num_views"]})
    subjects.sort(key=lambda s: (s["index"], s["name"]))
    n = int(num_subjects) if num_subjects else len(subjects)
    positional = num_subjects is None
    for pos, s in enumerate(subjects):
        s["split"] = split_of(pos if positional else s["index"], n)
    n_val, n_test = split_counts(n)
    return {"format": INDEX_FORMAT, "version": VERSION, "num_subjects": n, "num_complete": len(subjects),
            "split_rule": f"by index of {n}: last {n_test} test, the {n_val} before validation, rest train",
            "counts": {sp: sum(s["split"] == sp for s in subjects) for sp in SPLITS}, "subjects": subjects}


def write_index(root: Path, num_subjects: int | None = None) -> dict:
    idx = build_index(root, num_subjects)
    write_text_atomic(Path(root) / "index.json", json.dumps(idx, indent=1) + "\n")
    return idx


# --------------------------------------------------------------------------- reading (both layouts)

@dataclass
class SubjectRecord:
    name: str
    layout: str  # "ours" | "huge100k"
    split: str
    folder: Path  # ours: the subject folder; HuGe100K: the imagesM folder
    meta: dict = field(default_factory=dict)

    @property
    def reference_path(self) -> Path:
        return self.folder / "ref.png" if self.layout == "ours" else self.folder / "videos" / f"{self.name}.jpg"

    @property
    def params_path(self) -> Path:
        return self.folder / "params.npz" if self.layout == "ours" else self.folder / "param" / f"{self.name}.npy"

    @property
    def video_path(self) -> Path | None:
        if self.layout == "ours":
            v = self.meta.get("files", {}).get("video")
            return self.folder / v if v else None
        return self.folder / "videos" / f"{self.name}.mp4"


def detect_layout(root: Path) -> str:
    root = Path(root)
    if (root / "index.json").is_file() or (root / "dataset.json").is_file():
        return "ours"
    if any(root.glob("*/images*/param/*.npy")) or any(root.glob("images*/param/*.npy")) or any(root.glob("param/*.npy")):
        return "huge100k"
    raise DatasetError(f"{root}: neither our layout (index.json) nor HuGe100K's (*/images*/param/*.npy)")


def list_subjects(root: str | os.PathLike) -> list[SubjectRecord]:
    """All subjects of a dataset root in dataset order, with their split."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder not found: {root}")
    layout = detect_layout(root)
    if layout == "ours":
        idx_path = root / "index.json"
        if idx_path.is_file():
            try:
                idx = json.loads(idx_path.read_text())
            except ValueError as e:
                raise DatasetError(f"{idx_path}: not valid JSON ({e})") from None
        else:
            idx = build_index(root)
        out = []
        for s in idx.get("subjects", []):
            meta = read_meta(root / s["name"])
            if meta is not None:
                out.append(SubjectRecord(s["name"], "ours", s.get("split", "train"), root / s["name"], meta))
        return out
    params = sorted(set(root.glob("*/images*/param/*.npy")) | set(root.glob("images*/param/*.npy")) | set(root.glob("param/*.npy")))
    recs = [SubjectRecord(p.stem, "huge100k", "train", p.parent.parent) for p in params]
    for i, r in enumerate(recs):
        r.split = split_of(i, len(recs))
    return recs


def _load_authors_param(path: Path) -> dict:
    from ..io.safe_pickle import UnsafePickleError, safe_load, safe_loads

    data = Path(path).read_bytes()
    try:
        if data[:6] == b"\x93NUMPY":  # np.save of a dict: an object array whose payload is a pickle
            import io

            from numpy.lib import format as npformat

            f = io.BytesIO(data)
            version = npformat.read_magic(f)
            read_header = npformat.read_array_header_1_0 if version == (1, 0) else npformat.read_array_header_2_0
            _, _, dtype = read_header(f)
            if dtype.hasobject:
                obj = safe_loads(f.read())
            else:
                raise DatasetError(f"{path.name}: a plain array, expected a pickled dict")
        else:
            obj = safe_load(path)
    except UnsafePickleError as e:
        raise DatasetError(f"{path.name}: {e}") from None
    except (ValueError, EOFError, IndexError) as e:
        raise DatasetError(f"{path.name}: not a readable param file ({e})") from None
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.size == 1:
        obj = obj.reshape(-1)[0]
    if not isinstance(obj, dict):
        raise DatasetError(f"{path.name}: expected a dict, found {type(obj).__name__}")
    return obj


def _parse_poses(poses, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The authors' `poses`: a sequence of [world_to_camera 4x4, [fx, fy, cx, cy]] pairs (or a
    dict of arrays) -> ([V, 4, 4], [V, 4])."""
    if isinstance(poses, dict):
        w2c = np.asarray(poses.get("cameras", poses.get("w2c")), np.float64)
        k = np.asarray(poses.get("intrinsics", poses.get("K")), np.float64)
        return w2c.reshape(-1, 4, 4), k.reshape(len(w2c.reshape(-1, 16)), -1)[:, :4]
    try:
        w2c = np.stack([np.asarray(p[0], np.float64).reshape(4, 4) for p in poses])
        k = np.stack([np.asarray(p[1], np.float64).reshape(-1)[:4] for p in poses])
    except (TypeError, ValueError, IndexError) as e:
        raise DatasetError(f"{name}: poses are not [world_to_camera 4x4, [fx, fy, cx, cy]] pairs ({e})") from None
    return w2c, k


def read_params(rec: SubjectRecord) -> dict[str, np.ndarray]:
    """smpl_params [189], the named groups, cameras [V, 4, 4] (OpenCV world-to-camera) and
    intrinsics [V, 4] (fx, fy, cx, cy) of one subject, from either layout."""
    if rec.layout == "ours":
        try:
            with np.load(rec.params_path, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise DatasetError(f"{rec.params_path}: {e}") from None
        if "smpl_params" not in out or "cameras" not in out:
            raise DatasetError(f"{rec.params_path}: missing smpl_params / cameras")
        return out
    d = _load_authors_param(rec.params_path)
    if "smpl_params" not in d or "poses" not in d:
        raise DatasetError(f"{rec.params_path.name}: expected keys smpl_params and poses, found {sorted(d)}")
    vec = np.asarray(d["smpl_params"], np.float64).reshape(-1)
    out = vector_to_params(vec)
    out["smpl_params"] = vec
    out["cameras"], out["intrinsics"] = _parse_poses(d["poses"], rec.params_path.name)
    return out


def read_reference(rec: SubjectRecord) -> np.ndarray:
    """[H, W, 3] float32 reference image on white."""
    im = read_image(rec.reference_path)
    return _on_white(im.rgb, im.alpha)


def read_views(rec: SubjectRecord, views: Sequence[int] | None = None) -> np.ndarray:
    """[V, H, W, 3] float32 views (all, or the given view numbers), from PNGs or the mp4."""
    if rec.layout == "ours" and rec.meta.get("files", {}).get("views"):
        files = rec.meta["files"]["views"]
        pick = range(len(files)) if views is None else views
        out = []
        for i in pick:
            im = read_image(rec.folder / files[i])
            out.append(_on_white(im.rgb, im.alpha))
        return np.stack(out)
    vp = rec.video_path
    if vp is None or not vp.is_file():
        raise DatasetError(f"{rec.name}: no views found")
    return read_video_frames(vp, views)


def read_masks(rec: SubjectRecord, views: Sequence[int] | None = None) -> np.ndarray | None:
    """[V, H, W] float32 alpha masks (ours only; None where the layout has none)."""
    files = rec.meta.get("files", {}).get("masks") if rec.layout == "ours" else None
    if not files:
        return None
    pick = range(len(files)) if views is None else views
    return np.stack([read_image(rec.folder / files[i]).rgb[..., 0] for i in pick])


def _on_white(rgb: np.ndarray, alpha: np.ndarray | None) -> np.ndarray:
    if alpha is None:
        return rgb
    return (rgb * alpha[..., None] + (1.0 - alpha[..., None])).astype(np.float32)


def composite_on_white(rgba: np.ndarray, factor: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """[H*f, W*f, 4] straight-alpha render -> ([H, W, 3] RGB on white, [H, W] alpha), box-filtered
    down by `factor` (supersampling anti-aliasing), averaging premultiplied colour."""
    a = np.asarray(rgba, np.float32)
    rgb, alpha = a[..., :3], a[..., 3]
    pre = rgb * alpha[..., None]
    if factor > 1:
        h, w = alpha.shape[0] // factor, alpha.shape[1] // factor
        pre = pre[:h * factor, :w * factor].reshape(h, factor, w, factor, 3).mean((1, 3))
        alpha = alpha[:h * factor, :w * factor].reshape(h, factor, w, factor).mean((1, 3))
    return np.clip(pre + (1.0 - alpha[..., None]), 0, 1).astype(np.float32), np.clip(alpha, 0, 1).astype(np.float32)


# --------------------------------------------------------------------------- training dataset

def paper_views(num_views: int, front: int, rng: np.random.Generator, num_random: int = 3) -> list[int]:
    """IDOL's training views: [front, then one random view from each of num_random separate bins
    of the ring] (24 views -> bins of 8). The model's input is the reference image (or the front view)."""
    bins = np.array_split(np.arange(num_views), num_random)
    return [int(front)] + [int(rng.choice(b)) for b in bins if len(b)]


class HuGe100KDataset:
    """Multi-view training samples (torch tensors) from our layout or the authors' HuGe100K.

    item = {"name", "reference" [3, H, W], "views" [V, 3, H, W] in [0, 1] on white, "masks"
    [V, H, W] (ours; ones for HuGe100K), "view_ids" [V], "cameras" [V, 4, 4] OpenCV
    world-to-camera (SMPL-X world), "intrinsics" [V, 4] fx fy cx cy (pixels of the returned
    size), "smpl_params" [189], and the named parameter groups (global_orient, body_pose, betas, ...)}.

    views: "paper" ([front, 3 random from separate bins], random per item; seeded), "all", or a
    list of view numbers. size: (W, H) to resize to (intrinsics scaled), None = as stored."""

    def __init__(self, root: str | os.PathLike, split: str | None = "train", views: str | Sequence[int] = "paper",
                 size: tuple[int, int] | None = None, seed: int = 0):
        if split is not None and split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS} or None")
        self.root = Path(root)
        self.records = [r for r in list_subjects(self.root) if split is None or r.split == split]
        self.views = views
        self.size = size
        self.seed = int(seed)
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.records)

    def set_epoch(self, epoch: int) -> None:
        """Different random views each epoch (deterministic in seed, epoch and item)."""
        self.epoch = int(epoch)

    def __getitem__(self, i: int) -> dict:
        import torch

        rec = self.records[i]
        params = read_params(rec)
        n = int(params["cameras"].shape[0])
        front = int(rec.meta.get("front_view", 0))
        if self.views == "paper":
            ids = paper_views(n, front, np.random.default_rng([self.seed, self.epoch, i]))
        elif self.views == "all":
            ids = list(range(n))
        else:
            ids = [int(v) for v in self.views]  # type: ignore[union-attr]
        views = read_views(rec, ids)
        masks = read_masks(rec, ids)
        if masks is None:
            masks = np.ones(views.shape[:3], np.float32)
        ref = read_reference(rec)
        k = params["intrinsics"][ids].astype(np.float64).copy()
        if self.size is not None:
            views, sx, sy = _resize(views, self.size)
            masks = _resize(masks[..., None], self.size)[0][..., 0]
            ref = _resize(ref[None], self.size)[0][0]
            k[:, [0, 2]] *= sx
            k[:, [1, 3]] *= sy
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
        item = {"name": rec.name, "reference": t(ref).permute(2, 0, 1), "views": t(views).permute(0, 3, 1, 2),
                "masks": t(masks), "view_ids": torch.as_tensor(ids), "cameras": t(params["cameras"][ids]),
                "intrinsics": t(k), "smpl_params": t(params["smpl_params"])}
        for key, _ in VECTOR_LAYOUT:
            if key in params:
                item[key] = t(params[key])
        return item


def _resize(images: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, float, float]:
    """[N, H, W, C] -> [N, H', W', C] (antialiased bilinear), with the x / y scale factors."""
    import torch
    import torch.nn.functional as F

    w, h = int(size[0]), int(size[1])
    n, h0, w0, c = images.shape
    if (h0, w0) == (h, w):
        return images, 1.0, 1.0
    x = torch.as_tensor(images).permute(0, 3, 1, 2)
    y = F.interpolate(x, size=(h, w), mode="bilinear", antialias=True, align_corners=False)
    return y.permute(0, 2, 3, 1).numpy(), w / w0, h / h0
