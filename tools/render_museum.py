"""Render a museum file's CAD map to a PNG, to check a hall by eye (the view of Fig. 18, §4.1.2).

    .venv/bin/python tools/render_museum.py bonn -o /tmp/bonn.png

Walls and exhibits dark, glass cases and metal plates blue, outside the operational boundary light
grey with the boundary in red, hazard areas hatched orange, approach poses as arrows (viewpoints
small), stools as circles, home as a green arrow in a ring, scene cameras as purple wedges.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.museum import Museum, cad_map, load_museum, museum_path  # noqa: E402

_BG = (255, 255, 255)
_OUTSIDE = (222, 222, 222)
_VISIBLE = (40, 40, 40)
_INVISIBLE = (60, 110, 220)
_BOUNDARY = (220, 30, 30)
_HAZARD = (245, 140, 20)
_APPROACH = (0, 140, 60)
_VIEW = (120, 170, 120)
_STOOL = (150, 80, 20)
_CAMERA = (140, 40, 170)


class _Canvas:
    """World metres -> image pixels (y flipped so that world y points up)."""

    def __init__(self, x0: float, y0: float, x1: float, y1: float, scale: float) -> None:
        self.x0, self.y1, self.scale = x0, y1, scale
        self.size = (int(math.ceil((x1 - x0) * scale)), int(math.ceil((y1 - y0) * scale)))

    def px(self, x: float, y: float) -> tuple[float, float]:
        return ((x - self.x0) * self.scale, (self.y1 - y) * self.scale)

    def poly(self, pts: np.ndarray) -> list[tuple[float, float]]:
        return [self.px(float(x), float(y)) for x, y in pts]


def render(museum: Museum, resolution: float = 0.05, scale: float = 30.0) -> Image.Image:
    """The CAD map of `museum` with its annotations, `scale` pixels per metre."""
    cad = cad_map(museum, resolution=resolution)
    x0, x1, y0, y1 = cad.grid.extent
    cv = _Canvas(x0, y0, x1, y1, scale)
    rgb = np.empty((*cad.grid.shape, 3), dtype=np.uint8)
    rgb[:] = _BG
    rgb[cad.outside] = _OUTSIDE
    rgb[cad.invisible] = _INVISIBLE
    rgb[cad.visible] = _VISIBLE
    img = Image.fromarray(rgb[::-1]).resize(cv.size, Image.NEAREST).convert("RGBA")
    _hatch(img, cv, museum)
    draw = ImageDraw.Draw(img)
    font = _font(max(10, int(scale * 0.45)))
    small = _font(max(8, int(scale * 0.3)))
    draw.polygon(cv.poly(museum.boundary), outline=_BOUNDARY, width=2)
    for s in museum.stools:
        cx, cy = cv.px(*s.position)
        r = s.radius * scale
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=_STOOL, width=2)
    for e in museum.exhibits:
        for v in e.viewpoints:
            _arrow(draw, cv, v, 0.35, _VIEW, 1)
        _arrow(draw, cv, e.approach, 0.6, _APPROACH, 3)
        cx, cy = cv.px(*e.position)
        draw.text((cx, cy), e.id, fill=(255, 220, 0) if len(e.footprint) else (0, 0, 0), font=font,
                  anchor="mm", stroke_width=2, stroke_fill=(0, 0, 0) if len(e.footprint) else (255, 255, 255))
    for h in museum.hazards:
        cx, cy = cv.px(*h.polygon.mean(axis=0))
        draw.text((cx, cy), h.id, fill=(120, 50, 0), font=small, anchor="mm")
    for c in museum.cameras:
        _wedge(draw, cv, c.pose, c.fov)
    hx, hy = cv.px(*museum.home[:2])
    r = 0.45 * scale
    draw.ellipse([hx - r, hy - r, hx + r, hy + r], outline=_APPROACH, width=2)
    _arrow(draw, cv, museum.home, 0.6, _APPROACH, 3)
    title = f"{museum.name}  ({Path(museum.path).name}, {resolution:g} m cells, 1 m = {scale:g} px)"
    draw.text((6, 6), title, fill=(0, 0, 0), font=font)
    _scale_bar(draw, cv, font)
    return img.convert("RGB")


def _hatch(img: Image.Image, cv: _Canvas, museum: Museum) -> None:
    """Orange diagonal hatching inside every hazard polygon."""
    w, h = img.size
    lines = Image.new("RGBA", img.size, (0, 0, 0, 0))
    ld = ImageDraw.Draw(lines)
    step = max(6, int(cv.scale * 0.3))
    for k in range(-h, w, step):
        ld.line([(k, h), (k + h, 0)], fill=(*_HAZARD, 255), width=2)
    mask = Image.new("L", img.size, 0)
    md = ImageDraw.Draw(mask)
    for hz in museum.hazards:
        md.polygon(cv.poly(hz.polygon), fill=255)
    img.paste(lines, (0, 0), Image.fromarray(np.minimum(np.asarray(mask), np.asarray(lines)[..., 3])))
    d = ImageDraw.Draw(img)
    for hz in museum.hazards:
        d.polygon(cv.poly(hz.polygon), outline=_HAZARD, width=2)


def _arrow(draw: ImageDraw.ImageDraw, cv: _Canvas, pose: tuple[float, ...], length: float, colour, width: int
           ) -> None:
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    tip = (x + length * c, y + length * s)
    head = 0.35 * length
    left = (tip[0] - head * math.cos(th - 0.5), tip[1] - head * math.sin(th - 0.5))
    right = (tip[0] - head * math.cos(th + 0.5), tip[1] - head * math.sin(th + 0.5))
    draw.line([cv.px(x, y), cv.px(*tip)], fill=colour, width=width)
    draw.polygon([cv.px(*tip), cv.px(*left), cv.px(*right)], fill=colour)


def _wedge(draw: ImageDraw.ImageDraw, cv: _Canvas, pose: tuple[float, ...], fov: float) -> None:
    x, y, th = pose
    reach = 1.5
    pts = [(x, y), (x + reach * math.cos(th - fov / 2), y + reach * math.sin(th - fov / 2)),
           (x + reach * math.cos(th + fov / 2), y + reach * math.sin(th + fov / 2))]
    draw.polygon([cv.px(*p) for p in pts], outline=_CAMERA, width=2)


def _scale_bar(draw: ImageDraw.ImageDraw, cv: _Canvas, font) -> None:
    w, h = cv.size
    x, y = 10, h - 14
    for k in range(5):
        draw.rectangle([x + k * cv.scale, y, x + (k + 1) * cv.scale, y + 6],
                       fill=(0, 0, 0) if k % 2 == 0 else (255, 255, 255), outline=(0, 0, 0))
    draw.text((x + 5 * cv.scale + 6, y + 3), "5 m", fill=(0, 0, 0), font=font, anchor="lm")


def _font(size: int):
    for name in ("DejaVuSans-Bold.ttf", "DejaVuSans.ttf", "LiberationSans-Bold.ttf"):
        try:
            return ImageFont.truetype(name, size)
        except OSError:
            continue
    return ImageFont.load_default()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("museum", help='"bonn", "carnegie" or a path to a museum .toml file')
    ap.add_argument("-o", "--output", required=True, help="PNG file to write")
    ap.add_argument("--resolution", type=float, default=0.05, help="CAD map cell size, m")
    ap.add_argument("--scale", type=float, default=30.0, help="pixels per metre")
    args = ap.parse_args(argv)
    museum = load_museum(museum_path(args.museum))
    render(museum, args.resolution, args.scale).save(args.output)
    print(f"{args.output}: {museum.name}, {len(museum.exhibits)} exhibits")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
