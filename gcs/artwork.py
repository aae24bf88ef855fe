"""Artwork the project draws itself, so shipped shows need no downloaded assets.

``emblem`` is the 449 x 591 px picture of the paper's largest scenario: a sunflower with a
stem and leaves under a crescent and stars, in several colours, on a black background.
"""

from __future__ import annotations

import math
from pathlib import Path

from PIL import Image, ImageDraw

from gcs.files import atomic_path

EMBLEM_SIZE = (449, 591)


def emblem() -> Image.Image:
    w, h = EMBLEM_SIZE
    im = Image.new("RGB", (w, h), (0, 0, 0))
    d = ImageDraw.Draw(im)
    cx, cy = w // 2, 250
    # stem and leaves
    d.rectangle([cx - 9, cy, cx + 9, h - 20], fill=(40, 170, 60))
    d.polygon([(cx, 430), (cx + 150, 360), (cx + 120, 420)], fill=(60, 200, 80))
    d.polygon([(cx, 490), (cx - 150, 420), (cx - 125, 485)], fill=(60, 200, 80))
    # petals: two rings of ellipses
    for ring, (length, width, colour) in enumerate([(150, 40, (255, 170, 0)), (120, 34, (255, 220, 40))]):
        for k in range(16):
            a = 2 * math.pi * (k + 0.5 * ring) / 16
            pts = []
            for s in range(24):
                t = 2 * math.pi * s / 24
                u, v = (length / 2) * (1 + math.cos(t)), (width / 2) * math.sin(t)
                pts.append((cx + u * math.cos(a) - v * math.sin(a), cy + u * math.sin(a) + v * math.cos(a)))
            d.polygon(pts, fill=colour)
    # seed head
    d.ellipse([cx - 62, cy - 62, cx + 62, cy + 62], fill=(120, 60, 20))
    d.ellipse([cx - 40, cy - 40, cx + 40, cy + 40], fill=(170, 90, 30))
    # crescent and stars in the sky
    d.ellipse([20, 15, 100, 95], fill=(235, 235, 255))
    d.ellipse([42, 5, 122, 85], fill=(0, 0, 0))
    for sx, sy, r in [(390, 40, 14), (340, 80, 9), (420, 110, 7)]:
        star = [
            (
                sx + (r if i % 2 == 0 else r * 0.4) * math.sin(math.pi * i / 5),
                sy - (r if i % 2 == 0 else r * 0.4) * math.cos(math.pi * i / 5),
            )
            for i in range(10)
        ]
        d.polygon(star, fill=(120, 200, 255))
    return im


def write_emblem(target: Path) -> Path:
    with atomic_path(target) as tmp:
        emblem().save(tmp, format="PNG")
    return Path(target)
