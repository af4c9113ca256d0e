#!/usr/bin/env python3
"""Make texsim's glTF test asset: tile.gltf + tile.bin + tile-color.png + tile-normal.png.

Python 3 standard library only (PNGs written with zlib). Run from anywhere:

    python3 traces/gltf/make_asset.py

What it makes (docs/scene-format.md, "kind = gltf"):
- mesh 0 "tile": a 16x16 grid (512 triangles) over x, z in [-1, 1], a dome
  y = 0.15 sin(pi u) sin(pi v), u = (x + 1)/2, v = (z + 1)/2, with NORMAL, TANGENT (w = +1:
  bitangent (n x t) w points along -v, up the image, glTF's convention) and TEXCOORD_0; material 0
  has the base colour tile-color.png (a URI) and the normal map tile-normal.png (a URI, scale 1).
- mesh 1 "markers": three quads (6 triangles), one per primitive: material 1 (an 8x8 PNG
  embedded in a buffer view, sampler clamp / mirror), material 2 (a 4x4 PNG in a data: URI),
  material 3 (no texture, baseColorFactor [0.8, 0.2, 0.1, 1]).
- nodes: 0 "root" (translation [0, 0, -0.5]) with children 1 "tile" (mesh 0, scale
  [1.5, 1, 1.5]) and 2 "markers" (mesh 1, translation [-0.45, 0.25, 0.5], scale 0.25);
  3 "camera" (camera 0: perspective, yfov 0.9, znear 0.05, aspect 1) at [0, 1.6, 2.2] looking at
  [0, 0, -0.5]. Scene 0 = nodes [0, 3].
So tile vertex 0 (u = v = 0, local (-1, 0, -1)) is at world (-1.5, 0, -2).

tile-color.png is asymmetric: red grows with u (left to right), green falls with v (top row,
v = 0, is greenest), a dark "F" in the top-left quarter, light grid lines every 8 texels.
"""

import base64
import json
import math
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))


def png(width, height, rows, channels):
    """PNG bytes of 8-bit rows (lists of channel values), colour type RGB or RGBA."""
    color_type = {3: 2, 4: 6}[channels]
    raw = b"".join(b"\x00" + bytes(r) for r in rows)

    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


# The letter F on a 5x7 grid, top row first.
F_GLYPH = ["#####", "#....", "#....", "####.", "#....", "#....", "#...."]


def color_texture(size=64):
    rows = []
    for y in range(size):
        row = []
        for x in range(size):
            r = round(40 + 200 * x / (size - 1))
            g = round(230 - 200 * y / (size - 1))
            b = 90
            if x % 8 == 0 or y % 8 == 0:
                r, g, b = (min(255, c + 50) for c in (r, g, b))
            gx, gy = (x - 4) // 4, (y - 4) // 4
            if 0 <= gx < 5 and 0 <= gy < 7 and F_GLYPH[gy][gx] == "#":
                r, g, b = 20, 20, 30
            row += [r, g, b]
        rows.append(row)
    return png(size, size, rows, 3)


def normal_texture(size=64, bumps=4):
    """Tangent-space normals of a field of round bumps (4x4 per tile, tiling), green up."""
    cell = size / bumps

    def height(x, y):
        cx = (x % cell) - cell / 2
        cy = (y % cell) - cell / 2
        r2 = (cx * cx + cy * cy) / (cell * 0.4) ** 2
        return 0.0 if r2 >= 1 else (1 - r2) ** 2 * 3.0  # in texels

    rows = []
    for y in range(size):
        row = []
        for x in range(size):
            dx = (height(x + 0.5, y) - height(x - 0.5, y))
            dy_down = (height(x, y + 0.5) - height(x, y - 0.5))
            # Green up: the y axis points up the image, so d/dy_up = -d/d(row).
            n = (-dx, dy_down, 1.0)
            length = math.sqrt(sum(c * c for c in n))
            row += [round((c / length + 1) / 2 * 255) for c in n]
        rows.append(row)
    return png(size, size, rows, 3)


