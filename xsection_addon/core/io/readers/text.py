"""Text point clouds: PTS, XYZ, TXT, CSV.

Parsing is NumPy's C text parser (``np.loadtxt``) on 32 MB slices of the
file, never a Python loop per line; files of any size stream.

Rules (see ``docs/formats.md``):

* **Lines.** Blank lines are skipped.  Lines starting with ``#`` or ``//``
  are comments (also after the values on a line).
* **Separators.** Detected from the first data line: ``,`` if it holds one,
  else ``;``, else tab/space runs.  Decimal commas are refused.
* **Counts (PTS).** A line holding one whole number is a point count: a PTS
  file starts with one and may hold several scans, each after its own count.
  Every count must match the lines that follow it; the first count line is
  optional for XYZ/TXT/CSV.
* **Column names.** A header line of names (``x,y,z,intensity`` or a comment
  such as CloudCompare's ``//X,Y,Z,R,G,B``) names the columns: ``x y z``;
  ``i``/``intensity``/``scalar_intensity``/``reflectance``;
  ``r g b``/``red green blue``; ``nx ny nz``; anything else becomes a scalar
  field of that name.
* **Without names**, by the number of columns: 3 ``x y z``; 4 ``x y z i``;
  6 ``x y z r g b`` when columns 4–6 are whole numbers in 0..255, else
  ``x y z nx ny nz`` when they lie in [−1, 1]; 7 ``x y z i r g b`` (Leica
  PTS); 9 ``x y z r g b nx ny nz``; 10 ``x y z i r g b nx ny nz``.  PTS files
  must have 3, 4, 6, 7 or 10 columns; XYZ/TXT/CSV with another count keep
  columns 4.. as scalar fields ``col4``, ``col5``…
* Every data line must have the same number of columns; the first one that
  does not is reported with its line number.
"""
from __future__ import annotations

import io
import os
import re
from typing import Dict, List, Optional, Tuple

import numpy as np

from ...errors import XSectionError
from .stream import StreamSource

#: bytes parsed per slice
SLICE_BYTES = 32 << 20
#: files up to this size are kept in memory after the first pass
KEEP_BYTES = 512 << 20
_COMMENTS = ("#", "//")
_COUNT_RE = re.compile(rb"(?m)^[ \t]*\d+[ \t]*\r?$")
_NUM_RE = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^[-+]?(nan|inf)$", re.I)

_NAME_MAP = {"x": "x", "y": "y", "z": "z", "i": "intensity", "intensity": "intensity",
             "scalar_intensity": "intensity", "reflectance": "intensity", "r": "r", "g": "g", "b": "b",
             "red": "r", "green": "g", "blue": "b", "nx": "nx", "ny": "ny", "nz": "nz",
             "normal_x": "nx", "normal_y": "ny", "normal_z": "nz"}


def _strip_comment(line: str) -> Tuple[bool, str]:
    s = line.strip()
    for c in _COMMENTS:
        if s.startswith(c):
            return True, s[len(c):].strip()
    return False, s


def _split(line: str, delim: Optional[str]) -> List[str]:
    return [t for t in (line.split(delim) if delim else line.split())] if line else []


