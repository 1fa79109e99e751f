"""Running a case and judging what it did.

:class:`Runner` materialises a :class:`~.cases.Case` in a fresh sandbox folder,
runs it — in a fork of a pre-loaded server (:mod:`.server`, the default: a few
milliseconds a case) or as ``python -m xsection_addon`` (``mode="exec"``) — with a
memory cap and a timeout, and :func:`judge` checks the promise of docs/cli.md:

* the exit status is 0 or 2 (no signal: no segfault, no abort; no hang);
* stderr holds ``warning: …`` lines and, with status 2, exactly one ``error: …``
  line — no traceback, no ``RuntimeWarning`` or other stray line;
* no out-of-memory (the cap is hit only by a case that asked for too much);
* every JSON file in the sandbox is strict JSON (no NaN / Infinity);
* a failure changed nothing in the sandbox; a success changed only what the case
  may write (its outputs, and the folders leading to them), left no temporary
  file, and kept every protected path (user files, folders named by a damaged
  index.json).
"""
from __future__ import annotations

import base64
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from typing import Dict, List, Optional

from .cases import Case

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEMORY_CAP = 4 << 30
TIMEOUT = 30.0
#: failure kinds, in the order a case is classified
KINDS = ("hang", "signal", "memory", "traceback", "status", "stderr", "partial", "outside", "temporary",
         "json")
OOM_MARKERS = ("MemoryError", "out of memory", "Insufficient memory", "bad_alloc", "memory allocation of",
               "Cannot allocate memory", "capacity overflow")


@dataclass
class Outcome:
    status: int
    signal: int
    timeout: bool
    seconds: float
    maxrss_kb: int
    stdout: str
    stderr: str
    failures: List[str] = field(default_factory=list)     # "kind: detail"

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def kinds(self) -> List[str]:
        return [f.split(":", 1)[0] for f in self.failures]


def _snapshot(root: str) -> Dict[bytes, tuple]:
    """path (bytes, relative) -> (type, size, digest) of everything under ``root``."""
    snap = {}
    broot = os.fsencode(root)
    for d, dirs, files in os.walk(broot):
        for n in dirs:
            p = os.path.join(d, n)
            snap[os.path.relpath(p, broot)] = ("d", 0, b"")
        for n in files:
            p = os.path.join(d, n)
            try:
                st = os.lstat(p)
                with open(p, "rb") as fh:
                    dig = hashlib.blake2b(fh.read(), digest_size=12).digest()
            except OSError:
                st, dig = None, b"?"
            snap[os.path.relpath(p, broot)] = ("f", st.st_size if st else -1, dig)
    return snap


def _within(path: bytes, roots: List[bytes]) -> bool:
    for r in roots:
        if path == r or path.startswith(r.rstrip(b"/") + b"/"):
            return True
    return False


def _ancestors(roots: List[bytes]) -> set:
    out = set()
    for r in roots:
        p = os.path.dirname(r.rstrip(b"/"))
        while p:
            out.add(p)
            p = os.path.dirname(p)
    return out


def _strict_json_problem(data: bytes) -> Optional[str]:
    def bad(token):
        raise ValueError(f"non-strict JSON token {token}")
    try:
        json.loads(data.decode("utf-8"), parse_constant=bad)
    except (ValueError, UnicodeDecodeError) as exc:
        return str(exc)[:120]
    return None


