"""Tolerant BVH reader and a BVH writer.

Reads any channel order, any declared channel count per joint (position, rotation, and
ignored extra channels such as scale), End Sites, CRLF / CR line ends, tabs, joint names
with spaces, braces on the same line, frames fewer or more than declared (warned). A
malformed file raises a one-line MotionError naming the line; NaN never gets through.

Conventions: rotation channels compose in the listed order (ZYX means R = Rz Ry Rx), in
degrees; position channels replace the joint's OFFSET (as Blender's importer reads them).
Units are detected from the rest skeleton's height (m, cm, mm, inches, CMU units) and the
up axis (y or z) from its extents; the result is metres, +y up (SMPL-X world).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from .. import quat as Q
from .errors import MotionError, warn
from ..limits import MAX_FPS, MAX_JOINT_DEPTH, MAX_JOINT_FRAMES, MAX_JOINTS, MAX_SOURCE_FRAMES, MIN_FPS
from .skeleton import Z_UP_TO_Y_UP, Animation, Skeleton, change_basis, rest_height, scale

MAX_BVH_BYTES = 512 << 20

# Metres per file unit. "cmu": the CMU ASF length unit (1/0.45 inch), used by cgspeed BVH.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
_UNIT_PRIOR = {"m": 0.0, "cm": 0.0, "mm": 0.1, "inch": 0.3, "cmu": 0.3}  # log-penalty for rarer units
_TYPICAL_REST_HEIGHT_M = 1.6  # toe tip to head end site of an adult rest skeleton

_CHANNEL_KINDS = {"xposition": ("pos", 0), "yposition": ("pos", 1), "zposition": ("pos", 2),
                  "xrotation": ("rot", 0), "yrotation": ("rot", 1), "zrotation": ("rot", 2)}


def detect_units(height: float) -> str:
    """Name of the unit that makes a rest skeleton of this height most like a person."""
    if not (height > 0 and math.isfinite(height)):
        return "m"
    score = {u: abs(math.log(height * s / _TYPICAL_REST_HEIGHT_M)) + _UNIT_PRIOR[u] for u, s in UNITS.items()}
    return min(score, key=score.get)


class _Tokens:
    def __init__(self, lines: list[str], source: str):
        self.items: list[tuple[str, int]] = []
        self.line_text: dict[int, str] = {}
        for no, line in enumerate(lines, 1):
            for tok in re.sub(r"([{}])", r" \1 ", line).split():
                self.items.append((tok, no))
            self.line_text[no] = line
        self.i = 0
        self.source = source

    def error(self, msg: str, line: int | None = None) -> MotionError:
        if line is None:
            line = self.items[min(self.i, len(self.items) - 1)][1] if self.items else 0
        return MotionError(f"{self.source}: line {line}: {msg}")

    def peek(self) -> str | None:
        return self.items[self.i][0] if self.i < len(self.items) else None

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.items):
            raise self.error(f"unexpected end of hierarchy, expected {what}")
        self.i += 1
        return self.items[self.i - 1]

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            raise self.error(f"expected a number for {what}, got {tok!r}", line) from None
        if not math.isfinite(v):
            raise self.error(f"non-finite {what} {tok!r}", line)
        return v

    def rest_of_line(self, line: int) -> str:
        parts = []
        while self.i < len(self.items) and self.items[self.i][1] == line and self.items[self.i][0] != "{":
            parts.append(self.items[self.i][0])
            self.i += 1
        return " ".join(parts)


def _parse_hierarchy(tok: _Tokens, notes: list[str]):
    names, parents, offsets, is_end, channels = [], [], [], [], []
    used: set[str] = set()

    def parse_joint(parent: int, kind: str, line: int, depth: int = 0) -> None:
        if depth > MAX_JOINT_DEPTH:
            raise tok.error(f"hierarchy nested over the cap of {MAX_JOINT_DEPTH} joints deep", line)
        if len(names) >= MAX_JOINTS:
            raise tok.error(f"more than the cap of {MAX_JOINTS} joints", line)
        if kind == "end":
            base = f"{names[parent]}_End"
            name = base
        else:
            name = tok.rest_of_line(line)
            if not name:
                raise tok.error(f"{kind.upper()} without a name", line)
        k = 2
        unique = name
        while unique in used:
            unique = f"{name}_{k}"
            k += 1
        if unique != name and kind != "end":
            warn(f"{tok.source}: duplicate joint name {name!r} renamed {unique!r}", notes)
        used.add(unique)
        me = len(names)
        names.append(unique)
        parents.append(parent)
        offsets.append(np.zeros(3))
        is_end.append(kind == "end")
        channels.append([])
        t, ln = tok.next("'{'")
        if t != "{":
            raise tok.error(f"expected '{{' after {kind.upper()} {unique}, got {t!r}", ln)
        while True:
            t, ln = tok.next("'}'")
            up = t.upper()
            if t == "}":
                return
            if up == "OFFSET":
                offsets[me] = np.array([tok.number("OFFSET x"), tok.number("OFFSET y"), tok.number("OFFSET z")])
            elif up == "CHANNELS":
                n = tok.number("CHANNELS count")
                if n != int(n) or n < 0:
                    raise tok.error(f"bad channel count {n}", ln)
                channels[me] = [tok.next("channel name")[0] for _ in range(int(n))]
                if kind == "end" and channels[me]:
                    raise tok.error("End Site cannot have channels", ln)
            elif up == "JOINT":
                if kind == "end":
                    raise tok.error("End Site cannot have child joints", ln)
                parse_joint(me, "joint", ln, depth + 1)
            elif up == "END":
                site, ln2 = tok.next("Site")
                if site.upper() != "SITE":
                    raise tok.error(f"expected 'End Site', got 'End {site}'", ln2)
                parse_joint(me, "end", ln2, depth + 1)
            else:
                raise tok.error(f"unexpected {t!r} in joint {unique}", ln)

    t, line = tok.next("ROOT")
    if t.upper() != "ROOT":
        raise tok.error(f"expected ROOT, got {t!r}", line)
    parse_joint(-1, "root", line)
    if tok.peek() is not None:
        t, line = tok.next("MOTION")
        if t.upper() == "ROOT":
            raise tok.error("several ROOT hierarchies in one file are not supported", line)
        raise tok.error(f"unexpected {t!r} after the hierarchy", line)
    return names, parents, np.array(offsets), np.array(is_end), channels


def _parse_frames(lines: list[str], first_line: int, n_channels: int, source: str, notes: list[str]):
    declared, frame_time, i = None, None, 0
    for _ in range(2):  # "Frames:" and "Frame Time:" in either order, colon spacing tolerated
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            break
        m = re.match(r"\s*(frames|frame\s*time)\s*:?\s*(\S+)\s*$", lines[i], re.IGNORECASE)
        if not m:
            break
        key = m.group(1).lower().replace(" ", "")
        try:
            value = float(m.group(2))
        except ValueError:
            raise MotionError(f"{source}: line {first_line + i}: bad value {m.group(2)!r} for {m.group(1)}") from None
        if key == "frames":
            declared = value
        else:
            frame_time = value
        i += 1
    if declared is None or frame_time is None:
        raise MotionError(f"{source}: line {first_line + i}: expected 'Frames: N' and 'Frame Time: dt' after MOTION")
    if not (math.isfinite(declared) and declared == int(declared) and 0 <= declared <= MAX_SOURCE_FRAMES):
        raise MotionError(f"{source}: 'Frames: {declared:g}' must be a whole number in 0..{MAX_SOURCE_FRAMES} (the cap)")
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise MotionError(f"{source}: line {first_line + i - 1}: frame time must be positive, got {frame_time}")
    if not MIN_FPS <= 1.0 / frame_time <= MAX_FPS:
        raise MotionError(f"{source}: 'Frame Time: {frame_time:g}' is {1.0 / frame_time:.3g} fps, outside "
                          f"{MIN_FPS:g}..{MAX_FPS:g} fps (the cap)")
    rows = [(first_line + k, ln.split()) for k, ln in enumerate(lines[i:], i) if ln.strip()]
    if n_channels == 0:
        return np.zeros((max(int(declared), 1), 0)), frame_time
    counts = np.array([len(r) for _, r in rows], dtype=int)
    if len(rows) and counts[-1] != n_channels and np.all(counts[:-1] == n_channels):
        warn(f"{source}: line {rows[-1][0]}: incomplete last frame ({counts[-1]} of {n_channels} values) dropped", notes)
        rows, counts = rows[:-1], counts[:-1]
    if np.any(counts != n_channels):
        bad = int(np.nonzero(counts != n_channels)[0][0])
        if counts.sum() % n_channels:
            raise MotionError(f"{source}: line {rows[bad][0]}: frame has {counts[bad]} values, expected {n_channels}")
        warn(f"{source}: frame lines are not one per line; values read as a flat stream", notes)
    flat = [v for _, r in rows for v in r]
    try:
        data = np.array(flat, dtype=float)
    except ValueError:
        for ln, r in rows:
            for v in r:
                try:
                    float(v)
                except ValueError:
                    raise MotionError(f"{source}: line {ln}: non-numeric frame value {v!r}") from None
        raise
    data = data.reshape(-1, n_channels)
    if data.shape[0] > MAX_SOURCE_FRAMES:
        raise MotionError(f"{source}: {data.shape[0]:,} frames, over the cap of {MAX_SOURCE_FRAMES:,}")
    if not np.isfinite(data).all():
        f, c = np.argwhere(~np.isfinite(data))[0]
        raise MotionError(f"{source}: frame {f} channel {c}: non-finite value (nan/inf)")
    if data.shape[0] == 0:
        raise MotionError(f"{source}: no motion frames")
    if data.shape[0] != int(declared):
        more = "more" if data.shape[0] > declared else "fewer"
        warn(f"{source}: {data.shape[0]} frames found, {more} than the {int(declared)} declared; using {data.shape[0]}", notes)
    return data, frame_time


def parse_bvh(text: str, source: str = "<bvh>") -> Animation:
    """BVH text -> Animation in the file's own units and axes (no conversion)."""
    notes: list[str] = []
    lines = text.replace("\r\n", "\n").replace("\r", "\n").lstrip("\ufeff").split("\n")
    motion_at = next((k for k, ln in enumerate(lines) if ln.strip().upper().startswith("MOTION")), None)
    if motion_at is None:
        raise MotionError(f"{source}: no MOTION section (not a BVH file?)")
    head = lines[:motion_at]
    first = next((ln.strip() for ln in head if ln.strip()), "")
    if first.upper() != "HIERARCHY":
        raise MotionError(f"{source}: line 1: expected HIERARCHY, got {first[:40]!r}")
    tok = _Tokens(head, source)
    tok.next("HIERARCHY")
    names, parents, offsets, is_end, channels = _parse_hierarchy(tok, notes)
    rest_after = lines[motion_at].strip()[len("MOTION"):].strip()
    body = ([rest_after] if rest_after else []) + lines[motion_at + 1:]
    n_ch = sum(len(c) for c in channels)
    data, frame_time = _parse_frames(body, motion_at + 2, n_ch, source, notes)
    t, n = data.shape[0], len(names)
    if t * n > MAX_JOINT_FRAMES:
        raise MotionError(f"{source}: {t:,} frames x {n} joints is over the cap of {MAX_JOINT_FRAMES:,} joint-frames")
    rotations = Q.identity(t, n)
    positions = np.broadcast_to(offsets, (t, n, 3)).copy()
    has_pos = np.zeros(n, dtype=bool)
    col = 0
    for j, chans in enumerate(channels):
        rot_axes, rot_cols = "", []
        for name in chans:
            kind = _CHANNEL_KINDS.get(name.lower())
            if kind is None:
                warn(f"{source}: channel {name!r} of joint {names[j]} ignored", notes)
            elif kind[0] == "pos":
                positions[:, j, kind[1]] = data[:, col]
                has_pos[j] = True
            else:
                rot_axes += "XYZ"[kind[1]]
                rot_cols.append(col)
            col += 1
        if rot_axes:
            rotations[:, j] = Q.from_euler(np.radians(data[:, rot_cols]), rot_axes)
    translations = positions if has_pos[1:].any() else None
    skel = Skeleton(names, np.array(parents), offsets, None, is_end)
    meta = {"source": source, "format": "bvh", "notes": notes, "channels": {names[j]: c for j, c in enumerate(channels) if c}}
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) < 1e-4 * fps:  # ".0083333" is 120 fps
        fps = float(round(fps))
    return Animation(skel, rotations, positions[:, 0].copy(), fps, translations, {}, meta)


