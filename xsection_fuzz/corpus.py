"""Regression files: failing cases stored under ``tests/fuzz_corpus/`` and replayed by
``tests/test_fuzz.py``.

A regression file is one :class:`~.cases.Case` as JSON (inputs zlib + base64, paths
that are not ASCII in base64), with what it did when it was found (``found``; ``on``:
which code it was found on, when that is not the code it was stored from).  Every
file must pass: the files of failures in the LAS/LAZ/COPC readers and the spatial
index were once marked ``owner: "io"`` and replayed as expected failures until their
validation landed; now they hold ``owner: ""`` like the rest, and :func:`owner` only
tells which part of the code a failure is in (the benchmark counts them apart).
The file name is the failure's signature, so the same failure is stored once.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
from typing import Iterator, List, Tuple

from .cases import Case
from .inputs import LAS_FORMATS
from .runner import Outcome

CORPUS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "fuzz_corpus")
#: the modules of the LAS/LAZ/COPC readers and the spatial index
IO_MODULES = ("readers/las.py", "core/io/index.py", "readers/stream.py", "laspy/", "lazrs")


def traceback_head(stderr: str) -> str:
    """The first line that says what went wrong: the exception line of a traceback,
    a panic message, else the last line."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    for ln in lines:
        if "panicked at" in ln or "memory allocation of" in ln:
            return ln.strip()[:200]
    if "Traceback (most recent call last)" in stderr:
        for ln in reversed(lines):
            if not ln.startswith(" ") and not ln.startswith("Traceback"):
                return ln.strip()[:200]
    return lines[-1][:200] if lines else ""


def deepest_frame(stderr: str) -> str:
    """``module.py:line`` of the last xsection frame of a traceback, else the last frame."""
    frames = re.findall(r'File "([^"]+)", line (\d+)', stderr)
    own = [f for f in frames if "xsection_addon" in f[0]]
    pick = (own or frames or [("", "")])[-1]
    return f"{pick[0].split('xsection_addon/')[-1].split('site-packages/')[-1]}:{pick[1]}" if pick[0] else ""


def owner(case: Case, out: Outcome) -> str:
    """``io`` when the failure is in the LAS/LAZ/COPC readers or the spatial index, else ``""``."""
    frames = re.findall(r'File "([^"]+)"', out.stderr)
    if any(m in f for f in frames for m in IO_MODULES) or "panicked at" in out.stderr:
        return "io"
    if case.fmt in LAS_FORMATS and (not frames or out.signal or out.timeout or "memory" in out.kinds):
        return "io"
    return ""


def signature(case: Case, out: Outcome) -> str:
    """What makes two failures the same: command, format, kinds, and where it broke."""
    kind = out.kinds[0] if out.kinds else "ok"
    where = deepest_frame(out.stderr)
    head = traceback_head(out.stderr)
    head = re.sub(r"'[^']*'|\"[^\"]*\"|/\S+|\d+(\.\d+)?(e[-+]?\d+)?", "#", head)[:80]
    detail = re.sub(r"'[^']*'|\d+", "#", out.failures[0])[:60] if out.failures else ""
    return f"{case.command}|{case.fmt}|{kind}|{where}|{head if where or kind == 'traceback' else detail}"


def file_name(case: Case, out: Outcome) -> str:
    sig = signature(case, out)
    h = hashlib.sha1(sig.encode()).hexdigest()[:10]
    kind = out.kinds[0] if out.kinds else "ok"
    return f"{case.command}-{case.fmt or 'none'}-{kind}-{h}.json"


def store(case: Case, out: Outcome, folder: str = CORPUS) -> Tuple[str, bool]:
    """Write the regression file of a failing case; ``(path, new)``."""
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, file_name(case, out))
    if os.path.exists(path):
        return path, False
    doc = case.to_json()
    doc["found"] = {"failures": out.failures, "status": out.status, "stderr_head": traceback_head(out.stderr),
                    "where": deepest_frame(out.stderr), "signature": signature(case, out)}
    doc["owner"] = ""                  # nothing is stored as an expected failure
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(doc, fh, indent=1, sort_keys=True)
        fh.write("\n")
    os.replace(tmp, path)
    return path, True


def load(folder: str = CORPUS) -> Iterator[Tuple[str, Case, dict]]:
    """``(file name, case, document)`` of every regression file, sorted by name."""
    if not os.path.isdir(folder):
        return
    for name in sorted(os.listdir(folder)):
        if name.endswith(".json"):
            with open(os.path.join(folder, name)) as fh:
                doc = json.load(fh)
            yield name, Case.from_json(doc), doc


def names(folder: str = CORPUS) -> List[str]:
    return [n for n, _, _ in load(folder)]