def judge(case: Case, out: Outcome, before: Dict[bytes, tuple], after: Dict[bytes, tuple], sandbox: str) -> None:
    """Fill ``out.failures`` (see the module docstring)."""
    f = out.failures
    err = out.stderr
    if out.timeout:
        f.append(f"hang: still running after {out.seconds:.0f} s")
    elif out.signal:
        f.append(f"signal: killed by signal {out.signal}")
    if any(m in err for m in OOM_MARKERS) or out.maxrss_kb * 1024 > MEMORY_CAP:
        f.append("memory: " + next((ln for ln in err.splitlines() if any(m in ln for m in OOM_MARKERS)),
                                   f"peak {out.maxrss_kb // 1024} MB"))
    if "Traceback (most recent call last)" in err or "panicked at" in err:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        f.append("traceback: " + (lines[-1][:200] if lines else ""))
    if not out.timeout and not out.signal and out.status not in (0, 2):
        f.append(f"status: exit status {out.status}")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    stray = [ln for ln in lines if not ln.startswith(("error: ", "warning: "))]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    if not any(k in f[0] for k in ("traceback", "hang", "signal")) if f else True:
        if stray:
            f.append("stderr: stray line " + stray[0][:160])
        if out.status == 2 and len(errors) != 1:
            f.append(f"stderr: {len(errors)} error lines")
        if out.status == 0 and errors:
            f.append("stderr: an error line on success")
    outputs = [os.fsencode(o) for o in case.outputs]
    changed = sorted(p for p in set(before) | set(after) if before.get(p) != after.get(p))
    if out.status != 0 and not out.timeout:
        if changed:
            f.append(f"partial: a failed run changed {os.fsdecode(changed[0])!r}"
                     + (f" (+{len(changed) - 1} more)" if len(changed) > 1 else ""))
    elif out.status == 0:
        allowed_dirs = _ancestors(outputs)
        outside = [p for p in changed if not _within(p, outputs)
                   and not (after.get(p, ("",))[0] == "d" and p in allowed_dirs)]
        if outside:
            f.append(f"outside: wrote {os.fsdecode(outside[0])!r} outside its outputs")
        temp = [p for p in after if b".partial" in p or os.path.basename(p).startswith(b".xs-")]
        if temp:
            f.append(f"temporary: left {os.fsdecode(temp[0])!r}")
    for p in case.protected:
        bp = os.fsencode(p)
        if before.get(bp) is not None and before.get(bp) != after.get(bp):
            f.append(f"outside: changed or removed the protected {p!r}")
    for p, meta in after.items():
        if meta[0] == "f" and p.endswith(b".json") and before.get(p) != meta:
            with open(os.path.join(os.fsencode(sandbox), p), "rb") as fh:
                problem = _strict_json_problem(fh.read())
            if problem:
                f.append(f"json: {os.fsdecode(p)}: {problem}")


