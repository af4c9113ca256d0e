#!/usr/bin/env python3
"""Error of an image against a reference image (both 8-bit PNGs of the same size, as
`texsim replay -o` writes them): PSNR over the RGB channels (peak 255), the largest difference
in output levels, and the number of pixels that differ in any channel.

    tests/image-diff.py REFERENCE.png IMAGE.png...

Prints one line per image: name, PSNR in dB (inf when identical), largest difference, pixels
differing / pixels. Standard library only (zlib); non-interlaced 8-bit RGB or RGBA.
"""
import math
import struct
import sys
import zlib


def read_png(path):
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise SystemExit(f"{path}: not a PNG")
    pos, idat, width = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            width, height, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or ctype not in (2, 6) or interlace:
                raise SystemExit(f"{path}: only 8-bit RGB/RGBA, non-interlaced")
            bpp = 3 if ctype == 2 else 4
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
    raw = zlib.decompress(idat)
    stride = width * bpp
    rows, prev = [], bytearray(stride)
    for y in range(height):
        f = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 255
        rows.append(line)
        prev = line
    return width, height, bpp, rows


def main():
    if len(sys.argv) < 3:
        print(__doc__.strip())
        return 2
    w, h, bpp, ref = read_png(sys.argv[1])
    for path in sys.argv[2:]:
        w2, h2, bpp2, img = read_png(path)
        if (w2, h2) != (w, h):
            raise SystemExit(f"{path}: {w2}×{h2}, reference {w}×{h}")
        se, biggest, differ = 0, 0, 0
        for y in range(h):
            a, b = ref[y], img[y]
            for x in range(w):
                d = [abs(a[x * bpp + c] - b[x * bpp2 + c]) for c in range(3)]
                m = max(d)
                if m:
                    differ += 1
                    biggest = max(biggest, m)
                    se += d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        mse = se / (3 * w * h)
        psnr = math.inf if mse == 0 else 10 * math.log10(255 * 255 / mse)
        print(f"{path}\t{psnr:.2f} dB\tmax {biggest}\t{differ}/{w * h} pixels differ")
    return 0


if __name__ == "__main__":
    sys.exit(main())