class TextSource(StreamSource):
    def __init__(self, path: str):
        super().__init__(path)
        self.format = os.path.splitext(path)[1].lower().lstrip(".") or "txt"
        self._name = os.path.basename(path)
        self._size = os.path.getsize(path)
        self._sniff()
        self._n = None
        self._kept = None
        self._checkpoints: List[Tuple[int, int]] = []

    # -- format detection --------------------------------------------------------
    def _fail(self, msg):
        raise XSectionError(f"{self.format.upper()} file {self._name}: {msg}")

    def _sniff(self):
        with open(self.path, "rb") as f:
            head = f.read(1 << 16)
        if b"\0" in head:
            self._fail("binary data, not text")
        text = head.decode("utf-8", errors="replace")
        lines = text.splitlines()
        if len(head) == (1 << 16) and lines:
            lines = lines[:-1]  # may be cut
        names = None
        last_comment = None
        data: List[str] = []
        offset = 0
        self._data_offset = 0
        for ln in lines:
            raw_len = len(ln.encode("utf-8", errors="replace")) + 1
            is_c, body = _strip_comment(ln)
            if not body and not is_c:
                offset += raw_len
                continue
            if is_c:
                last_comment = body
                offset += raw_len
                continue
            if not data and re.fullmatch(r"\d+", body):
                offset += raw_len  # a count line (checked while parsing)
                continue
            toks = re.split(r"[,;\s]+", body)
            if not data and names is None and toks and not any(_NUM_RE.match(t) for t in toks):
                names = body  # a header of names
                offset += raw_len
                self._data_offset = offset
                continue
            data.append(body)
            if len(data) >= 200:
                break
        if not data:
            self._fail("no data lines (x y z values) found")
        first = data[0]
        if "," in first:
            delim = ","
        elif ";" in first:
            delim = ";"
        else:
            delim = None
        if delim == ";" and re.search(r"\d,\d", first):
            self._fail("decimal commas are not supported (use '.' for decimals)")
        self._delim = delim
        ncol = len(_split(first, delim))
        if ncol < 3:
            self._fail(f"the first data line has {ncol} column(s); x y z are needed")
        self._ncol = ncol
        try:
            sample = np.loadtxt(io.StringIO("\n".join(data)), delimiter=delim, comments=_COMMENTS,
                                ndmin=2, dtype=np.float64)
        except ValueError as exc:
            self._fail(self._column_error(exc))
        if names is None and last_comment is not None:
            toks = _split(last_comment, delim)
            if len(toks) == ncol and not any(_NUM_RE.match(t) for t in toks):
                names = last_comment
        self._columns_map = self._map_columns(names, sample)

    def _map_columns(self, names: Optional[str], sample: np.ndarray) -> Dict[str, List[int]]:
        ncol = self._ncol
        if names is not None:
            toks = [t.strip().strip('"').lower() for t in _split(names, self._delim)]
            if len(toks) != ncol:
                self._fail(f"the header names {len(toks)} columns but the data lines have {ncol}")
            roles = [_NAME_MAP.get(t, t) for t in toks]
        else:
            roles = self._roles_by_count(sample)
        amap: Dict[str, List[int]] = {}
        for k, r in enumerate(roles):
            amap.setdefault(r, []).append(k)
        for c in "xyz":
            if c not in amap:
                self._fail(f"no '{c}' column (columns: {', '.join(roles)})")
        self._roles = roles
        return amap

    def _roles_by_count(self, sample) -> List[str]:
        n = self._ncol
        is_pts = self.format == "pts"

        def colour(cols):
            v = sample[:, cols]
            return bool(np.all(np.isfinite(v)) and np.all(v == np.round(v)) and v.min() >= 0 and v.max() <= 255)

        def unit(cols):
            v = sample[:, cols]
            return bool(np.all(np.isfinite(v)) and np.all(np.abs(v) <= 1.0 + 1e-6))
        base = ["x", "y", "z"]
        if n == 3:
            return base
        if n == 4:
            return base + ["intensity"]
        if n == 6:
            if colour([3, 4, 5]):
                return base + ["r", "g", "b"]
            if unit([3, 4, 5]):
                return base + ["nx", "ny", "nz"]
            self._fail("6 columns, but columns 4-6 are neither colours (0..255) nor normals (-1..1); "
                       "add a header line naming the columns")
        if n == 7:
            if not colour([4, 5, 6]):
                self._fail("7 columns (x y z i r g b), but columns 5-7 are not colours in 0..255")
            return base + ["intensity", "r", "g", "b"]
        if n == 10 and colour([4, 5, 6]):
            return base + ["intensity", "r", "g", "b", "nx", "ny", "nz"]
        if n == 9 and not is_pts and colour([3, 4, 5]):
            return base + ["r", "g", "b", "nx", "ny", "nz"]
        if is_pts:
            self._fail(f"wrong PTS column count: {n} (a PTS line holds x y z [i] [r g b]: "
                       f"3, 4, 6, 7 or 10 values)")
        return base + [f"col{k + 1}" for k in range(3, n)]

    def _column_error(self, exc, first_row: int = 0) -> str:
        m = re.search(r"changed from (\d+) to (\d+) at row (\d+)", str(exc))
        if m:
            return (f"data line {first_row + int(m.group(3))} has {m.group(2)} columns, "
                    f"expected {self._ncol}")
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return f"cannot parse the values near data line {first_row + 1}: {msg}"

    # -- parsing ----------------------------------------------------------------------
    def _slices(self, from_byte: int = None):
        """Raw byte slices cut at line ends, from ``from_byte``."""
        with open(self.path, "rb") as f:
            f.seek(self._data_offset if from_byte is None else from_byte)
            pos = f.tell()
            tail = b""
            while True:
                buf = f.read(SLICE_BYTES)
                if not buf:
                    if tail.strip():
                        yield pos, tail
                    return
                buf = tail + buf
                cut = buf.rfind(b"\n")
                if cut < 0:
                    tail = buf
                    continue
                yield pos, buf[:cut + 1]
                pos += cut + 1
                tail = buf[cut + 1:]

    def _parse(self, chunk: bytes, first_row: int, state: dict) -> np.ndarray:
        """Values of one slice (count lines removed and checked against ``state``)."""
        pieces = []
        last = 0
        rows_before = 0
        for m in _COUNT_RE.finditer(chunk):
            seg = chunk[last:m.start()]
            pieces.append(seg)
            rows_before += _rows_in(seg)
            self._count_line(self._count_of(m.group()), first_row + rows_before, state)
            last = m.end()
        pieces.append(chunk[last:])
        body = b"".join(pieces) if len(pieces) > 1 else chunk
        text = body.decode("utf-8", errors="replace")
        try:
            vals = np.loadtxt(io.StringIO(text), delimiter=self._delim, comments=_COMMENTS, ndmin=2,
                              dtype=np.float64)
        except ValueError as exc:
            self._fail(self._column_error(exc, first_row))
        if vals.size and vals.shape[1] != self._ncol:
            self._fail(f"data line {first_row + 1} has {vals.shape[1]} columns, expected {self._ncol}")
        return vals.reshape(-1, self._ncol)

    def _count_of(self, text: bytes) -> int:
        """A point-count line's number; one that no file could hold is an error."""
        digits = text.strip()
        if len(digits) > 15:
            self._fail(f"a point count line says {digits[:20].decode()}... points, more than any file holds")
        return int(digits)

    def _count_line(self, count: int, row: int, state: dict):
        if state.get("expect") is not None and row != state["expect"]:
            self._fail(f"a point count says {state['declared']} points, but "
                       f"{row - state['seg_start']} data lines follow it")
        state.update(expect=row + count, declared=count, seg_start=row)

    def _check_end(self, rows: int, state: dict):
        if state.get("expect") is not None and rows != state["expect"]:
            self._fail(f"truncated: a point count says {state['declared']} points, but "
                       f"{rows - state['seg_start']} data lines follow it")

    def _all_blocks(self):
        """Parse the whole file: yields (row, values); records checkpoints."""
        row = 0
        state: dict = {}
        # a count line before the sniffed data start belongs to the first segment
        with open(self.path, "rb") as f:
            head = f.read(self._data_offset) if self._data_offset else b""
        for m in _COUNT_RE.finditer(head):
            self._count_line(self._count_of(m.group()), 0, state)
        checkpoints = []
        for pos, chunk in self._slices():
            checkpoints.append((row, pos, dict(state)))
            vals = self._parse(chunk, row, state)
            if len(vals):
                yield row, vals
            row += len(vals)
        self._check_end(row, state)
        self._checkpoints = checkpoints
        self._n = row

    def _ensure_scanned(self):
        if self._n is not None:
            return
        keep = self._size <= KEEP_BYTES
        parts = []
        for row, vals in self._all_blocks():
            if keep:
                parts.append(vals)
        if keep:
            self._kept = np.concatenate(parts) if parts else np.zeros((0, self._ncol))

    # -- StreamSource ---------------------------------------------------------------
    def _count(self):
        self._ensure_scanned()
        return self._n

    def attribute_names(self):
        names = []
        m = self._columns_map
        if all(c in m for c in "rgb"):
            names.append("rgb")
        if all(c in m for c in ("nx", "ny", "nz")):
            names.append("normal")
        for r in self._roles:
            if r in ("x", "y", "z", "r", "g", "b", "nx", "ny", "nz") or r in names:
                continue
            names.append(r)
        return tuple(names)

    def _attrs(self, vals, attrs):
        m = self._columns_map
        out = {}
        for a in attrs:
            if a == "rgb":
                out[a] = np.clip(vals[:, [m["r"][0], m["g"][0], m["b"][0]]], 0, 255).astype(np.uint8)
            elif a == "normal":
                out[a] = vals[:, [m["nx"][0], m["ny"][0], m["nz"][0]]].astype(np.float32)
            else:
                out[a] = vals[:, m[a][0]].astype(np.float32)
        return out

    def _xyz(self, vals):
        m = self._columns_map
        return np.ascontiguousarray(vals[:, [m["x"][0], m["y"][0], m["z"][0]]])

    def _blocks(self, start=0, stop=None, attrs=()):
        self._ensure_scanned()
        n = self._n
        stop = n if stop is None else min(int(stop), n)
        if start >= stop:
            return
        if self._kept is not None:
            from .stream import BLOCK
            for a in range(start, stop, BLOCK):
                vals = self._kept[a:min(stop, a + BLOCK)]
                yield a, self._xyz(vals), self._attrs(vals, attrs)
            return
        k = max(0, int(np.searchsorted([c[0] for c in self._checkpoints], start, side="right")) - 1)
        row, pos, state = self._checkpoints[k]
        state = dict(state)
        for p, chunk in self._slices(pos):
            if row >= stop:
                break
            vals = self._parse(chunk, row, state)
            a, b = max(start, row), min(stop, row + len(vals))
            if b > a:
                sub = vals[a - row:b - row]
                yield a, self._xyz(sub), self._attrs(sub, attrs)
            row += len(vals)


def _rows_in(seg: bytes) -> int:
    """Data rows in a byte segment: lines that are neither blank nor comments."""
    if not seg:
        return 0
    lines = seg.count(b"\n") + (0 if seg.endswith(b"\n") else 1)
    skip = len(_SKIP_RE.findall(seg))
    return lines - skip


_SKIP_RE = re.compile(rb"(?m)^[ \t]*(?:#|//|\r?\n)")
