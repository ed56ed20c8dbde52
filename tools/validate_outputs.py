#!/usr/bin/env python3
"""Checks that every result file under DIR is complete and valid (the kill test's oracle).

usage: validate_outputs.py DIR   -- prints one line per bad file and exits 1 if there is one.
  *.json  parses; report.json has a schema and a status, summary.json a runs list
  *.ply   binary PLY (the harness's layout): its size is exactly the header's counts' size
  *.png   the signature, every chunk's CRC, and IEND at the end
Temporaries (*.tmp, *.tmp.png) are what a kill may leave; they are counted, not checked.
"""
import json
import os
import struct
import sys
import zlib


def check_json(path):
    with open(path) as f:
        j = json.load(f)
    name = os.path.basename(path)
    if name == "report.json" and not ("schema" in j and "status" in j and "methods" in j):
        return "report without schema, status or methods"
    if name == "summary.json" and not isinstance(j.get("runs"), list):
        return "summary without runs"
    return None


def check_ply(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        return "no PLY header"
    header = data[:end].decode("ascii", "replace").split("\n")
    counts = {}
    for line in header:
        p = line.split()
        if len(p) == 3 and p[0] == "element":
            counts[p[1]] = int(p[2])
    if "binary_little_endian" not in header[1]:
        return None
    want = end + len(b"end_header\n") + 12 * counts.get("vertex", 0) + 13 * counts.get("face", 0)
    return None if len(data) == want else "size %d, the header says %d" % (len(data), want)


def check_png(path):
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "no PNG signature"
    pos, last = 8, None
    while pos + 8 <= len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        crc = data[pos + 8 + n:pos + 12 + n]
        if len(body) != n or len(crc) != 4 or struct.unpack(">I", crc)[0] != zlib.crc32(kind + body) & 0xFFFFFFFF:
            return "chunk %r cut or corrupt" % kind
        pos += 12 + n
        last = kind
    return None if last == b"IEND" and pos == len(data) else "no IEND at the end"


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    bad, checked, temporaries = [], 0, 0
    for root, _, files in os.walk(sys.argv[1]):
        for name in files:
            path = os.path.join(root, name)
            if ".tmp" in name:
                temporaries += 1
                continue
            check = {".json": check_json, ".ply": check_ply, ".png": check_png}.get(os.path.splitext(name)[1])
            if not check:
                continue
            checked += 1
            try:
                why = check(path)
            except Exception as e:  # noqa: BLE001 -- any failure to read is a bad file
                why = "%s: %s" % (type(e).__name__, e)
            if why:
                bad.append("%s: %s" % (path, why))
    for b in bad:
        print("BAD " + b)
    print("checked %d files, %d bad, %d temporaries left" % (checked, len(bad), temporaries))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
