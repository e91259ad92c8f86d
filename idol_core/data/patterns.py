"""Procedural fabric patterns and colour palettes (numpy).

Patterns are functions of 3-D rest positions (metres), not of UV coordinates, so they run
continuously across UV seams. Each returns a mix factor in [0, 1] per point (0 = the fabric's
first colour, 1 = its second), anti-aliased over about one texel (`aa`, metres).
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass
from typing import Callable

import numpy as np

PATTERNS: tuple[str, ...] = ("solid", "stripes", "checks", "dots", "noise", "camo", "print")

# Monk Skin Tone scale (Ellis Monk, 2019; the 10 published swatches, sRGB), light to dark.
MONK_SKIN_TONES: tuple[tuple[float, float, float], ...] = tuple(
    tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[misc]
    for h in ("f6ede4", "f3e7db", "f7ead0", "eadaba", "d7bd96", "a07e56", "825c43", "604134", "3a312a", "292420")
)

CLOTH_COLOURS: dict[str, tuple[float, float, float]] = {
    "black": (0.07, 0.07, 0.08), "charcoal": (0.24, 0.24, 0.26), "grey": (0.55, 0.55, 0.56),
    "white": (0.92, 0.92, 0.91), "cream": (0.92, 0.88, 0.77), "beige": (0.80, 0.72, 0.58),
    "khaki": (0.64, 0.58, 0.42), "brown": (0.40, 0.27, 0.17), "tan": (0.70, 0.54, 0.37),
    "navy": (0.11, 0.15, 0.30), "denim": (0.24, 0.34, 0.52), "light_blue": (0.58, 0.71, 0.86),
    "royal_blue": (0.16, 0.29, 0.70), "teal": (0.09, 0.44, 0.47), "olive": (0.36, 0.40, 0.22),
    "forest": (0.13, 0.30, 0.18), "mint": (0.60, 0.83, 0.71), "red": (0.74, 0.11, 0.13),
    "burgundy": (0.44, 0.09, 0.15), "pink": (0.93, 0.60, 0.70), "coral": (0.94, 0.49, 0.40),
    "orange": (0.91, 0.49, 0.14), "mustard": (0.84, 0.65, 0.17), "yellow": (0.95, 0.84, 0.30),
    "purple": (0.41, 0.23, 0.54), "lavender": (0.71, 0.63, 0.84),
}
NEUTRALS = ("black", "charcoal", "grey", "white", "cream", "beige", "khaki", "brown", "tan", "navy", "denim")

HAIR_COLOURS: dict[str, tuple[float, float, float]] = {
    "black": (0.04, 0.035, 0.03), "dark_brown": (0.15, 0.10, 0.06), "brown": (0.30, 0.19, 0.11),
    "light_brown": (0.48, 0.33, 0.19), "auburn": (0.43, 0.17, 0.08), "blond": (0.78, 0.64, 0.40),
    "platinum": (0.88, 0.84, 0.72), "grey": (0.58, 0.58, 0.57), "white": (0.84, 0.84, 0.82),
    "dyed_pink": (0.85, 0.40, 0.62), "dyed_blue": (0.20, 0.35, 0.75),
}
HAIR_WEIGHTS = {"black": 0.28, "dark_brown": 0.22, "brown": 0.16, "light_brown": 0.09, "auburn": 0.05,
                "blond": 0.09, "platinum": 0.02, "grey": 0.04, "white": 0.02, "dyed_pink": 0.015, "dyed_blue": 0.015}

EYE_COLOURS = {"brown": (0.30, 0.17, 0.08), "dark_brown": (0.14, 0.08, 0.04), "hazel": (0.45, 0.35, 0.17),
               "green": (0.28, 0.42, 0.25), "blue": (0.30, 0.45, 0.65), "grey": (0.45, 0.50, 0.52)}


def jitter_colour(rgb, rng: np.random.Generator, hue: float = 0.02, sat: float = 0.08, val: float = 0.08) -> tuple[float, float, float]:
    """A colour near `rgb` (HSV jitter), clipped to [0, 1]."""
    h, s, v = colorsys.rgb_to_hsv(*np.clip(rgb, 0, 1))
    h = (h + rng.uniform(-hue, hue)) % 1.0
    s = float(np.clip(s + rng.uniform(-sat, sat), 0, 1))
    v = float(np.clip(v + rng.uniform(-val, val), 0.02, 1))
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h, s, v))  # type: ignore[return-value]


def random_cloth_colour(rng: np.random.Generator, neutral_bias: float = 0.45) -> tuple[float, float, float]:
    """A garment colour: a neutral (probability neutral_bias), another named colour, or (15 %)
    any saturated hue; jittered."""
    u = rng.uniform()
    if u < neutral_bias:
        base = CLOTH_COLOURS[NEUTRALS[rng.integers(len(NEUTRALS))]]
    elif u < 0.85:
        names = [k for k in CLOTH_COLOURS if k not in NEUTRALS]
        base = CLOTH_COLOURS[names[rng.integers(len(names))]]
    else:
        base = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.4, 0.9), rng.uniform(0.35, 0.95))
    return jitter_colour(base, rng)


def contrast_colour(rgb, rng: np.random.Generator) -> tuple[float, float, float]:
    """A second colour that reads against `rgb` (for stripes, checks, dots, prints)."""
    for _ in range(8):
        c = random_cloth_colour(rng, neutral_bias=0.5)
        if np.abs(np.subtract(c, rgb)).sum() > 0.45:
            return c
    lum = float(np.dot(rgb, (0.3, 0.59, 0.11)))
    return CLOTH_COLOURS["white"] if lum < 0.5 else CLOTH_COLOURS["black"]


# --------------------------------------------------------------------------- noise

def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) for integer lattice points."""
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ (iz.astype(np.int64) * 83492791)
    h = (h ^ (int(seed) * 2654435761)) & 0xFFFFFFFF
    h = (h * 1103515245 + 12345) & 0x7FFFFFFF
    h = (h ^ (h >> 13)) * 1274126177 & 0x7FFFFFFF
    return (h & 0xFFFFFF).astype(np.float64) / float(0x1000000)


