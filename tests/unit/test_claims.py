"""The settling metric of claims 3 and 6 on synthetic estimation errors with known answers,
and the fragility flags: a verdict that another choice of the metric's factor or window
reverses, or that hangs on a ratio within RATIO_MARGIN of its threshold, is marked, and its
change against the baseline is a note, not a failure."""

from pathlib import Path

import numpy as np

from tsnr_cli.analysis import claims
from tsnr_cli.io.results import Result

T = np.round(np.arange(1001) * 0.1, 10)    # 100 s at 0.1 s


def run_with_error(err: np.ndarray) -> Result:
    """A stored-run stand-in whose largest position estimation error over time is ``err``."""
    m, k1 = 2, T.size
    x_e = np.zeros((k1, m, 6))
    x_e[:, 0, 0] = err
    x_e[:, 1, 0] = 0.5 * err
    zeros6 = np.zeros((k1, m, 6))
    data = {"time": T, "state": zeros6, "reference": zeros6, "input": np.zeros((k1 - 1, m, 3)),
            "distance": np.zeros((k1, 1)), "observer/x_e": x_e}
    return Result(Path("synthetic.h5"), {}, data)


def test_settling_time_is_the_end_of_the_last_excursion():
    err = np.full(T.size, 0.01)
    err[T < 3.0] = 1.0                        # converges at 3 s, then stays at its steady level
    res = run_with_error(err)
    assert claims.convergence_time(res) == 3.0
    v = claims.claim3([res])
    assert v.reproduced and not v.fragile    # every factor and window agree: 3 s <= 5 s


def test_a_verdict_that_hangs_on_the_window_is_fragile():
    err = np.full(T.size, 0.01)
    err[T < 3.0] = 1.0
    err[T == 10.0] = 0.03                     # small spike early
    err[T == 75.0] = 0.05                     # snap inside the 30 % window, outside the 20 % one
    res = run_with_error(err)
    # window 0.3: level 2 x 0.05 -> only the start exceeds it: settles at 3 s, reproduced
    assert claims.convergence_time(res, 0.3, 2.0) == 3.0
    # window 0.2: level 2 x 0.01 -> the snap at 75 s exceeds it: settles at 75.1 s
    assert claims.convergence_time(res, 0.2, 2.0) == 75.1
    v = claims.claim3([res])
    assert v.reproduced and v.fragile


def test_a_ratio_close_to_its_threshold_is_fragile():
    def below_one(rs):
        return all(r < 1.0 for r in rs)

    assert claims.ratio_fragile(below_one, [0.997])              # 0.7 % below: either side within 1 %
    assert claims.ratio_fragile(below_one, [0.41, 1.003, 0.46])  # one ratio decides, and it is close
    assert not claims.ratio_fragile(below_one, [0.95])
    assert not claims.ratio_fragile(below_one, [0.41, 1.05, 0.46])   # fails clearly
    assert not claims.ratio_fragile(below_one, [0.41, 0.979])      # passes clearly


def test_fragile_verdict_changes_are_notes_not_changes():
    from tsnr_cli.analysis.claims import Verdict
    from tsnr_cli.experiments.reproduce import compare_with_baseline

    robust = Verdict(1, "c", "m", "t", True, 0.5, [])
    fragile = Verdict(4, "c", "m", "t", True, 0.997, [], claims.RATIO_FRAGILE)
    was_fragile = Verdict(6, "c", "m", "t", False, 1.0, [])
    baseline = {"full": {"1": {"reproduced": False}, "4": {"reproduced": False},
                         "6": {"reproduced": True, "fragile": True}}}
    changes, notes = compare_with_baseline([robust, fragile, was_fragile], baseline, "full")
    assert [c.split()[1] for c in changes] == ["1"]
    assert [n.split()[1] for n in notes] == ["4", "6"]


def test_claim8_judges_whichever_variant_stands_in_for_the_proposed_method():
    """`tsnr reproduce --variant` puts another variant in dlmpc's place in fig 13."""
    import json

    def run(variant, offset):
        zeros6 = np.zeros((T.size, 1, 6))
        state = zeros6.copy()
        state[:, 0, 0] = offset                 # tracking error = offset at every sample
        data = {"time": T, "state": state, "reference": zeros6, "input": np.zeros((T.size - 1, 1, 3)),
                "distance": np.zeros((T.size, 0))}
        return Result(Path(f"{variant}.h5"), {"name": variant, "overrides": json.dumps({"controller.variant": variant})},
                      data)

    others = [run("dlmpc-nominal", 2.0), run("dmpc", 4.0), run("auxiliary", 8.0)]
    v = claims.claim8([run("dlmpc-certified", 1.0), *others])
    assert v.reproduced and v.value == 0.5 and "dlmpc-certified tracking RMS 1.0000 m" in v.measured
    v = claims.claim8([run("dlmpc", 3.0), *others])
    assert not v.reproduced and v.value == 1.5 and "(dlmpc tracking RMS 3.0000 m)" in v.measured


def test_claim4_takes_the_embedding_mode_a_variant_records_as_on():
    """Under --variant dlmpc-certified the embedding-on run records controller.embedding:
    horizon (the variant's own mode), and claim 4 looked it up as True (a KeyError that
    ended the command in a traceback)."""
    import json

    def run(embedding, offset):
        zeros6 = np.zeros((T.size, 1, 6))
        state = zeros6.copy()
        state[:, 0, 0] = offset
        data = {"time": T, "state": state, "reference": zeros6, "input": np.zeros((T.size - 1, 1, 3)),
                "distance": np.zeros((T.size, 0))}
        return Result(Path(f"emb-{embedding}.h5"), {"name": f"emb-{embedding}",
                                                     "overrides": json.dumps({"controller.embedding": embedding})}, data)

    for on in (True, "horizon", "first"):
        v = claims.claim4([run(on, 1.0), run(False, 2.0)])
        assert v.reproduced and v.value == 0.5 and v.runs == [f"emb-{on}", "emb-False"]


def test_an_error_that_never_leaves_its_level_is_untimed_and_undecided():
    """The observer starts on the true state: the error is 0 and only later rises to its
    steady level, so 'settles after 0.0 s' held claim 3 without testing it."""
    err = np.where(T < 10.0, 0.0, 0.01)
    res = run_with_error(err)
    assert claims.convergence_time(res) == 0.0
    v = claims.claim3([res])
    assert v.fragile == claims.UNTIMED_FRAGILE and "never above its settling level" in v.measured


def test_the_tally_counts_a_fragile_verdict_as_undecided():
    """The summary said '5 of 9 claims reproduce' with three of the five marked undecided."""
    def verdict(n, ok, fragile=""):
        return claims.Verdict(n, "c", "m", "t", ok, 0.0, [], fragile)

    vs = [verdict(1, True), verdict(2, False), verdict(3, True, "why"), verdict(4, False, "why")]
    assert claims.tally(vs) == "1 of 4 claims reproduce, 2 undecided (fragile), 1 not reproduced"


def test_a_value_next_to_its_threshold_is_printed_on_its_side():
    assert claims.decisive(0.99999994, 1.0) == "0.9999999" and claims.decisive(0.9731, 1.0) == "0.973"
    assert claims.decisive(1.0004, 1.0) == "1.0004" and claims.decisive(1.0, 1.0) == "1.000"
