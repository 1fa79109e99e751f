"""``python -m xsection_fuzz``: a fuzz campaign (``make fuzz``).

    python -m xsection_fuzz                          # unbounded: every command and format
    python -m xsection_fuzz --cases 2000 --seed 7    # a bounded one
    python -m xsection_fuzz --commands section,info --formats ply,obj --cases 300
    python -m xsection_fuzz --replay                 # the stored regression files

New failures are stored as regression files in tests/fuzz_corpus/ (one per
signature); ``--no-store`` only reports them.
"""
from __future__ import annotations

import argparse
import sys
import time

from . import corpus, inputs
from .campaign import Tally, run
from .cases import COMMANDS
from .runner import MEMORY_CAP, TIMEOUT, Runner


def _list(text, allowed, what):
    vals = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in vals if v not in allowed]
    if bad:
        sys.exit(f"unknown {what}: {', '.join(bad)} (choose from {', '.join(allowed)})")
    return vals


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m xsection_fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--commands", default=",".join(COMMANDS), help="commands to fuzz (default: all)")
    ap.add_argument("--formats", default=",".join(inputs.CLOUD_FORMATS), help="input formats (default: all)")
    ap.add_argument("--cases", type=int, default=0, help="stop after this many cases (default 0: never)")
    ap.add_argument("--seed", type=int, default=None, help="first seed (default: from the clock)")
    ap.add_argument("--batch", type=int, default=200, help="cases per Hypothesis run (one seed each)")
    ap.add_argument("--timeout", type=float, default=TIMEOUT, help="seconds per case (default 30)")
    ap.add_argument("--mem", type=float, default=MEMORY_CAP / 2 ** 30, help="memory cap per case, GB (default 4)")
    ap.add_argument("--workers", type=int, default=2, help="cases run at a time (default 2)")
    ap.add_argument("--exec", action="store_true", help="run each case as python -m xsection_addon (slow)")
    ap.add_argument("--no-store", action="store_true", help="do not write regression files")
    ap.add_argument("--replay", action="store_true", help="replay tests/fuzz_corpus/ and report")
    ap.add_argument("--corpus", default=corpus.CORPUS, help="regression folder (default tests/fuzz_corpus)")
    ap.add_argument("--target", metavar="DIR", help="run the cases on the xsection_addon of another checkout "
                                                   "(e.g. an older commit, to find what it got wrong)")
    a = ap.parse_args(argv)
    commands = _list(a.commands, list(COMMANDS), "command")
    formats = _list(a.formats, list(inputs.CLOUD_FORMATS) + ["section"], "format")
    runners = [Runner("exec" if a.exec else "fork", timeout=a.timeout, mem=int(a.mem * 2 ** 30), target=a.target)
               for _ in range(max(1, a.workers))]
    runner = runners[0]
    try:
        if a.replay:
            bad = 0
            for name, case, doc in corpus.load(a.corpus):
                out = runner.run(case)
                state = "ok" if out.ok else "FAIL"
                bad += not out.ok
                print(f"{state:4} {name} {'(io) ' if doc.get('owner') else ''}{'; '.join(out.failures)[:150]}")
            return 1 if bad else 0
        seed = a.seed if a.seed is not None else int(time.time())
        tally = Tally()
        seen = set()

        def on_case(case, out):
            if out.failures:
                sig = corpus.signature(case, out)
                new = False
                if not a.no_store:
                    path, new = corpus.store(case, out, a.corpus)
                if sig not in seen:
                    seen.add(sig)
                    print(f"[{tally.cases}] {'NEW ' if new else ''}{sig}\n    {case.label[:160]}\n"
                          f"    {'; '.join(out.failures)[:200]}", flush=True)
        while not a.cases or tally.cases < a.cases:
            n = a.batch if not a.cases else min(a.batch, a.cases - tally.cases)
            run(runners, n, seed, commands, formats, on_case, tally)
            print(f"seed {seed}: {tally.cases} cases, {len(tally.failures)} failing, "
                  f"{len(seen)} distinct, {tally.seconds:.0f} s", flush=True)
            seed += 1
    except KeyboardInterrupt:
        print("interrupted")
    finally:
        for r in runners:
            r.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
