"""Reading and writing PFM images (the protocol's image format) with the standard library.

Images are lists of rows, top row first; a pixel is a float (Pf) or a 3-tuple (PF).
"""
import array
import sys


def read(path):
    with open(path, "rb") as f:
        data = f.read()
    tokens, pos = [], 0
    while len(tokens) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while not data[pos:pos + 1].isspace():
            pos += 1
        tokens.append(data[start:pos].decode())
    pos += 1
    channels = {"Pf": 1, "PF": 3}[tokens[0]]
    width, height, scale = int(tokens[1]), int(tokens[2]), float(tokens[3])
    samples = array.array("f")
    samples.frombytes(data[pos:pos + 4 * width * height * channels])
    if (scale < 0) != (sys.byteorder == "little"):
        samples.byteswap()
    rows = []
    for j in range(height - 1, -1, -1):  # stored bottom to top
        row = samples[j * width * channels:(j + 1) * width * channels]
        rows.append(list(row) if channels == 1 else [tuple(row[3 * i:3 * i + 3]) for i in range(width)])
    return rows


def write(path, rows):
    height, width = len(rows), len(rows[0])
    channels = 1 if isinstance(rows[0][0], float) else 3
    samples = array.array("f")
    for row in reversed(rows):
        for v in row:
            if channels == 1:
                samples.append(v)
            else:
                samples.extend(v)
    if sys.byteorder != "little":
        samples.byteswap()
    with open(path, "wb") as f:
        f.write(("Pf" if channels == 1 else "PF").encode() + b"\n%d %d\n-1.0\n" % (width, height))
        f.write(samples.tobytes())
