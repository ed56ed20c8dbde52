#!/usr/bin/env bash
# index.html in a real browser: runs the tiny suite (plots on), opens DIR/index.html in Debian's
# headless Chromium with every host name unresolvable (the page must need no network), takes a
# screenshot and reads the DOM after load: the cells' table has a row per cell, every image
# decoded, and the page names no remote resource. Never skipped: a missing chromium is a failure
# (tools/bootstrap.sh installs it).
# usage: html_test.sh MABDI_BENCH DATA_DIR
set -euo pipefail
BIN=$1
DATA=$2
command -v chromium >/dev/null || { echo "FAIL: chromium is not installed (tools/bootstrap.sh installs it)"; exit 1; }
T=$(mktemp -d -t mabdi_html.XXXXXX)
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
"$BIN" run "$DATA/tiny_suite.json" --out "$T/out" > "$T/run.txt" || fail "run failed: $(tail -n 3 "$T/run.txt")"
PAGE="$T/out/index.html"
[ -f "$PAGE" ] || fail "no index.html"
if grep -qE "(src|href)=['\"]?(https?:)?//|url\((https?:)?//" "$PAGE"; then fail "index.html names a remote resource"; fi
CHROME=(chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking
        --disable-component-update --disable-sync --host-resolver-rules="MAP * ~NOTFOUND" --user-data-dir="$T/profile"
        --window-size=1400,1000)
timeout 120 "${CHROME[@]}" --screenshot="$T/shot.png" "file://$PAGE" > "$T/chrome.txt" 2>&1 || fail "chromium screenshot: $(tail -n 3 "$T/chrome.txt")"
[ "$(stat -c %s "$T/shot.png")" -gt 20000 ] || fail "the screenshot is too small to show the page"
/usr/bin/python3 - "$T/shot.png" <<'PY'
import struct, sys
d = open(sys.argv[1], "rb").read()
assert d[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
w, h = struct.unpack(">II", d[16:24])
assert (w, h) == (1400, 1000), f"screenshot {w}x{h}"
PY
timeout 120 "${CHROME[@]}" --virtual-time-budget=5000 --dump-dom "file://$PAGE" > "$T/dom.html" 2> "$T/chrome2.txt" || fail "chromium --dump-dom: $(tail -n 3 "$T/chrome2.txt")"
/usr/bin/python3 - "$T/dom.html" <<'PY'
import re, sys
dom = open(sys.argv[1]).read()
body = re.search(r"<body([^>]*)>", dom)
assert body, "no <body> in the DOM"
attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))
rows, images, loaded = int(attrs.get("rows", -1)), int(attrs.get("images", -1)), int(attrs.get("images-loaded", -1))
assert rows == 8, f"the cells' table has {rows} rows, expected 8 (2 runs x 4 methods)"
assert images >= 10, f"only {images} images on the page"
assert loaded == images, f"{loaded} of {images} images decoded"
assert "<table id=\"cells\">" in dom and "onclick=\"sortBy(this)\"" in dom, "no sortable table"
assert "alt=\"pareto\"" in dom, "no Pareto plot"
print(f"index.html: {rows} rows, {loaded} of {images} images decoded")
PY
# The sort: by faces (column 4) as a click on its head does; the rows come back in ascending order.
timeout 120 "${CHROME[@]}" --virtual-time-budget=5000 --dump-dom "file://$PAGE#sort=4" > "$T/sorted.html" 2> "$T/chrome3.txt" || fail "chromium --dump-dom (sorted): $(tail -n 3 "$T/chrome3.txt")"
/usr/bin/python3 - "$T/sorted.html" <<'PY'
import re, sys
dom = open(sys.argv[1]).read()
body = dom[dom.index("<tbody>"):dom.index("</tbody>")]
faces = [int(re.findall(r"<td>([^<]*)</td>", row)[4]) for row in re.findall(r"<tr[^>]*>(.*?)</tr>", body)]
assert len(faces) == 8 and faces == sorted(faces) and faces != list(reversed(sorted(faces))), f"not sorted by faces: {faces}"
assert 'data-order="asc"' in dom, "the sorted column's head is not marked"
print(f"sorted by faces: {faces}")
PY
echo "PASS"