def read_bvh(path: str | Path, units: str | float = "auto", up_axis: str = "auto") -> Animation:
    """Read a BVH file into metres, +y up. units: "auto", a name in UNITS or metres per file
    unit; up_axis: "auto", "y" or "z" (z-up files are assumed to face -y, as Blender's)."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_BVH_BYTES:
            raise MotionError(f"{path.name}: {path.stat().st_size / 2**20:.0f} MB, over the cap of "
                              f"{MAX_BVH_BYTES >> 20} MB for a BVH file")
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise MotionError(f"{path}: cannot read ({e.strerror or e})") from None
    return convert_bvh(parse_bvh(text, str(path.name)), units, up_axis)


def convert_bvh(anim: Animation, units: str | float = "auto", up_axis: str = "auto") -> Animation:
    """File units and axes -> metres, +y up."""
    _, pos = anim.skeleton.rest_world()
    ext = pos.max(0) - pos.min(0)
    if up_axis == "auto":
        up_axis = "z" if ext[2] > 1.2 * ext[1] else "y"
    if up_axis not in ("y", "z"):
        raise MotionError(f"up_axis must be 'auto', 'y' or 'z', got {up_axis!r}")
    if up_axis == "z":
        anim = change_basis(anim, Z_UP_TO_Y_UP)
    height = rest_height(anim.skeleton)
    if units == "auto":
        units = detect_units(height)
    factor = UNITS.get(units) if isinstance(units, str) else float(units)
    if factor is None or not (factor > 0):
        raise MotionError(f"unknown units {units!r}; use one of {sorted(UNITS)} or metres per unit")
    anim = scale(anim, factor)
    anim.meta.update(units=units, metres_per_unit=factor, up_axis=up_axis, rest_height_m=height * factor)
    return anim


def write_bvh(anim: Animation, path: str | Path | None = None, order: str = "ZYX", metres_per_unit: float = 1.0,
              precision: int = 6, position_joints: str = "root") -> str:
    """Write an identity-rest Animation as BVH (y up, as stored); returns the text.
    order: rotation channel order; position_joints: "root" or "all" (6 channels per joint)."""
    skel = anim.skeleton
    if not skel.has_identity_rest():
        raise MotionError("write_bvh needs identity rest rotations; use skeleton.with_identity_rest() first")
    s = 1.0 / metres_per_unit
    fmt = f"{{:.{precision}f}}"
    rot_ch = " ".join(f"{a}rotation" for a in order.upper())
    out = ["HIERARCHY"]
    cols: list[np.ndarray] = []
    euler = np.degrees(Q.to_euler(anim.rotations, order))
    pos = anim.translations if anim.translations is not None else np.broadcast_to(skel.offsets, (anim.num_frames, skel.num_joints, 3))

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        if skel.is_end[j]:
            out.append(f"{ind}End Site")
        else:
            out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skel.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET " + " ".join(fmt.format(v * s) for v in skel.offsets[j]))
        if not skel.is_end[j]:
            if j == 0 or position_joints == "all":
                out.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot_ch}")
                cols.append((anim.root_positions if j == 0 else pos[:, j]) * s)
            else:
                out.append(f"{ind}\tCHANNELS 3 {rot_ch}")
            cols.append(euler[:, j])
        for c in skel.children(j):
            emit(c, depth + 1)
        out.append(f"{ind}}}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {anim.num_frames}", f"Frame Time: {1.0 / anim.fps:.8f}"]
    data = np.concatenate(cols, axis=1) if cols else np.zeros((anim.num_frames, 0))
    out += [" ".join(fmt.format(v) for v in row) for row in data]
    text = "\n".join(out) + "\n"
    if path is not None:
        Path(path).write_text(text)
    return text
