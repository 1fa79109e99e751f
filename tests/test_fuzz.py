"""The fuzzer in the test suite (docs/fuzzing.md).

* a fixed-seed slice of the campaign: cases over every command and format, each in
  its own process with a 4 GB cap and a 30 s timeout, judged by
  ``xsection_fuzz.runner.judge`` (status 0/2, one error line, no traceback or
  warning lines, no out-of-memory, strict JSON, nothing written on failure, nothing
  outside the outputs);
* every regression file of ``tests/fuzz_corpus/`` replayed (``make fuzz`` stores new
  ones there).

Failures inside the LAS/LAZ/COPC readers and the spatial index count like any other
(their validation has landed: nothing is expected to fail).
"""
import os
import sys

import pytest

from xs_testutil import ROOT  # noqa: F401  (puts the repository root on sys.path)

from xsection_fuzz import corpus
from xsection_fuzz.campaign import run
from xsection_fuzz.runner import Runner

#: the slice: cases and seed (about 45 s on two shared cores)
SLICE_CASES = int(os.environ.get("XSECTION_FUZZ_SLICE", "400"))
SLICE_SEED = 20240611


@pytest.fixture(scope="module")
def runners():
    rs = [Runner("fork"), Runner("fork")]
    yield rs
    for r in rs:
        r.close()


def test_fuzz_slice(runners):
    tally = run(runners, SLICE_CASES, SLICE_SEED)
    assert tally.cases == SLICE_CASES
    assert len(tally.by_command) >= 10, tally.by_command          # the slice reaches most commands
    bad = [f"{case.command} {case.fmt} [{case.label[:100]}]{' (io)' if corpus.owner(case, out) else ''}: "
           f"{'; '.join(out.failures)[:300]}" for case, out in tally.failures]
    assert not bad, f"{len(bad)} failing fuzz case(s):\n" + "\n".join(bad)


REGRESSIONS = list(corpus.load())


@pytest.mark.parametrize("case", [pytest.param(case, id=name[:-5]) for name, case, _ in REGRESSIONS] or
                         [pytest.param(None, marks=pytest.mark.skip(reason="no regression files"))])
def test_regression(runners, case):
    out = runners[0].run(case)
    assert out.ok, f"{case.command} {case.fmt} [{case.label[:160]}]: {out.failures}\n{out.stderr[-2000:]}"


def test_exec_mode_agrees_with_fork():
    """The fork server runs a case like `python -m xsection_addon` does: same status,
    same stderr, on a failing and a succeeding case."""
    from xsection_fuzz import inputs
    from xsection_fuzz.cases import Case
    ok = Case("section", "ply", "plain", {"in/c.ply": inputs.base_file("ply")}, [],
              ["section", "in/c.ply", "--plane", "z=1.0", "--out", "w/out", "-q"], ["w/out"])
    bad = Case("section", "ply", "nan", {"in/c.ply": inputs.base_file("ply")}, [],
               ["section", "in/c.ply", "--plane", "z=1.0", "--pixel", "nan", "--out", "w/out"], ["w/out"])
    with Runner("exec") as ex, Runner("fork") as fk:
        for case in (ok, bad):
            a, b = ex.run(case), fk.run(case)
            assert (a.status, a.stderr, a.ok) == (b.status, b.stderr, b.ok), (a, b)
    assert sys.executable