class Runner:
    """Runs cases, each in a fresh sandbox under ``workdir`` (a temporary folder by default)."""

    def __init__(self, mode: str = "fork", workdir: Optional[str] = None, timeout: float = TIMEOUT,
                 mem: int = MEMORY_CAP, keep: bool = False, target: Optional[str] = None):
        self.mode = mode
        #: a checkout whose xsection_addon runs the cases (default: this one), e.g. an older commit
        self.target = target
        self.pythonpath = os.pathsep.join([p for p in (target, ROOT) if p])
        self.timeout = timeout
        self.mem = mem
        self.keep = keep
        self._own_workdir = workdir is None
        self.workdir = workdir or tempfile.mkdtemp(prefix="xsfuzz-run-")
        self.count = 0
        self._server = None

    # -- the server ------------------------------------------------------------
    def _start(self):
        env = dict(os.environ, PYTHONPATH=self.pythonpath + os.pathsep + os.environ.get("PYTHONPATH", ""),
                   MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1", XSECTION_FUZZ_TARGET=self.target or "")
        self._server = subprocess.Popen([sys.executable, "-m", "xsection_fuzz.server"], cwd=ROOT, env=env,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        ready = self._server.stdout.readline()
        if not ready.strip():
            raise RuntimeError("the fuzz server did not start")

    def close(self):
        if self._server is not None:
            self._server.stdin.close()
            self._server.wait(timeout=30)
            self._server = None
        if self._own_workdir and not self.keep:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- a case ------------------------------------------------------------------
    def materialise(self, case: Case, sandbox: str) -> None:
        for d in case.dirs:
            os.makedirs(os.path.join(os.fsencode(sandbox), os.fsencode(d)), exist_ok=True)
        for rel, data in case.files.items():
            p = os.path.join(os.fsencode(sandbox), os.fsencode(rel))
            os.makedirs(os.path.dirname(p), exist_ok=True)
            with open(p, "wb") as fh:
                fh.write(data.replace(b"{SANDBOX}", os.fsencode(sandbox)))

    def run(self, case: Case) -> Outcome:
        self.count += 1
        sandbox = os.path.join(self.workdir, f"case{self.count}")
        logs = os.path.join(self.workdir, f"case{self.count}.log")
        os.makedirs(sandbox)
        os.makedirs(logs)
        try:
            self.materialise(case, sandbox)
            before = _snapshot(sandbox)
            env = {"XSECTION_CACHE": os.path.join(sandbox, "w", "cache"), "MPLBACKEND": "Agg",
                   "XSECTION_INDEX": "never", **case.env}
            res = self._exec(case.argv, sandbox, env, logs) if self.mode == "exec" else \
                self._fork(case.argv, sandbox, env, logs)
            with open(os.path.join(logs, "stdout"), "rb") as fh:
                stdout = fh.read().decode("utf-8", "replace")
            with open(os.path.join(logs, "stderr"), "rb") as fh:
                stderr = fh.read().decode("utf-8", "replace")
            out = Outcome(res["status"], res["signal"], res["timeout"], res["seconds"], res["maxrss_kb"],
                          stdout, stderr)
            judge(case, out, before, _snapshot(sandbox), sandbox)
            return out
        finally:
            if not self.keep:
                shutil.rmtree(sandbox, ignore_errors=True)
                shutil.rmtree(logs, ignore_errors=True)

    def _fork(self, argv, cwd, env, logs) -> dict:
        if self._server is None or self._server.poll() is not None:
            self._start()
        b = lambda s: base64.b64encode(os.fsencode(s)).decode()  # noqa: E731
        req = {"argv": [b(a) for a in argv], "cwd": b(cwd), "env": env, "stdout": b(os.path.join(logs, "stdout")),
               "stderr": b(os.path.join(logs, "stderr")), "timeout": self.timeout, "mem": self.mem}
        self._server.stdin.write(json.dumps(req) + "\n")
        self._server.stdin.flush()
        line = self._server.stdout.readline()
        if not line:
            self._server = None
            raise RuntimeError("the fuzz server died")
        return json.loads(line)

    def _exec(self, argv, cwd, env, logs) -> dict:
        import resource
        import time

        def limit():
            os.setsid()
            if self.mem:
                resource.setrlimit(resource.RLIMIT_AS, (self.mem, self.mem))
            resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        full = dict(os.environ, PYTHONPATH=self.pythonpath, **env)
        t0 = time.monotonic()
        with open(os.path.join(logs, "stdout"), "wb") as so, open(os.path.join(logs, "stderr"), "wb") as se:
            p = subprocess.Popen([sys.executable, "-m", "xsection_addon", *argv], cwd=cwd, env=full,
                                 stdin=subprocess.DEVNULL, stdout=so, stderr=se, preexec_fn=limit)
            timed_out = False
            while True:                       # wait4: this child's own peak memory
                got, status, usage = os.wait4(p.pid, os.WNOHANG)
                if got:
                    break
                if time.monotonic() - t0 > self.timeout:
                    timed_out = True
                    os.killpg(p.pid, 9)
                    got, status, usage = os.wait4(p.pid, 0)
                    break
                time.sleep(0.01)
            p.returncode = 0                  # reaped here, not by Popen
        sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else 0
        code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else -sig
        return {"status": code, "signal": sig, "timeout": timed_out, "maxrss_kb": usage.ru_maxrss,
                "seconds": round(time.monotonic() - t0, 3)}
