#!/bin/sh
# Make (or bring up to date) the venv of one bpy version for the compatibility scenario:
#
#     tests/compat/venv.sh 5.2.4        ->  .venv-compat/5.2.4/
#
# The pins are tests/compat/requirements-bpy-<version>.txt; its first line
# "# python: X.Y" names the Python that bpy needs (3.11 for bpy 4.2 - 5.0, 3.13 for
# 5.1 and later).  That Python is, in this order: $PYTHON311 / $PYTHON313 (whichever
# matches), pythonX.Y on PATH, pyenv's newest X.Y (`pyenv root`/versions/X.Y.*), and
# /usr/bin/pythonX.Y.  Run from the repository root (the Makefile does).
set -eu

v=${1:?usage: tests/compat/venv.sh BPY_VERSION}
root=${COMPAT_DIR:-.venv-compat}
req=tests/compat/requirements-bpy-$v.txt
if [ ! -f "$req" ]; then
    echo "error: no $req (the versions with pins: $(ls tests/compat/ | sed -n 's/^requirements-bpy-\(.*\)\.txt$/\1/p' | tr '\n' ' ' | sed 's/ $//'))" >&2
    exit 2
fi
want=$(sed -n '1s/^# python: *\([0-9][0-9.]*\).*/\1/p' "$req")
if [ -z "$want" ]; then
    echo "error: $req does not start with '# python: X.Y'" >&2
    exit 2
fi
nodot=$(echo "$want" | tr -d .)

is_python() {  # is_python PATH -> true when PATH runs and is Python $want
    [ -n "$1" ] && "$1" -c "import sys; sys.exit(0 if '%d.%d' % sys.version_info[:2] == '$want' else 1)" \
        >/dev/null 2>&1
}

py=""
eval "override=\${PYTHON$nodot:-}"
for cand in "$override" "$(command -v "python$want" 2>/dev/null || true)"; do
    if is_python "$cand"; then py=$cand; break; fi
done
if [ -z "$py" ] && command -v pyenv >/dev/null 2>&1; then
    pyroot=$(pyenv root 2>/dev/null || true)
    for cand in $(ls -d "$pyroot"/versions/"$want".* 2>/dev/null | sort -V -r); do
        if is_python "$cand/bin/python$want"; then py=$cand/bin/python$want; break; fi
    done
fi
if [ -z "$py" ] && is_python "/usr/bin/python$want"; then py=/usr/bin/python$want; fi
if [ -z "$py" ]; then
    echo "error: bpy $v needs Python $want and none was found (python$want on PATH, pyenv, /usr/bin; set PYTHON$nodot=/path/to/python$want)" >&2
    exit 1
fi

dir=$root/$v
if [ -x "$dir/bin/python" ] && ! is_python "$dir/bin/python"; then
    echo "$dir is not a Python $want venv: making it again"
    rm -rf "$dir"
fi
if [ ! -x "$dir/bin/python" ]; then
    echo "making $dir with $py"
    mkdir -p "$root"
    "$py" -m venv "$dir"
fi
"$dir/bin/python" -m pip install --quiet --disable-pip-version-check --only-binary=:all: -r "$req"
touch "$dir/.installed"
