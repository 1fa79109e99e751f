#!/usr/bin/env python3
"""Build the xsection Blender extension zips (one per platform).

The repository keeps ``blender_manifest.toml`` at its root, beside
``xsection_addon/``, but an extension archive needs the manifest next to the
package's ``__init__.py``.  This script therefore stages, for each platform::

    build/extension/<platform>/
        blender_manifest.toml    (platforms/wheels narrowed to that platform)
        LICENSE
        __init__.py, core/, ...  (xsection_addon/ minus tests, caches, dot-files)
        wheels/<the wheels that platform needs>

and hands the folder to Blender's own extension tool, the ``blender_ext.py``
that ships inside the ``bpy`` module (the same code ``blender --command
extension build`` runs): ``validate`` the stage, ``build --split-platforms``,
then the zip is rewritten with sorted entries and one fixed timestamp so that
the same inputs give the same bytes, and ``validate`` runs again on the zip.

Wheels are downloaded into ``wheels/`` with ``pip download --no-deps`` only
when missing, and checked against the SHA-256 sums below.

Usage (with the project venv's Python, which has bpy)::

    .venv/bin/python tools/build_extension.py                      # all platforms
    .venv/bin/python tools/build_extension.py --platform linux-x64 # one

Exit status: 0 built; 1 build or validation failed; 2 bad set-up or
arguments; 3 a wheel could not be downloaded because PyPI was unreachable.
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
from typing import Dict, List, Optional, Sequence

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE_DIR = "xsection_addon"
MANIFEST = "blender_manifest.toml"
EXTRA_FILES = ("LICENSE",)

EXIT_FAIL = 1
EXIT_SETUP = 2
EXIT_OFFLINE = 3

# SHA-256 of the wheels named in blender_manifest.toml, as published on PyPI.
# A wheel not listed here is accepted with a warning that prints its sum.
WHEEL_SHA256: Dict[str, str] = {
    "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-manylinux_2_17_x86_64.manylinux2014_x86_64.whl":
        "3e7a86bf02e8157a2d9fce26d44eaafd31113fc21fc8b4f44ff56c28ab32fdba",
    "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-win_amd64.whl":
        "2671a828e5c8ec9d237dd8506a9e0268487d37e07625725f1a6de5fa973ea7fa",
    "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-macosx_13_0_x86_64.whl":
        "ec88044ecb426549b05a8a6187e68051299848c4556ef8cef310621ca8f4316b",
    "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-macosx_13_0_arm64.whl":
        "b34485c0164057726eee8cb80d5cd5dedaab5edde716451fb4107dcc60cf40f0",
    "plyfile-1.1.3-py3-none-any.whl":
        "581302f07b1c298431dcaa9038bba2ae80f3f7868b29ccb826a07bc4488ff38a",
    "laspy-2.7.0-py3-none-any.whl":
        "15f5344c62a1023461996bdf5d1ba5fdd813e96694a524fee712931134f3792f",
    "lazrs-0.8.2-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl":
        "34d84a4e5874c03b986e7b69b1c972c5dfe023537a1ac4c198e3012f0042bb0a",
    "lazrs-0.8.2-cp311-cp311-win_amd64.whl":
        "29e49fb839ee82f014495cf79bb43559b64696b3440db878e340b4aab0b53df9",
    "lazrs-0.8.2-cp311-cp311-macosx_10_12_x86_64.whl":
        "ddeea17cd291fbf5e6a18e24440d25a7389d5a4cc3930466421a688464f5f188",
    "lazrs-0.8.2-cp311-cp311-macosx_11_0_arm64.whl":
        "b5029d4a889f0a2eafc76857c37f9bb96dd223addd3e252339b66e88f9a0178f",
    "pye57-0.4.19-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "938ef15a5ab64a877a0a3b11bf58a4b5967fdc4fbb969c80987dd959400d9220",
    "pye57-0.4.19-cp311-cp311-win_amd64.whl":
        "858aab1379924f11c04ab80653d7853fec71c43abf60c8bde27e3077e03abf7c",
    "pye57-0.4.19-cp311-cp311-macosx_11_0_arm64.whl":
        "56175b0424edb0624dad83a973f5d6c1e974f521d263d0230665e23e430a6703",
    "pyquaternion-0.9.9-py3-none-any.whl":
        "e65f6e3f7b1fdf1a9e23f82434334a1ae84f14223eee835190cd2e841f8172ec",
    "ezdxf-1.4.5-py3-none-any.whl":
        "70a79ec7d40990f60453e3c87ffe9f668907ee061cf6f4c0a3794d032ec2b40e",
    "fonttools-4.69.1-py3-none-any.whl":
        "20e9dfac71694d9eeae48bb53c877bdf43b914794d69a769940728a1929cc835",
    "pyparsing-3.3.3-py3-none-any.whl":
        "ece8c00a69cf01b45d0b1dedabb469c90d8caf996d4fda40f147627a122849a4",
    "typing_extensions-4.16.0-py3-none-any.whl":
        "481caa481374e813c1b176ada14e97f1f67a4539ce9cfeb3f350d78d6370c2e8",
    # PDF/PNG sheets: matplotlib and its runtime dependencies (numpy is Blender's).
    "matplotlib-3.10.8-cp311-cp311-manylinux2014_x86_64.manylinux_2_17_x86_64.whl":
        "efb30e3baaea72ce5928e32bab719ab4770099079d66726a62b11b1ef7273be4",
    "matplotlib-3.10.8-cp311-cp311-win_amd64.whl":
        "18821ace09c763ec93aef5eeff087ee493a24051936d7b9ebcad9662f66501f9",
    "matplotlib-3.10.8-cp311-cp311-macosx_10_12_x86_64.whl":
        "6be43b667360fef5c754dda5d25a32e6307a03c204f3c0fc5468b78fa87b4160",
    "matplotlib-3.10.8-cp311-cp311-macosx_11_0_arm64.whl":
        "a2b336e2d91a3d7006864e0990c83b216fcdca64b5a6484912902cef87313d78",
    "contourpy-1.3.3-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "51e79c1f7470158e838808d4a996fa9bac72c498e93d8ebe5119bc1e6becb0db",
    "contourpy-1.3.3-cp311-cp311-win_amd64.whl":
        "3519428f6be58431c56581f1694ba8e50626f2dd550af225f82fb5f5814d2a42",
    "contourpy-1.3.3-cp311-cp311-macosx_10_9_x86_64.whl":
        "709a48ef9a690e1343202916450bc48b9e51c049b089c7f79a267b46cffcdaa1",
    "contourpy-1.3.3-cp311-cp311-macosx_11_0_arm64.whl":
        "23416f38bfd74d5d28ab8429cc4d63fa67d5068bd711a85edb1c3fb0c3e2f381",
    "kiwisolver-1.5.1-cp311-cp311-manylinux2014_x86_64.manylinux_2_17_x86_64.whl":
        "95a02752aa032eef4aed01cda6d9b687c669bd0396bf4519eef8bba22a286720",
    "kiwisolver-1.5.1-cp311-cp311-win_amd64.whl":
        "1a7587dc335f2c0f5bd577fd0540bd16c66006bdb60f759a1059f025e6c4f071",
    "kiwisolver-1.5.1-cp311-cp311-macosx_10_9_x86_64.whl":
        "5025e36fb4fb275cef0a4e30dbb11cb4ae61d1c83deb90189cb5d7e4cafd6b55",
    "kiwisolver-1.5.1-cp311-cp311-macosx_11_0_arm64.whl":
        "dc1a26b8e53395a01c2c611e58602fa47461f136fba7cd5542e6db6d64be1839",
    "pillow-13.0.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "a625df9a2a5597fa5e5266e01aefc82604bb85d291e3547981e863560d75da6c",
    "pillow-13.0.0-cp311-cp311-win_amd64.whl":
        "d7710eb676e9bb68965cb045be0d333b4c0d7f9dfbaa7fbf121385b1588683d3",
    "pillow-13.0.0-cp311-cp311-macosx_10_10_x86_64.whl":
        "6f38f3f885a09cafc93fd667b1173a92f379e43785d635e7983c893f0da319fb",
    "pillow-13.0.0-cp311-cp311-macosx_11_0_arm64.whl":
        "37290fbef0c73e2d51d594eb78fded7dc7170d1c3ad0a890269e6fd8c8c4e061",
    # The same, for Blender's Python 3.13 (Blender 5.1 and later).
    "lazrs-0.8.2-cp313-cp313-manylinux_2_17_x86_64.manylinux2014_x86_64.whl":
        "4b7b5de291b1c6892bda5a3cec6a06ab582ed5bff513066cc3ba947ae1739a87",
    "lazrs-0.8.2-cp313-cp313-win_amd64.whl":
        "f76330be981c0385841e3d11428c7808b3527c0e762b6e664b5c446c3477d6bd",
    "lazrs-0.8.2-cp313-cp313-macosx_10_12_x86_64.whl":
        "d9d16f33fefee7642894cf4735e29f0f693f74d26f8c6a822d60982d26900e09",
    "lazrs-0.8.2-cp313-cp313-macosx_11_0_arm64.whl":
        "014805e852a1dfd7d53d55561fb6c331ba59aacfc9a4832b4d9f936c8552753a",
    "pye57-0.4.19-cp313-cp313-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "230540b53f04b004025ccc840b42d2813299bc19e00ad9e9e216b394fd9299fd",
    "pye57-0.4.19-cp313-cp313-win_amd64.whl":
        "d27332054bf18689acb45470a3bc16d4c21ed7b0b0848c56ef9e42cc8980a3c4",
    "pye57-0.4.19-cp313-cp313-macosx_11_0_arm64.whl":
        "290c6c04e12fbc281560c775d5716c3a808e279704518b1987bdc53367d11bdb",
    "matplotlib-3.10.8-cp313-cp313-manylinux2014_x86_64.manylinux_2_17_x86_64.whl":
        "a0a7f52498f72f13d4a25ea70f35f4cb60642b466cbb0a9be951b5bc3f45a486",
    "matplotlib-3.10.8-cp313-cp313-win_amd64.whl":
        "e8ea3e2d4066083e264e75c829078f9e149fa119d27e19acd503de65e0b13149",
    "matplotlib-3.10.8-cp313-cp313-macosx_10_13_x86_64.whl":
        "3f2e409836d7f5ac2f1c013110a4d50b9f7edc26328c108915f9075d7d7a91b6",
    "matplotlib-3.10.8-cp313-cp313-macosx_11_0_arm64.whl":
        "56271f3dac49a88d7fca5060f004d9d22b865f743a12a23b1e937a0be4818ee1",
    "contourpy-1.3.3-cp313-cp313-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "4debd64f124ca62069f313a9cb86656ff087786016d76927ae2cf37846b006c9",
    "contourpy-1.3.3-cp313-cp313-win_amd64.whl":
        "1cadd8b8969f060ba45ed7c1b714fe69185812ab43bd6b86a9123fe8f99c3263",
    "contourpy-1.3.3-cp313-cp313-macosx_10_13_x86_64.whl":
        "177fb367556747a686509d6fef71d221a4b198a3905fe824430e5ea0fda54eb5",
    "contourpy-1.3.3-cp313-cp313-macosx_11_0_arm64.whl":
        "d002b6f00d73d69333dac9d0b8d5e84d9724ff9ef044fd63c5986e62b7c9e1b1",
    "kiwisolver-1.5.1-cp313-cp313-manylinux2014_x86_64.manylinux_2_17_x86_64.whl":
        "74ad5c3dad54a4641b4c28cd15ded70899d04459c6c7aeacafea716be97cce6d",
    "kiwisolver-1.5.1-cp313-cp313-win_amd64.whl":
        "dc23390afe9f4ef9ac3bcc72a03a56eebbde03f4c571a32cb38f859cff9a6524",
    "kiwisolver-1.5.1-cp313-cp313-macosx_10_13_x86_64.whl":
        "1ed0f5e49d0ceff8b72190824d9e59c062fbbc02c231b853112c78474b3f5ec2",
    "kiwisolver-1.5.1-cp313-cp313-macosx_11_0_arm64.whl":
        "77a4c8187a5948d7f8795adb765a3c7b553d07d86d88e43038fc32fc1fb9a3f3",
    "pillow-13.0.0-cp313-cp313-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "5f56499c1a74d2b862beb0c33b8016f99d095858455df9d21583bbbc1c15b582",
    "pillow-13.0.0-cp313-cp313-win_amd64.whl":
        "9dda0788a9932776a75d8bcc020076edc308ce2508b51f6739a45e3158b3fc42",
    "pillow-13.0.0-cp313-cp313-macosx_10_13_x86_64.whl":
        "ef5fe6b7db3f501c56000ba8fe7c7e1a35ca1d45824fbeb95a67daa85cff4dbe",
    "pillow-13.0.0-cp313-cp313-macosx_11_0_arm64.whl":
        "f11a3c1358bb3c68012a7b1f41b223c3db9f7bfde90b481df028cfe1c3363313",
    "cycler-0.12.1-py3-none-any.whl":
        "85cef7cff222d8644161529808465972e51340599459b8ac3ccbac5a854e0d30",
    "packaging-26.4-py3-none-any.whl":
        "81383611a09c1bc0b08b76e0fd5829d7c6824c65b27a6aee339da133f4233ea2",
    "python_dateutil-4.0.0-py3-none-any.whl":
        "a5e246f79eb80475e691bf93862cead98decd8a498cf53ba0516fcdc0f50dc1c",
    "tzdata-2026.6-py2.py3-none-any.whl":
        "0a10eec6e13ef16b627fabed9a5f2ba61a62b1c67f327305f4e7e412a70b4aec",
}

# Substrings of pip's output that mean "no network", as opposed to "no such wheel".
_OFFLINE_MARKERS = (
    "NewConnectionError", "Failed to establish a new connection", "Network is unreachable",
    "Temporary failure in name resolution", "Name or service not known", "ConnectTimeout",
    "ConnectionError", "ProxyError", "Connection refused", "Read timed out", "ReadTimeoutError",
    "No route to host", "nodename nor servname",
)

# Files and folders of xsection_addon/ that never go into the zip.
_SKIP_DIRS = {"__pycache__", "tests", "test"}
_SKIP_SUFFIXES = (".pyc", ".pyo", ".blend1", ".orig", ".rej", "~")


class BuildError(Exception):
    def __init__(self, message: str, status: int = EXIT_FAIL):
        super().__init__(message)
        self.status = status


def log(msg: str = "") -> None:
    print(msg, flush=True)


# -- locating Blender's extension tool -------------------------------------------
def find_blender_ext() -> tuple[str, Optional[str]]:
    """``(blender_ext.py, tags.py or None)`` from the installed ``bpy`` module."""
    spec = importlib.util.find_spec("bpy")  # finds, does not import
    if spec is None or not spec.origin:
        raise BuildError("bpy is not installed for " + sys.executable +
                         " (run with the project venv: .venv/bin/python, or `make setup`)", EXIT_SETUP)
    bpy_dir = os.path.dirname(spec.origin)
    hits = sorted(glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli",
                                         "blender_ext.py")))
    if not hits:
        raise BuildError(f"blender_ext.py not found under {bpy_dir}", EXIT_SETUP)
    # Several "X.Y" folders would be unusual; take the newest.
    def ver(p: str):
        name = os.path.relpath(p, bpy_dir).split(os.sep)[0]
        return tuple(int(x) if x.isdigit() else 0 for x in name.split("."))
    script = max(hits, key=ver)
    scripts_dir = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(script))))
    tags = os.path.join(scripts_dir, "modules", "_bpy_internal", "extensions", "tags.py")
    return script, (tags if os.path.isfile(tags) else None)


def run_blender_ext(script: str, args: Sequence[str]) -> str:
    cmd = [sys.executable, script, *args]
    proc = subprocess.run(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if proc.returncode != 0:
        raise BuildError(f"blender_ext {args[0]} failed (status {proc.returncode}):\n{proc.stdout.rstrip()}")
    return proc.stdout


# -- manifest --------------------------------------------------------------------
def package_version() -> str:
    with open(os.path.join(REPO, PACKAGE_DIR, "__init__.py"), encoding="utf-8") as fh:
        m = re.search(r'^__version__\s*=\s*["\']([^"\']+)["\']', fh.read(), re.M)
    if not m:
        raise BuildError(f"no __version__ in {PACKAGE_DIR}/__init__.py", EXIT_SETUP)
    return m.group(1)


def read_manifest() -> tuple[str, dict]:
    path = os.path.join(REPO, MANIFEST)
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise BuildError(f"{MANIFEST}: {exc}", EXIT_SETUP)
    version = package_version()
    if data.get("version") != version:
        raise BuildError(f"{MANIFEST} version {data.get('version')!r} differs from "
                         f"{PACKAGE_DIR}.__version__ {version!r}; make them equal", EXIT_SETUP)
    if not data.get("platforms"):
        raise BuildError(f"{MANIFEST} declares no platforms", EXIT_SETUP)
    return raw.decode("utf-8"), data


def _toml_list(key: str, values: Sequence[str]) -> str:
    return f"{key} = [\n" + "".join(f'  "{v}",\n' for v in values) + "]"


def narrowed_manifest(text: str, data: dict, platform: str, wheels: Sequence[str]) -> str:
    """The manifest text with ``platforms``/``wheels`` narrowed to one platform.

    Everything else is kept byte for byte; the result is re-parsed to prove it.
    """
    out = text
    for key, values in (("platforms", [platform]), ("wheels", list(wheels))):
        pattern = re.compile(rf"^{key}\s*=\s*\[[^\]]*\]", re.M)
        if len(pattern.findall(out)) != 1:
            raise BuildError(f"{MANIFEST}: expected exactly one top-level `{key} = [...]`", EXIT_SETUP)
        out = pattern.sub(lambda _m: _toml_list(key, values), out)
    parsed = tomllib.loads(out)
    expect = dict(data, platforms=[platform], wheels=list(wheels))
    if parsed != expect:
        raise BuildError(f"internal error: narrowing {MANIFEST} changed other fields")
    return out


# -- wheels ----------------------------------------------------------------------
def wheel_platforms(filename: str, all_platforms: Sequence[str]) -> List[str]:
    """Blender platforms a wheel serves, from its platform tag (PEP 425)."""
    stem = filename[:-4] if filename.endswith(".whl") else filename
    parts = stem.split("-")
    if len(parts) not in (5, 6):
        raise BuildError(f"not a wheel filename: {filename}", EXIT_SETUP)
    found: List[str] = []
    for tag in parts[-1].split("."):
        if tag == "any":
            return list(all_platforms)
        if tag.startswith(("manylinux", "musllinux", "linux")):
            system = "linux"
        elif tag.startswith("win"):
            system = "windows"
        elif tag.startswith("macosx"):
            system = "macos"
        else:
            continue
        if tag.endswith(("x86_64", "amd64")):
            machines = ["x64"]
        elif tag.endswith(("arm64", "aarch64")):
            machines = ["arm64"]
        elif tag.endswith("universal2"):
            machines = ["x64", "arm64"]
        else:
            continue
        found += [f"{system}-{m}" for m in machines if f"{system}-{m}" not in found]
    return found


def wheel_python_version(filename: str) -> Optional[tuple]:
    """``(3, 13)`` for a wheel built for one CPython version (``cp313-cp313``), else None
    (pure ``py3``/``py2.py3`` wheels and the stable ABI, ``abi3``, serve every version)."""
    parts = filename[:-4].split("-") if filename.endswith(".whl") else filename.split("-")
    if len(parts) not in (5, 6):
        raise BuildError(f"not a wheel filename: {filename}", EXIT_SETUP)
    py_tag, abi_tag = parts[-3], parts[-2]
    m = re.fullmatch(r"cp(\d)(\d+)", py_tag)
    if m is None or abi_tag.startswith("abi3") or abi_tag == "none":
        return None
    return int(m.group(1)), int(m.group(2))


#: The Pythons of the Blender releases the manifest's version range covers:
#: 3.11 (Blender 4.2 - 5.0) and 3.13 (5.1 and later).
BLENDER_PYTHONS = ((3, 11), (3, 13))


def check_python_coverage(by_platform: Dict[str, List[str]]) -> None:
    """Every package compiled per CPython version has a wheel for each of
    :data:`BLENDER_PYTHONS` on each platform where it has one at all, and no wheel is
    for another Python; else a Blender of the missing Python would enable the
    extension (its other wheels make it look compatible) and fail on import."""
    problems = []
    for platform, wheels in sorted(by_platform.items()):
        found: Dict[str, set] = {}
        for w in wheels:
            name = os.path.basename(w)
            ver = wheel_python_version(name)
            if ver is None:
                continue
            if ver not in BLENDER_PYTHONS:
                problems.append(f"{platform}: {name} is for Python {ver[0]}.{ver[1]}, which no supported "
                                f"Blender runs")
            found.setdefault(name.split("-")[0].lower(), set()).add(ver)
        for dist, vers in sorted(found.items()):
            for want in BLENDER_PYTHONS:
                if want not in vers:
                    problems.append(f"{platform}: {dist} has no wheel for Python {want[0]}.{want[1]}")
    if problems:
        raise BuildError(f"{MANIFEST}: wheels missing for a Python version:\n  " + "\n  ".join(problems),
                         EXIT_SETUP)


def sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_wheel(path: str) -> None:
    name = os.path.basename(path)
    digest = sha256(path)
    want = WHEEL_SHA256.get(name)
    if want is None:
        log(f"warning: no known SHA-256 for {name}; it is {digest} (add it to WHEEL_SHA256)")
    elif digest != want:
        raise BuildError(f"{path}: SHA-256 {digest} does not match the pinned {want}; "
                         f"delete it to download it again")


def download_wheel(filename: str, wheels_dir: str) -> None:
    """``pip download --no-deps`` exactly ``filename`` into ``wheels_dir``."""
    stem = filename[:-4]
    parts = stem.split("-")
    dist, version, abi_tag, plat_tag = parts[0], parts[1], parts[-2], parts[-1]
    cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--no-input",
           "--retries", "2", "--timeout", "20", "--no-deps", "--only-binary=:all:",
           f"{dist.replace('_', '-')}=={version}"]
    if plat_tag != "any":
        # One of the filename's platform tags is enough (pip matches any of them).
        # A per-version wheel (cp313-cp313) is asked for with its own Python and ABI, so
        # pip cannot hand back the cp311 one; the cp37-abi3 cv2 wheels match 3.11.
        cmd += ["--platform", plat_tag.split(".")[-1]]
        per_version = wheel_python_version(filename)
        if per_version is not None:
            cmd += ["--python-version", "%d.%d" % per_version, "--implementation", "cp", "--abi", abi_tag]
        else:
            cmd += ["--python-version", "3.11"]
    else:
        # a pure wheel: ask for exactly that, or pip picks a compiled wheel of the same
        # version for this machine when the project publishes both (ezdxf does)
        cmd += ["--platform", "any", "--python-version", "3.11", "--implementation", "py",
                "--abi", "none"]
    os.makedirs(wheels_dir, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".download-", dir=wheels_dir) as tmp:
        log(f"downloading {filename}")
        proc = subprocess.run(cmd + ["-d", tmp], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        if proc.returncode != 0:
            offline = any(m in proc.stdout for m in _OFFLINE_MARKERS)
            raise BuildError(("PyPI unreachable: " if offline else "") +
                             f"could not download {filename}:\n{proc.stdout.rstrip()}",
                             EXIT_OFFLINE if offline else EXIT_FAIL)
        got = sorted(os.listdir(tmp))
        if got != [filename]:
            raise BuildError(f"pip download gave {got}, expected [{filename!r}]; "
                             f"fix the wheel name in {MANIFEST}")
        check_wheel(os.path.join(tmp, filename))
        os.replace(os.path.join(tmp, filename), os.path.join(wheels_dir, filename))


def ensure_wheels(filenames: Sequence[str], wheels_dir: str, allow_download: bool) -> None:
    for name in filenames:
        path = os.path.join(wheels_dir, name)
        if os.path.isfile(path):
            check_wheel(path)
            continue
        if not allow_download:
            raise BuildError(f"missing {path} (and --no-download was given)", EXIT_SETUP)
        download_wheel(name, wheels_dir)


# -- staging ---------------------------------------------------------------------
def _skip_name(name: str, is_dir: bool) -> bool:
    if name.startswith("."):
        return True
    if is_dir:
        return name in _SKIP_DIRS
    return name.endswith(_SKIP_SUFFIXES)


def copy_package(src_root: str, dst_root: str) -> List[str]:
    copied = []
    for dirpath, dirnames, filenames in os.walk(src_root):
        dirnames[:] = sorted(d for d in dirnames if not _skip_name(d, True))
        rel_dir = os.path.relpath(dirpath, src_root)
        for name in sorted(filenames):
            if _skip_name(name, False) or os.path.islink(os.path.join(dirpath, name)):
                continue
            rel = os.path.normpath(os.path.join(rel_dir, name))
            if rel == MANIFEST:
                raise BuildError(f"{PACKAGE_DIR}/{MANIFEST} must not exist; the manifest lives at the repo root")
            dst = os.path.join(dst_root, rel)
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            shutil.copyfile(os.path.join(dirpath, name), dst)
            copied.append(rel)
    return copied


def stage(stage_dir: str, manifest_text: str, wheels: Sequence[str], wheels_dir: str) -> None:
    if os.path.exists(stage_dir):
        shutil.rmtree(stage_dir)
    os.makedirs(stage_dir)
    copy_package(os.path.join(REPO, PACKAGE_DIR), stage_dir)
    for name in EXTRA_FILES:
        shutil.copyfile(os.path.join(REPO, name), os.path.join(stage_dir, name))
    with open(os.path.join(stage_dir, MANIFEST), "w", encoding="utf-8", newline="\n") as fh:
        fh.write(manifest_text)
    os.makedirs(os.path.join(stage_dir, "wheels"))
    for rel in wheels:
        name = os.path.basename(rel)
        src, dst = os.path.join(wheels_dir, name), os.path.join(stage_dir, "wheels", name)
        try:
            os.link(src, dst)  # no 60 MB copies when wheels/ and build/ share a disk
        except OSError:
            shutil.copyfile(src, dst)


# -- reproducible zip ------------------------------------------------------------
def source_date_epoch() -> int:
    """SOURCE_DATE_EPOCH, else the HEAD commit time, else 1980-01-01."""
    env = os.environ.get("SOURCE_DATE_EPOCH")
    if env:
        return int(env)
    try:
        out = subprocess.run(["git", "log", "-1", "--format=%ct"], cwd=REPO, stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True, check=True).stdout.strip()
        return int(out)
    except (OSError, subprocess.CalledProcessError, ValueError):
        return 315532800


def normalize_zip(src: str, dst: str, epoch: int) -> None:
    """Rewrite ``src`` to ``dst`` with sorted entries, one timestamp and fixed modes."""
    date_time = time.gmtime(max(epoch, 315532800))[:6]
    tmp = dst + ".tmp"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(tmp, "w") as zout:
        for info in sorted(zin.infolist(), key=lambda i: i.filename):
            if info.is_dir():
                continue
            out = zipfile.ZipInfo(info.filename, date_time)
            out.create_system = 3  # Unix, so the modes below mean the same everywhere
            out.external_attr = 0o100644 << 16
            out.compress_type = info.compress_type
            zout.writestr(out, zin.read(info), compress_type=info.compress_type,
                          compresslevel=9 if info.compress_type == zipfile.ZIP_DEFLATED else None)
    os.replace(tmp, dst)


def validate_repo_manifest(script: str, tag_args: Sequence[str]) -> None:
    """``blender_ext validate`` on the manifest as written (all platforms).

    Directory validation reads only the manifest and wants an ``__init__.py``
    beside it, so a scratch folder with an empty one stands in for the package.
    """
    with tempfile.TemporaryDirectory(prefix="xsection-manifest-") as tmp:
        shutil.copyfile(os.path.join(REPO, MANIFEST), os.path.join(tmp, MANIFEST))
        open(os.path.join(tmp, "__init__.py"), "w").close()
        run_blender_ext(script, ["validate", *tag_args, tmp])


# -- main ------------------------------------------------------------------------
def build(platforms: Sequence[str], output_dir: str, build_dir: str, wheels_dir: str,
          allow_download: bool) -> List[str]:
    t0 = time.monotonic()
    script, tags = find_blender_ext()
    tag_args = ["--valid-tags", tags] if tags else []
    text, data = read_manifest()
    all_platforms = list(data["platforms"])
    for p in platforms:
        if p not in all_platforms:
            raise BuildError(f"platform {p!r} is not in {MANIFEST} (one of: {', '.join(all_platforms)})",
                             EXIT_SETUP)
    manifest_wheels = list(data.get("wheels", []))
    by_platform = {}
    for p in platforms:
        by_platform[p] = [w for w in manifest_wheels if p in wheel_platforms(os.path.basename(w), all_platforms)]
    for w in manifest_wheels:
        if not wheel_platforms(os.path.basename(w), all_platforms):
            raise BuildError(f"{w}: serves none of {', '.join(all_platforms)}", EXIT_SETUP)
        if not w.startswith("./wheels/"):
            raise BuildError(f"{w}: wheels must be listed as ./wheels/<file>.whl", EXIT_SETUP)
    check_python_coverage(by_platform)
    needed = sorted({os.path.basename(w) for p in platforms for w in by_platform[p]})
    ensure_wheels(needed, wheels_dir, allow_download)

    validate_repo_manifest(script, tag_args)
    epoch = source_date_epoch()
    os.makedirs(output_dir, exist_ok=True)
    built = []
    for p in platforms:
        stage_dir = os.path.join(build_dir, p)
        raw_out = os.path.join(build_dir, p + ".out")
        stage(stage_dir, narrowed_manifest(text, data, p, by_platform[p]), by_platform[p], wheels_dir)
        run_blender_ext(script, ["validate", *tag_args, stage_dir])
        if os.path.exists(raw_out):
            shutil.rmtree(raw_out)
        os.makedirs(raw_out)
        run_blender_ext(script, ["build", "--source-dir", stage_dir, "--output-dir", raw_out,
                                 "--split-platforms", *tag_args])
        zips = sorted(f for f in os.listdir(raw_out) if f.endswith(".zip"))
        expect = f"{data['id']}-{data['version']}-{p.replace('-', '_')}.zip"
        if zips != [expect]:
            raise BuildError(f"blender_ext build made {zips}, expected [{expect!r}]")
        final = os.path.join(output_dir, expect)
        normalize_zip(os.path.join(raw_out, expect), final, epoch)
        shutil.rmtree(raw_out)
        run_blender_ext(script, ["validate", *tag_args, final])
        built.append(final)

    log(f"built {len(built)} extension zip(s) in {time.monotonic() - t0:.1f} s "
        f"(timestamp {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(epoch))} UTC):")
    for path in built:
        log(f"  {os.path.relpath(path, os.getcwd())}  {os.path.getsize(path):,} bytes  sha256 {sha256(path)}")
    return built


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--platform", action="append", metavar="PLATFORM",
                    help="build only this platform (repeatable), e.g. linux-x64; default: all in the manifest")
    ap.add_argument("--output-dir", default=os.path.join(REPO, "dist"), help="where the zips go (default dist/)")
    ap.add_argument("--build-dir", default=os.path.join(REPO, "build", "extension"),
                    help="staging folder (default build/extension/)")
    ap.add_argument("--wheels-dir", default=os.path.join(REPO, "wheels"),
                    help="wheel cache (default wheels/); missing wheels are downloaded here")
    ap.add_argument("--no-download", action="store_true", help="fail instead of downloading missing wheels")
    ap.add_argument("--wheels-only", action="store_true", help="only make sure the wheels are in --wheels-dir")
    a = ap.parse_args(argv)
    try:
        if a.wheels_only:
            _text, data = read_manifest()
            names = [os.path.basename(w) for w in data.get("wheels", [])
                     if not a.platform or set(a.platform) & set(wheel_platforms(os.path.basename(w),
                                                                               data["platforms"]))]
            ensure_wheels(names, a.wheels_dir, not a.no_download)
            for n in names:
                log(f"  {n}  {os.path.getsize(os.path.join(a.wheels_dir, n)):,} bytes")
            return 0
        platforms = a.platform or read_manifest()[1]["platforms"]
        build(list(dict.fromkeys(platforms)), os.path.abspath(a.output_dir), os.path.abspath(a.build_dir),
              os.path.abspath(a.wheels_dir), not a.no_download)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.status
    return 0


if __name__ == "__main__":
    sys.exit(main())
