"""Drawing cases with Hypothesis and running them: the fixed-seed slice of the test
suite, the unbounded ``make fuzz`` campaign and the benchmark all call :func:`run`."""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

from hypothesis import HealthCheck, Phase, given, seed as hseed, settings

from . import inputs as inp
from .cases import COMMANDS, Case, cases
from .runner import Outcome, Runner


@dataclass
class Tally:
    cases: int = 0
    seconds: float = 0.0
    by_kind: Dict[str, int] = field(default_factory=dict)
    by_command: Dict[str, int] = field(default_factory=dict)
    by_format: Dict[str, int] = field(default_factory=dict)
    failures: List[tuple] = field(default_factory=list)      # (case, outcome)
    statuses: Dict[int, int] = field(default_factory=dict)
    slowest: float = 0.0
    peak_rss_mb: float = 0.0

    def add(self, case: Case, out: Outcome) -> None:
        self.cases += 1
        self.by_command[case.command] = self.by_command.get(case.command, 0) + 1
        self.by_format[case.fmt] = self.by_format.get(case.fmt, 0) + 1
        self.statuses[out.status] = self.statuses.get(out.status, 0) + 1
        self.slowest = max(self.slowest, out.seconds)
        self.peak_rss_mb = max(self.peak_rss_mb, out.maxrss_kb / 1024)
        for k in dict.fromkeys(out.kinds):
            self.by_kind[k] = self.by_kind.get(k, 0) + 1
        if out.failures:
            self.failures.append((case, out))


def draw(n: int, seed: int, commands: Sequence[str] = tuple(COMMANDS),
         formats: Sequence[str] = inp.CLOUD_FORMATS) -> List[Case]:
    """``n`` cases drawn by Hypothesis from ``seed``: the same seed, commands and formats
    draw the same cases."""
    got: List[Case] = []

    @hseed(seed)
    @settings(max_examples=n, database=None, deadline=None, phases=[Phase.generate], derandomize=False,
              suppress_health_check=list(HealthCheck))
    @given(cases(tuple(commands), tuple(formats)))
    def collect(case):
        got.append(case)

    collect()
    return got


def run(runners: Sequence[Runner], n: int, seed: int, commands: Sequence[str] = tuple(COMMANDS),
        formats: Sequence[str] = inp.CLOUD_FORMATS, on_case: Optional[Callable[[Case, Outcome], None]] = None,
        tally: Optional[Tally] = None) -> Tally:
    """Draw ``n`` cases from ``seed`` and run them, one runner per thread (each runner
    is one process at a time); returns the tally."""
    tally = tally or Tally()
    t0 = time.monotonic()
    todo = draw(n, seed, commands, formats)
    lock = threading.Lock()

    def work(runner):
        while True:
            with lock:
                if not todo:
                    return
                case = todo.pop(0)
            out = runner.run(case)
            with lock:
                tally.add(case, out)
                if on_case:
                    on_case(case, out)

    threads = [threading.Thread(target=work, args=(r,)) for r in runners]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    tally.seconds += time.monotonic() - t0
    return tally
