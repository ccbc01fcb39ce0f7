"""The detection-payload fuzzer against the intake's pure path: 10,000 seeded cases, 0 crashes,
the belief bit-for-bit unchanged by every case that is not fused (issue 21)."""

from __future__ import annotations

import numpy as np

from benchmarks.fuzz_detections import KINDS, Generator, layout, make_intake, run_fuzz


def test_ten_thousand_fuzzed_payloads_crash_nothing_and_rejected_ones_change_nothing() -> None:
    intake = make_intake()
    res = run_fuzz(10_000, seed=21, intake=intake)
    assert res.cases == 10_000
    assert res.crashes == 0, res.first_crashes
    assert res.rejected_changed_belief == 0 and res.fused_beyond_bound == 0
    assert res.valid_not_accepted == 0  # the controls pass: the intake is not just rejecting everything
    assert set(res.by_kind) == set(KINDS)
    assert res.fused > 0 and res.rejected["malformed"] > 0 and res.rejected["out_of_range"] > 0
    for reason in ("wrong_vehicle", "wrong_camera", "wrong_grid"):
        assert res.rejected[reason] > 0, reason
    lo = intake.belief.log_odds
    assert np.isfinite(lo).all() and np.abs(lo).max() <= intake.belief.log_odds_limit
    assert intake.counters.received == 10_000 and intake.counters.fused == res.fused


def test_the_fuzzer_is_seeded_and_its_layout_matches_the_wire_format() -> None:
    a, b = Generator(5), Generator(5)
    assert [p for _, p in a.cases(200)] == [p for _, p in b.cases(200)]
    msg, raw, fields = a.pool[0]
    assert fields == layout(msg)
    n_obj = next(f for f in fields if f.name == "n_objects")
    assert int.from_bytes(raw[n_obj.offset : n_obj.offset + 2], "little") == len(msg.objects)
    u0 = next(f for f in fields if f.name == "error_rate[0]")
    assert np.frombuffer(raw[u0.offset : u0.offset + 8], "<f8")[0] == msg.error_rate[0]
