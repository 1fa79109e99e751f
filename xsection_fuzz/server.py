"""A fork server: ``python -m xsection_fuzz.server`` imports the CLI and its libraries
once, then runs each case in a fresh ``fork()`` of itself.

Each child is a process of its own — its own memory cap (``RLIMIT_AS``), its own
working folder, environment, stdout and stderr files — that runs
``xsection_addon.cli.main(argv)`` exactly as ``python -m xsection_addon`` does and
exits with its status; a segfault, an abort or a hang kills only the child.  The
server is a plain interpreter started for this (not the test runner), so its
warning filters and signal handlers are the ones the real command line has.

Protocol: one JSON request per line on stdin — ``{"argv", "cwd", "env", "stdout",
"stderr", "timeout", "mem"}`` (argv and paths as file-system bytes in base64) —
and one JSON reply per line on stdout: ``{"status", "signal", "timeout",
"maxrss_kb", "seconds"}``.
"""
from __future__ import annotations

import base64
import json
import os
import resource
import signal
import sys
import time


def _preload() -> None:
    import numpy  # noqa: F401
    import cv2  # noqa: F401
    import plyfile  # noqa: F401
    import xsection_addon.cli  # noqa: F401
    import xsection_addon.cli.options  # noqa: F401
    for mod in ("xsection_addon.core.section.pipeline", "xsection_addon.core.io.export",
                "xsection_addon.core.io.readers.ply", "xsection_addon.core.io.readers.obj",
                "xsection_addon.core.io.readers.text", "xsection_addon.core.io.readers.las",
                "xsection_addon.core.io.readers.e57", "xsection_addon.core.io.index",
                "xsection_addon.core.drawings.vector", "xsection_addon.core.drawings.writers",
                "xsection_addon.core.drawings.backdrop", "xsection_addon.core.runs.series",
                "xsection_addon.core.runs.batch", "xsection_addon.core.analysis.density",
                "xsection_addon.core.analysis.meshsection", "xsection_addon.core.analysis.report",
                "ezdxf", "matplotlib", "matplotlib.pyplot", "xsection_addon.core.drawings.sheet"):
        try:
            __import__(mod)
        except Exception:  # pragma: no cover - a missing optional library shows in the case
            pass
    xsection_addon.cli.build_parser()


def _child(req: dict) -> None:
    """In the forked child: set up and run the command; never returns."""
    try:
        os.setsid()
        mem = int(req["mem"])
        if mem:
            resource.setrlimit(resource.RLIMIT_AS, (mem, mem))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        out = os.open(base64.b64decode(req["stdout"]), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(base64.b64decode(req["stderr"]), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(out, 1)
        os.dup2(err, 2)
        os.chdir(base64.b64decode(req["cwd"]))
        for k, v in req.get("env", {}).items():
            os.environ[k] = v
        sys.stdin = open(0, closefd=False)
        sys.stdout = open(1, "w", closefd=False)
        sys.stderr = open(2, "w", closefd=False, errors="backslashreplace")
        argv = [os.fsdecode(base64.b64decode(x)) for x in req["argv"]]
        sys.argv = ["python -m xsection_addon"] + argv
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from xsection_addon.cli import main
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, (int, type(None))):
            print(exc.code, file=sys.stderr)
    except BaseException:
        import traceback
        traceback.print_exc()
        code = 1
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code if isinstance(code, int) else 1)


def run_one(req: dict) -> dict:
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        _child(req)
    deadline = t0 + float(req["timeout"])
    timed_out = False
    while True:
        got, status, usage = os.wait4(pid, os.WNOHANG)
        if got:
            break
        if time.monotonic() > deadline:
            timed_out = True
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            got, status, usage = os.wait4(pid, 0)
            break
        time.sleep(0.005)
    # whatever the child started in its session dies with it
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else 0
    code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else -sig
    return {"status": code, "signal": sig, "timeout": timed_out, "maxrss_kb": usage.ru_maxrss,
            "seconds": round(time.monotonic() - t0, 3)}


def main() -> None:
    target = os.environ.get("XSECTION_FUZZ_TARGET")
    if target:                  # before this checkout (the server's own folder comes first otherwise)
        sys.path.insert(0, target)
    os.environ.setdefault("MPLBACKEND", "Agg")
    _preload()
    sys.stdout.write(json.dumps({"ready": True}) + "\n")
    sys.stdout.flush()
    for line in sys.stdin:
        if not line.strip():
            continue
        reply = run_one(json.loads(line))
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
