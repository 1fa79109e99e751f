"""Small helpers shared by the Blender layer: logs, progress, transactions.

Nothing here knows about sections; it is the glue that keeps operators thin:

* :class:`Log` collects (level, message) pairs while the scene-level code
  runs, so an operator can replay them through ``self.report`` (the way
  glTF-Blender-IO replays its importer log).
* :class:`Progress` drives ``window_manager.progress_*`` when there is a
  window to draw it in, and does nothing headless.
* :func:`transaction` removes every data-block created inside it when the
  block raises, so a failed operator leaves the scene as it was.
* :func:`output_root` / :func:`abspath`: where files go when nobody said where.
* :class:`Job`: long work in three parts, *prepare* (the caller, main thread:
  reads the scene), *compute* (core only, no bpy: a worker thread when an
  operator runs modally) and *apply* (main thread: writes the scene).  A
  :class:`Cancelled` raised from the progress callback (Esc) stops the compute
  part; nothing is applied, so the scene stays as it was, and the core writes
  its folders atomically, so no half-made folder is left.
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
from typing import Any, Callable, Iterator, List, Optional, Tuple

import bpy
import numpy as np

logger = logging.getLogger("xsection")

#: bpy.data collections whose new members a failed transaction removes (objects first)
_TRACKED = ("objects", "cameras", "meshes", "materials", "images", "node_groups",
            "collections", "lights", "worlds")


class Log:
    """Messages for the user, replayed by an operator as reports."""

    def __init__(self):
        self.messages: List[Tuple[str, str]] = []

    def info(self, msg: str) -> None:
        self.messages.append(("INFO", msg))
        logger.info(msg)

    def warning(self, msg: str) -> None:
        self.messages.append(("WARNING", msg))
        logger.warning(msg)

    def replay(self, operator) -> None:
        for level, msg in self.messages:
            operator.report({level}, msg)


class Progress:
    """``window_manager.progress_begin/update/end``, guarded for headless runs."""

    def __init__(self, context=None):
        ctx = context or bpy.context
        wm = getattr(ctx, "window_manager", None)
        self.wm = wm if (wm is not None and not bpy.app.background
                         and getattr(ctx, "window", None) is not None) else None
        self.started = False

    def __enter__(self):
        if self.wm is not None:
            try:
                self.wm.progress_begin(0, 1000)
                self.started = True
            except Exception:  # pragma: no cover - UI without a progress cursor
                self.wm = None
        return self

    def __call__(self, fraction: float, message: str = "") -> None:
        if self.started:
            self.wm.progress_update(int(1000 * min(max(fraction, 0.0), 1.0)))

    def sub(self, lo: float, hi: float):
        """A progress callback mapping 0..1 onto lo..hi of this bar."""
        return lambda f, m="": self(lo + (hi - lo) * f, m)

    def __exit__(self, *exc):
        if self.started:
            self.wm.progress_end()
            self.started = False
        return False


class Cancelled(Exception):
    """The user cancelled a running job (Esc)."""


class Job:
    """Long work: ``compute(progress)`` (core only, no bpy) then ``apply(result)`` (bpy).

    :meth:`run` does both at once (scripts, headless); a modal operator calls
    :meth:`start` (compute in a worker thread), polls :attr:`done`, :attr:`fraction`
    and :attr:`message` from a timer, :meth:`cancel` on Esc, and :meth:`finish`
    (apply, on the main thread) at the end.  ``discard`` (optional) undoes what
    compute wrote when the job is cancelled or fails (the core's folders are staged
    and need none).
    """

    def __init__(self, label: str, compute: Callable[[Callable], Any], apply: Callable[[Any], Any],
                 discard: Optional[Callable[[], None]] = None, threaded: bool = True):
        self.label = label
        self.compute, self.apply, self.discard = compute, apply, discard
        #: False: the work needs bpy throughout (a camera raster): run it at once, not in a thread
        self.threaded = threaded
        #: also told the progress (a progress bar of a synchronous run)
        self.listener: Optional[Callable] = None
        self.fraction, self.message = 0.0, ""
        self.cancelled = False
        self.result: Any = None
        self.error: Optional[BaseException] = None
        self._done = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def progress(self, fraction: float, message: str = "") -> None:
        """The compute part's progress callback; raises :class:`Cancelled` once cancelled."""
        if self.cancelled:
            raise Cancelled(f"{self.label} cancelled")
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        if message:
            self.message = str(message)
        if self.listener is not None:
            self.listener(self.fraction, self.message)

    def _work(self) -> None:
        try:
            self.result = self.compute(self.progress)
        except BaseException as exc:  # handed to the main thread by finish()
            self.error = exc
        finally:
            self._done.set()

    def run(self):
        """compute and apply now, in this thread."""
        self._work()
        return self.finish()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._work, name=f"xsection {self.label}", daemon=True)
        self._thread.start()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def cancel(self) -> None:
        self.cancelled = True

    def wait(self, timeout: Optional[float] = None) -> bool:
        return self._done.wait(timeout)

    def finish(self):
        """After the compute part: apply its result (main thread), or raise its error
        (:class:`Cancelled` when it was cancelled) after discarding what it wrote."""
        self._done.wait()
        if self.error is not None:
            if self.discard is not None:
                self.discard()
            raise self.error
        return self.apply(self.result)


