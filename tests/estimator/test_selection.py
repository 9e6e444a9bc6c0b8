"""Leave-one-group-out selection among evaluations (estimator.evaluation.selection)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from estimator.evaluation.selection import cross_validate_selection
from tests.scripts import REPO


def _records(successes: dict[tuple[str, str], list[bool]]) -> list[dict]:
    """per_pair records: {(object, group): successes of that group's pairs}."""
    out = []
    for (obj, group), values in successes.items():
        for i, ok in enumerate(values):
            out.append(
                {
                    "dataset": "lmo", "split": "real_dev", "method": "ours", "obj_id": obj,
                    "obj_name": obj, "scene_id": 2, "im_id": hash(group) % 1000, "im_id_query": i,
                    "group": group, "success": ok,
                }
            )  # fmt: skip
    return out


def _lucky_b() -> tuple[list[dict], list[dict]]:
    """A: 1 of 2 on groups g2 and g3; B: both of g1, none of g2, 1 of 2 on g3."""
    a = _records({("x", "g1"): [False] * 2, ("x", "g2"): [True, False], ("x", "g3"): [True, False]})
    b = _records({("x", "g1"): [True] * 2, ("x", "g2"): [False] * 2, ("x", "g3"): [True, False]})
    return a, b


def test_a_candidate_lucky_on_one_group_is_caught_held_out() -> None:
    """B is best on all pairs only through group g1; held out there, A is chosen and scored."""
    a, b = _lucky_b()
    sel = cross_validate_selection({"A": a, "B": b}, n_boot=50)
    assert sel.chosen_on_all == {"x": "B"}
    assert sel.on_all.value == pytest.approx(3 / 6)
    chosen = {f.group.split("/")[-1]: f.chosen["x"] for f in sel.folds}
    # without g1, A (2/4) beats B (1/4); without g2 or g3, B (3/4) beats A (1/4)
    assert chosen == {"g1": "A", "g2": "B", "g3": "B"}
    # held out: A on g1 (0/2), B on g2 (0/2), B on g3 (1/2)
    assert sel.held_out.value == pytest.approx(1 / 6)
    assert sel.candidates["A"].value == pytest.approx(2 / 6)


def test_one_candidate_held_out_equals_its_figure() -> None:
    """With a single candidate the rule is that candidate: held out = on all pairs."""
    rng = np.random.default_rng(0)
    a = _records(
        {(o, g): list(rng.random(5) < 0.4) for o in ("x", "y") for g in ("g1", "g2", "g3")}
    )
    sel = cross_validate_selection({"A": a}, n_boot=50)
    assert sel.held_out.value == pytest.approx(sel.on_all.value)
    assert sel.held_out.low <= sel.held_out.value <= sel.held_out.high


def test_per_object_chooses_each_object_its_own_candidate() -> None:
    a = _records({(o, g): [o == "x"] * 2 for o in ("x", "y") for g in ("g1", "g2")})
    b = _records({(o, g): [o == "y"] * 2 for o in ("x", "y") for g in ("g1", "g2")})
    sel = cross_validate_selection({"A": a, "B": b}, per_object=True, n_boot=50)
    assert sel.chosen_on_all == {"x": "A", "y": "B"}
    assert sel.held_out.value == pytest.approx(1.0)
    one = cross_validate_selection({"A": a, "B": b}, n_boot=50)
    assert one.held_out.value == pytest.approx(0.5)  # one candidate for both objects


def test_ties_go_to_the_first_listed() -> None:
    a = _records({("x", g): [True, False] for g in ("g1", "g2")})
    assert cross_validate_selection({"B": a, "A": a}, n_boot=10).chosen_on_all == {"x": "B"}


def test_bad_candidates_name_the_argument() -> None:
    a = _records({("x", "g1"): [True], ("x", "g2"): [False]})
    with pytest.raises(ValueError, match="candidates: 'B' was not evaluated on the pairs of 'A'"):
        cross_validate_selection({"A": a, "B": a[:1]})
    with pytest.raises(ValueError, match="candidates: 'A' has no pairs of method 'monocular'"):
        cross_validate_selection({"A": a}, method="monocular")
    with pytest.raises(ValueError, match="at least two groups"):
        cross_validate_selection({"A": a[:1]})
    with pytest.raises(ValueError, match="at least one evaluation"):
        cross_validate_selection({})


def test_script_prints_the_held_out_figure(tmp_path) -> None:
    a, b = _lucky_b()
    for name, recs in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({"per_pair": recs}))
    script = str(REPO / "scripts" / "cross_validate_selection.py")
    run = subprocess.run(
        [sys.executable, script, f"A={tmp_path / 'a'}", f"B={tmp_path / 'b'}", "--n-boot", "50"],
        capture_output=True, text=True, cwd=REPO, check=True,
    )  # fmt: skip
    assert "held out: 16.7 [" in run.stdout
    assert "scored on them: 50.0 [" in run.stdout
    bad = subprocess.run([sys.executable, script, "A"], capture_output=True, text=True, cwd=REPO)
    assert bad.returncode != 0 and "expected NAME=PATH" in bad.stderr