def value_noise(p: np.ndarray, scale: float, seed: int = 0) -> np.ndarray:
    """Smooth 3-D value noise in [0, 1] with features of about `scale` metres. p: [N, 3]."""
    q = np.asarray(p, np.float64) / scale
    i = np.floor(q).astype(np.int64)
    f = q - i
    f = f * f * (3.0 - 2.0 * f)
    out = np.zeros(len(q))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1.0 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1.0 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1.0 - f[:, 2]
                out += wx * wy * wz * _hash3(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, seed)
    return out


def fbm(p: np.ndarray, scale: float, seed: int = 0, octaves: int = 3) -> np.ndarray:
    """Fractal sum of value noise, normalised to about [0, 1]."""
    total, amp, norm = np.zeros(len(p)), 1.0, 0.0
    for o in range(octaves):
        total += amp * value_noise(p, scale / (2 ** o), seed + 17 * o)
        norm += amp
        amp *= 0.5
    return total / norm


# --------------------------------------------------------------------------- patterns

def stripes(p: np.ndarray, period: float, angle: float, duty: float = 0.5, aa: float = 0.003) -> np.ndarray:
    """Stripes in fabric coordinates p [N, 2] (u round the body part, v along it): across the
    direction (sin(angle) u + cos(angle) v); angle 0 = horizontal stripes (rings)."""
    x = p[:, 0] * np.sin(angle) + p[:, 1] * np.cos(angle)
    ph = np.mod(x / period, 1.0) * period  # position inside the period, metres
    inside = np.clip((duty * period - ph) / aa + 0.5, 0, 1) * np.clip(ph / aa + 0.5, 0, 1)
    return inside


def checks(p: np.ndarray, period: float, angle: float, aa: float = 0.003) -> np.ndarray:
    """Gingham-like checks: two perpendicular stripe sets, their overlap darkest."""
    a = stripes(p, period, angle, 0.5, aa)
    b = stripes(p, period, angle + np.pi / 2, 0.5, aa)
    return np.clip(0.5 * (a + b), 0, 1)


def dots(p: np.ndarray, spacing: float, radius: float, seed: int = 0, aa: float = 0.003) -> np.ndarray:
    """Polka dots on a (slightly jittered) square lattice in fabric coordinates p [N, 2]."""
    q = np.asarray(p, np.float64)[:, :2] / spacing
    base = np.floor(q).astype(np.int64)
    best = np.full(len(q), np.inf)
    zero = np.zeros(len(q), np.int64)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            c = base + np.array([dx, dy])
            jit = np.stack([_hash3(c[:, 0], c[:, 1], zero, seed + k) for k in range(2)], -1) - 0.5
            best = np.minimum(best, np.linalg.norm(q - (c + 0.5 + 0.3 * jit), axis=1))
    return np.clip((radius - best * spacing) / aa + 0.5, 0, 1)


