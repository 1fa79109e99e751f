#!/usr/bin/env python3
"""Fuzz benchmark: at least 10,000 fuzz cases over every command and every format.

Each case is a command line run in its own process (a fork of the pre-loaded fuzz
server, docs/fuzzing.md) with a 4 GB address-space cap and a 30 s timeout, judged by
``xsection_fuzz.runner.judge``.  The cases are drawn by Hypothesis from consecutive
seeds (``--seed``, 500 cases each), two at a time.  Counted, per failure kind:

* crashes: a traceback, a signal (segfault, abort) or an exit status other than 0/2;
* hangs: still running after 30 s;
* over 4 GB: the cap reached (MemoryError, an allocation failure, "out of memory");
* partial outputs: a failed run that changed anything, a run that wrote outside its
  outputs or left a temporary file;
* non-strict JSON: NaN/Infinity (or invalid JSON) in any JSON file written;
* stderr: a stray line (a warning of NumPy/OpenCV, usage text) or not one error line.

Failures in the LAS/LAZ/COPC readers and the spatial index (``xsection_fuzz.corpus
.owner`` = "io") are counted apart (they were pending until the readers' validation
landed; now every failure counts).  Prints the table,
the distinct failures, and regenerates the ``fuzz`` block of docs/benchmarks.md.

    .venv/bin/python benchmarks/fuzz.py [--cases 10000] [--seed 1000] [--no-doc] [--store]
"""
import argparse
import os
import re
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from common import git_rev, machine, md_table, replace_block  # noqa: E402

from xsection_fuzz import corpus, inputs  # noqa: E402
from xsection_fuzz.campaign import Tally, run  # noqa: E402
from xsection_fuzz.cases import COMMANDS, SECTION  # noqa: E402
from xsection_fuzz.runner import Runner  # noqa: E402

ROWS = (("crashes", ("traceback", "signal", "status")), ("hangs > 30 s", ("hang",)),
        ("processes > 4 GB", ("memory",)), ("partial outputs", ("partial", "outside", "temporary")),
        ("non-strict JSON", ("json",)), ("stray stderr lines", ("stderr",)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--store", action="store_true", help="also store new failures in tests/fuzz_corpus/")
    a = ap.parse_args(argv)
    runners = [Runner("fork") for _ in range(a.workers)]
    tally = Tally()
    owned = {"": {}, "io": {}}
    distinct = {}
    t0 = time.time()

    def on_case(case, out):
        if not out.failures:
            return
        who = corpus.owner(case, out)
        for label, kinds in ROWS:            # a case counts once in each row it falls in
            if any(k in kinds for k in out.kinds):
                owned[who][label] = owned[who].get(label, 0) + 1
        sig = corpus.signature(case, out)
        if sig not in distinct:
            head = corpus.traceback_head(out.stderr) or out.failures[0]
            head = re.sub(r"/\S*xsfuzz-run-[^/]+/case\d+/", ".../", head)     # the case's sandbox
            distinct[sig] = (who, case.command, case.fmt, head)
            print(f"[{tally.cases}] {'io ' if who else ''}{sig}", flush=True)
        if a.store:
            corpus.store(case, out)
    seed = a.seed
    try:
        while tally.cases < a.cases:
            run(runners, min(a.batch, a.cases - tally.cases), seed, on_case=on_case, tally=tally)
            print(f"seed {seed}: {tally.cases} cases, {len(tally.failures)} failing, {time.time() - t0:.0f} s",
                  flush=True)
            seed += 1
    finally:
        for r in runners:
            r.close()
    seconds = time.time() - t0
    rows = []
    for label, _ in ROWS:
        rows.append([label, owned[""].get(label, 0), owned["io"].get(label, 0)])
    failing_cases = len(tally.failures)
    io_cases = sum(1 for c, o in tally.failures if corpus.owner(c, o) == "io")
    print(md_table(["outcome", "cases elsewhere", "cases in LAS/LAZ/COPC/index"], rows))
    cmd_rows = [[c, tally.by_command.get(c, 0)] for c in COMMANDS]
    fmt_rows = [[f, tally.by_format.get(f, 0)] for f in list(inputs.CLOUD_FORMATS) + [SECTION]]
    pend = sorted({(v[1], v[2], v[3][:110]) for v in distinct.values() if v[0] == "io"})
    other = sorted({(v[1], v[2], v[3][:110]) for v in distinct.values() if v[0] != "io"})
    text = [
        f"{tally.cases} cases (seeds {a.seed}..{seed - 1}, {a.batch} a seed, {a.workers} at a time), "
        f"{seconds / 60:.1f} min on {machine()}, {git_rev()}. "
        f"Each: its own process, 4 GB address-space cap, 30 s timeout; exit status "
        f"{', '.join(f'{k}: {v}' for k, v in sorted(tally.statuses.items()))}; slowest case "
        f"{tally.slowest:.1f} s, largest peak RSS {tally.peak_rss_mb:.0f} MB.",
        "",
        md_table(["outcome", "cases elsewhere", "cases in LAS/LAZ/COPC/index"], rows),
        "",
        f"Failing cases: {failing_cases - io_cases} outside the LAS/LAZ/COPC readers and the index, "
        f"{io_cases} in them. A case can count in several rows.",
        "",
        "Cases per command: " + ", ".join(f"{c} {n}" for c, n in cmd_rows) + ".",
        "Cases per input format: " + ", ".join(f"{f} {n}" for f, n in fmt_rows) + ".",
    ]
    if other:
        text += ["", "Distinct failures:", ""] + [f"* `{c}` on {f}: {h}" for c, f, h in other]
    if pend:
        text += ["", "Distinct failures in the LAS/LAZ/COPC readers and the index:", ""] + \
                [f"* `{c}` on {f}: {h}" for c, f, h in pend]
    block = "\n".join(text)
    print(block)
    if not a.no_doc:
        replace_block("fuzz", "### Fuzzing (benchmarks/fuzz.py)\n\n" + block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