def checker_png(size, squares, colors):
    rows = []
    for y in range(size):
        row = []
        for x in range(size):
            row += colors[((x * squares // size) + (y * squares // size)) % 2]
        rows.append(row)
    return png(size, size, rows, 4)


def tile_mesh(n=16, dome=0.15):
    pos, nor, tan, uv = [], [], [], []
    for j in range(n + 1):
        for i in range(n + 1):
            u, v = i / n, j / n
            h = dome * math.sin(math.pi * u) * math.sin(math.pi * v)
            hu = dome * math.pi * math.cos(math.pi * u) * math.sin(math.pi * v)
            hv = dome * math.pi * math.sin(math.pi * u) * math.cos(math.pi * v)
            pos.append((2 * u - 1, h, 2 * v - 1))
            # dP/du = (2, hu, 0), dP/dv = (0, hv, 2); normal = dP/dv x dP/du (up).
            nx, ny, nz = -2 * hu, 4.0, -2 * hv
            ln = math.sqrt(nx * nx + ny * ny + nz * nz)
            nor.append((nx / ln, ny / ln, nz / ln))
            lt = math.sqrt(4 + hu * hu)
            tan.append((2 / lt, hu / lt, 0.0, 1.0))
            uv.append((u, v))
    idx = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            idx += [a, d, c, a, c, b]  # counter-clockwise seen from above (+y)
    return pos, nor, tan, uv, idx


def quad(x0, z0, size):
    pos = [(x0, 0, z0), (x0 + size, 0, z0), (x0 + size, 0, z0 + size), (x0, 0, z0 + size)]
    nor = [(0, 1, 0)] * 4
    uv = [(0, 0), (2, 0), (2, 2), (0, 2)]  # beyond [0, 1]: shows the sampler's wraps
    return pos, nor, uv, [0, 3, 2, 0, 2, 1]


class Buffer:
    def __init__(self):
        self.data = bytearray()
        self.views = []
        self.accessors = []

    def view(self, payload, target=None):
        while len(self.data) % 4:
            self.data.append(0)
        v = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(payload)}
        if target:
            v["target"] = target
        self.data += payload
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, values, kind, bounds=False):
        comps = {"VEC2": 2, "VEC3": 3, "VEC4": 4, "SCALAR": 1}[kind]
        if kind == "SCALAR":
            payload = struct.pack("<%dH" % len(values), *values)
            ctype, target = 5123, 34963
        else:
            flat = [c for v in values for c in v]
            payload = struct.pack("<%df" % len(flat), *flat)
            ctype, target = 5126, 34962
        a = {"bufferView": self.view(payload, target), "componentType": ctype,
             "count": len(values), "type": kind}
        if bounds:
            a["min"] = [min(v[k] for v in values) for k in range(comps)]
            a["max"] = [max(v[k] for v in values) for k in range(comps)]
        self.accessors.append(a)
        return len(self.accessors) - 1


def main():
    buf = Buffer()
    pos, nor, tan, uv, idx = tile_mesh()
    tile_prim = {
        "attributes": {
            "POSITION": buf.accessor(pos, "VEC3", bounds=True),
            "NORMAL": buf.accessor(nor, "VEC3"),
            "TANGENT": buf.accessor(tan, "VEC4"),
            "TEXCOORD_0": buf.accessor(uv, "VEC2"),
        },
        "indices": buf.accessor(idx, "SCALAR"),
        "material": 0,
        "mode": 4,
    }
    marker_prims = []
    for k, (x0, z0) in enumerate([(0.0, 0.0), (1.2, 0.0), (2.4, 0.0)]):
        p, n_, u_, i_ = quad(x0, z0, 1.0)
        marker_prims.append({
            "attributes": {
                "POSITION": buf.accessor(p, "VEC3", bounds=True),
                "NORMAL": buf.accessor(n_, "VEC3"),
                "TEXCOORD_0": buf.accessor(u_, "VEC2"),
            },
            "indices": buf.accessor(i_, "SCALAR"),
            "material": 1 + k,
            "mode": 4,
        })
    embedded = checker_png(8, 2, [[250, 250, 250, 255], [30, 60, 200, 255]])
    embedded_view = buf.view(embedded)
    data_uri_png = checker_png(4, 2, [[250, 200, 0, 255], [0, 120, 60, 255]])
    while len(buf.data) % 4:
        buf.data.append(0)

    doc = {
        "asset": {"version": "2.0", "generator": "texsim traces/gltf/make_asset.py"},
        "scene": 0,
        "scenes": [{"name": "tile-scene", "nodes": [0, 3]}],
        "nodes": [
            {"name": "root", "translation": [0, 0, -0.5], "children": [1, 2]},
            {"name": "tile", "mesh": 0, "scale": [1.5, 1, 1.5]},
            {"name": "markers", "mesh": 1, "translation": [-0.45, 0.25, 0.5],
             "scale": [0.25, 0.25, 0.25]},
            {"name": "camera", "camera": 0, "translation": [0, 1.6, 2.2],
             "rotation": [math.sin(-math.atan2(1.6, 2.7) / 2), 0, 0,
                          math.cos(-math.atan2(1.6, 2.7) / 2)]},
        ],
        "cameras": [{"type": "perspective", "perspective": {
            "yfov": 0.9, "znear": 0.05, "zfar": 100.0, "aspectRatio": 1.0}}],
        "meshes": [{"name": "tile", "primitives": [tile_prim]},
                   {"name": "markers", "primitives": marker_prims}],
        "materials": [
            {"name": "tile", "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 0}, "metallicFactor": 0.0,
                "roughnessFactor": 1.0},
             "normalTexture": {"index": 1, "scale": 1.0}},
            {"name": "marker-embedded", "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 2}, "metallicFactor": 0.0}},
            {"name": "marker-data-uri", "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 3}, "metallicFactor": 0.0}},
            {"name": "paint", "pbrMetallicRoughness": {
                "baseColorFactor": [0.8, 0.2, 0.1, 1.0], "metallicFactor": 0.0}},
        ],
        "textures": [
            {"sampler": 0, "source": 0},
            {"sampler": 0, "source": 1},
            {"sampler": 1, "source": 2},
            {"sampler": 0, "source": 3},
        ],
        "samplers": [
            {"wrapS": 10497, "wrapT": 10497},  # repeat, repeat
            {"wrapS": 33071, "wrapT": 33648},  # clamp to edge, mirrored repeat
        ],
        "images": [
            {"uri": "tile-color.png"},
            {"uri": "tile-normal.png"},
            {"bufferView": embedded_view, "mimeType": "image/png"},
            {"uri": "data:image/png;base64," + base64.b64encode(data_uri_png).decode()},
        ],
        "buffers": [{"uri": "tile.bin", "byteLength": len(buf.data)}],
        "bufferViews": buf.views,
        "accessors": buf.accessors,
    }
    with open(os.path.join(HERE, "tile.bin"), "wb") as f:
        f.write(buf.data)
    with open(os.path.join(HERE, "tile.gltf"), "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    with open(os.path.join(HERE, "tile-color.png"), "wb") as f:
        f.write(color_texture())
    with open(os.path.join(HERE, "tile-normal.png"), "wb") as f:
        f.write(normal_texture())


if __name__ == "__main__":
    main()
