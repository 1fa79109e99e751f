"""The xsection fuzzer: bad input never crashes, hangs, exhausts memory or touches
what it does not own (docs/fuzzing.md).

* :mod:`.inputs` — valid files of every format and their mutators;
* :mod:`.cases` — the Hypothesis strategy of a case (command, inputs, flags, paths);
* :mod:`.runner`, :mod:`.server` — a case run in its own process with a memory cap
  and a timeout, and the judge of what it did;
* :mod:`.campaign`, :mod:`.corpus` — runs of many cases and the regression files
  under ``tests/fuzz_corpus/``;
* ``python -m xsection_fuzz`` — a campaign (``make fuzz``).

Not part of the extension (like ``xsection_synth``).
"""
