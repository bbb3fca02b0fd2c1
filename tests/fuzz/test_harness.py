"""The fuzz harness classifies each outcome, including the ones that take its worker down."""

from __future__ import annotations

from benchmarks.fuzz import Case, Runner, run_kind


def test_each_outcome_is_classified_and_the_worker_comes_back():
    with Runner("_probe", mem_gb=4.0, timeout_s=3.0) as r:
        got = {label: r.run(Case(label, b"x", ".txt")) for label in
               ("ok", "refuse", "crash", "http500", "memory", "die", "ok", "hang")}  # fmt: skip
    assert got["ok"].outcome == "accepted"
    assert got["refuse"].outcome == "refused" and "on purpose" in got["refuse"].message
    assert got["crash"].outcome == "crash" and got["crash"].cause.startswith("KeyError at _probe.py:")
    assert got["http500"].outcome == "crash" and "Crash" in got["http500"].cause
    assert got["memory"].outcome == "memory"
    assert got["die"].outcome == "crash" and "signal 11" in got["die"].cause
    assert got["hang"].outcome == "hang"  # a warm worker: a fresh one gets STARTUP_S more for its first case


def test_a_run_counts_outcomes_by_cause():
    cases = [Case("crash", b"", ".txt")] * 3 + [Case("ok", b"", ".txt"), Case("refuse", b"", ".txt")]
    rep = run_kind("_probe", 0, cases=cases, timeout_s=10)
    assert rep.total == 5 and rep.counts["crash"] == 3 and rep.counts["accepted"] == 1
    assert rep.defects == 3 and len(rep.causes) == 1  # three inputs, one place in the code