def _snapshot():
    return {name: {idb.session_uid for idb in getattr(bpy.data, name)} for name in _TRACKED}


@contextlib.contextmanager
def transaction() -> Iterator[None]:
    """Undo the creations of the block if it raises (then re-raise)."""
    before = _snapshot()
    try:
        yield
    except BaseException:
        for name in _TRACKED:
            coll = getattr(bpy.data, name)
            for idb in [i for i in coll if i.session_uid not in before[name]]:
                try:
                    coll.remove(idb)
                except Exception:  # pragma: no cover - already freed with its owner
                    pass
        raise


#: the environment variable that names the output folder of an unsaved .blend
OUTPUT_ENV = "XSECTION_OUTPUT"


def output_root() -> str:
    """The folder xsection writes into when no folder is given: ``xsection/`` next to the
    .blend once it is saved; for an unsaved .blend ``$XSECTION_OUTPUT`` when set, else
    ``~/xsection`` (never the process's working directory, never the system temp)."""
    if bpy.data.filepath:
        return os.path.join(os.path.dirname(os.path.abspath(bpy.data.filepath)), "xsection")
    env = os.environ.get(OUTPUT_ENV, "").strip()
    return os.path.abspath(os.path.expanduser(env)) if env else os.path.join(os.path.expanduser("~"), "xsection")


def abspath(path: str) -> str:
    """An absolute path: ``//`` is the .blend's folder, or :func:`output_root` while the .blend
    is not saved (Blender's own ``bpy.path.abspath`` would take the working directory)."""
    p = str(path)
    if p.startswith("//") and not bpy.data.filepath:
        return os.path.normpath(os.path.join(output_root(), p[2:]))
    return os.path.abspath(bpy.path.abspath(p))


def clean_float(x: float) -> float:
    """The float64 a user meant when Blender stored it as float32 (0.02, not 0.0199999996)."""
    x = float(x)
    if not math.isfinite(x):
        return x
    return float(np.format_float_positional(np.float32(x), unique=True, trim="-"))


def hex_color(rgb) -> str:
    """#RRGGBB of a Blender colour (sRGB floats 0..1)."""
    vals = [int(round(min(max(float(c), 0.0), 1.0) * 255)) for c in list(rgb)[:3]]
    return "#" + "".join(f"{v:02x}" for v in vals)


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def node_tree(idb):
    """The shader node tree of a material or world, made on first use.

    Blender 4.x gives a new material or world no node tree until ``use_nodes``
    is set (then the default Principled BSDF / Background nodes are made);
    Blender 5.x always has one (``use_nodes`` is deprecated there, so it is only
    set where the tree is missing).
    """
    nt = idb.node_tree
    if nt is None and hasattr(idb, "use_nodes"):
        idb.use_nodes = True
        nt = idb.node_tree
    return nt


def link_to(obj, collection) -> None:
    if obj.name not in collection.objects:
        collection.objects.link(obj)


def collection_of(obj, scene):
    """The first collection holding ``obj`` (its scene's master collection otherwise)."""
    for coll in obj.users_collection:
        return coll
    return scene.collection


def remove_object(obj) -> None:
    """Remove an object and, when nothing else uses it, its data."""
    if obj is None:
        return
    data = obj.data
    bpy.data.objects.remove(obj, do_unlink=True)
    if data is None or data.users:
        return
    for typ, coll in ((bpy.types.Mesh, bpy.data.meshes), (bpy.types.Camera, bpy.data.cameras),
                      (bpy.types.Light, bpy.data.lights)):
        if isinstance(data, typ):
            coll.remove(data)
            return