def chest_print(p: np.ndarray, centre: np.ndarray, size: float, shape: int, front_z: float) -> np.ndarray:
    """A graphic on the chest, projected from the front (z > front_z): 0 ring, 1 band,
    2 star, 3 'text' blocks, 4 diamond."""
    x, y = p[:, 0] - centre[0], p[:, 1] - centre[1]
    front = p[:, 2] > front_z
    if shape == 0:
        r = np.hypot(x, y)
        m = (r < size) & ((r > 0.7 * size) | (r < 0.35 * size))
    elif shape == 1:
        m = np.abs(y) < size * 0.35
    elif shape == 2:
        r, a = np.hypot(x, y), np.arctan2(y, x)
        m = r < size * (0.55 + 0.45 * np.cos(5 * a))
    elif shape == 3:
        cols = np.floor((x + size) / (size * 0.32))
        m = (np.abs(x) < size) & (np.abs(y) < size * 0.3) & (np.mod(cols, 2) == 0)
        m |= (np.abs(x) < size * 0.8) & (np.abs(y + size * 0.55) < size * 0.1)
    else:
        m = np.abs(x) + np.abs(y) < size
    return (m & front).astype(np.float64)


@dataclass
class Field:
    """Points where colours are evaluated (texels: their rest positions p [N, 3]) and a cheap
    smooth noise: noise with features >= 2 cm is evaluated on the mesh vertices and
    interpolated (`interp`: [V] per-vertex values -> [N]), finer noise per point."""

    p: np.ndarray
    vertices: np.ndarray | None = None
    interp: Callable[[np.ndarray], np.ndarray] | None = None
    uv: np.ndarray | None = None  # [N, 2] fabric coordinates (metres): round the body part, along it

    def __len__(self) -> int:
        return len(self.p)

    def subset(self, m: np.ndarray) -> "Field":
        uv = None if self.uv is None else self.uv[m]
        if self.interp is None:
            return Field(self.p[m], uv=uv)
        parent = self.interp
        return Field(self.p[m], self.vertices, lambda v: parent(v)[m], uv)

    @property
    def fabric(self) -> np.ndarray:
        """[N, 2] fabric coordinates (x, y of the rest position when none were given)."""
        return self.uv if self.uv is not None else self.p[:, :2]

    def noise(self, scale: float, seed: int = 0, octaves: int = 1) -> np.ndarray:
        if self.interp is not None and self.vertices is not None and scale >= 0.02:
            return self.interp(fbm(self.vertices, scale, seed, octaves))
        return fbm(self.p, scale, seed, octaves)


def pattern_mix(kind: str, f: "Field | np.ndarray", params: dict, aa: float = 0.003) -> np.ndarray:
    """Mix factor [N] in [0, 1] for a pattern `kind` with its parameters (see garments.Fabric)
    at the points of `f` (a Field or an [N, 3] array)."""
    f = f if isinstance(f, Field) else Field(np.asarray(f, np.float64))
    p = f.p
    scale = float(params.get("scale", 0.04))
    angle = float(params.get("angle", 0.0))
    seed = int(params.get("seed", 0))
    if kind == "solid":
        return np.zeros(len(p))
    if kind == "stripes":
        return stripes(f.fabric, scale, angle, float(params.get("duty", 0.5)), aa)
    if kind == "checks":
        return checks(f.fabric, scale, angle, aa)
    if kind == "dots":
        return dots(f.fabric, scale, scale * float(params.get("radius", 0.25)), seed, aa)
    if kind == "noise":  # heathered / denim-like: the second colour is a lighter or darker tone
        n = f.noise(max(scale, 0.02), seed, octaves=3)
        fine = np.random.default_rng(seed).uniform(size=len(p))
        return np.clip(0.8 * n + 0.2 * fine - 0.1, 0, 1)
    if kind == "camo":
        n = f.noise(scale, seed, octaves=3)
        return np.where(n < 0.42, 0.0, np.where(n < 0.56, 0.5, 1.0))
    if kind == "print":
        c = np.asarray(params.get("centre", (0.0, 0.0, 0.0)), np.float64)
        return chest_print(p, c, float(params.get("size", 0.06)), int(params.get("shape", 0)), float(params.get("front_z", 0.03)))
    raise ValueError(f"unknown pattern {kind!r}; one of {PATTERNS}")
