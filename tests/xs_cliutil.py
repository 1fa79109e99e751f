"""Running the CLI in a subprocess with bpy blocked (shared by the analysis command tests)."""
import subprocess
import sys

from xs_testutil import ROOT

#: any import of bpy inside the CLI fails loudly
NO_BPY = "import sys; sys.modules['bpy'] = None; from xsection_addon.cli import main; sys.exit(main(sys.argv[1:]))"


def cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-c", NO_BPY, *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def one_line_error(r, fragment):
    """The command failed cleanly: status 2, one 'error:' line containing ``fragment``, no traceback."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    return (r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0]
            and "Traceback" not in r.stderr)
