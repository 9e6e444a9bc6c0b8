"""Tables I-III and Fig. 4 over several objects (estimator/evaluation/object_tables.py)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from estimator.evaluation.object_tables import (
    accuracy_table,
    coarse_fine_table,
    keypoint_table,
    number,
    occlusion_curves,
)
from tests.scripts import load_script

REPO = Path(__file__).resolve().parents[2]


def _rec(obj, scene, im, method, success, kp=0.01, add=0.005, visib=1.0, split="test"):
    return {
        "dataset": f"{obj}-wild", "split": split, "method": method, "obj_id": 1,
        "obj_name": obj, "scene_id": scene, "im_id": im, "im_id_query": im + 1,
        "add": add, "success": success, "keypoint_error": kp, "visib_fract": visib,
    }  # fmt: skip


def _records():
    """Two objects: "a" with 4 scenes x 5 pairs, "b" with 2 scenes x 20 pairs.

    ours succeeds on every pair of a and on half of b; late fusion on none of a, all of b;
    ours_coarse as ours except on a's first scene.
    """
    out = []
    for obj, scenes, per in (("a", 4, 5), ("b", 2, 20)):
        for s in range(scenes):
            for i in range(per):
                ours = obj == "a" or i % 2 == 0
                out.append(_rec(obj, s, i, "ours", ours, kp=0.02 if obj == "a" else 0.04))
                out.append(_rec(obj, s, i, "late_fusion_soft_ransac", obj == "b", kp=0.03))
                coarse = ours and not (obj == "a" and s == 0)
                out.append(_rec(obj, s, i, "ours_coarse", coarse, add=0.02))
    return out


def _row(table, obj):
    return next(r for r in table.rows if r[1] == obj)


def _value(cell):
    return float(cell.split(" [")[0])


def test_accuracy_table_counts_each_object_once_in_the_mean():
    t = accuracy_table(_records(), ("ours", "late_fusion_soft_ransac"))
    ours = t.columns.index("ours")
    assert _value(_row(t, "a")[ours]) == 100.0 and _value(_row(t, "b")[ours]) == 50.0
    mean = _row(t, "mean over 2 objects")
    # 20 pairs of a at 100 % and 40 of b at 50 %: pooled 66.7, per-object mean 75
    assert _value(mean[ours]) == 75.0
    assert mean[2] == 60
    # paired difference ours - late fusion: a +100, b -50 -> mean +25
    assert _value(mean[-1]) == 25.0
    lo, hi = (float(x) for x in mean[-1].split("[")[1].rstrip("]").split(", "))
    assert lo <= 25.0 <= hi  # each object is constant on its pairs: a point interval


def test_a_method_missing_on_some_objects_gets_no_mean_over_objects():
    recs = [r for r in _records() if not (r["obj_name"] == "b" and r["method"].startswith("late"))]
    t = accuracy_table(recs, ("ours", "late_fusion_soft_ransac"))
    lf = t.columns.index("late_fusion_soft_ransac")
    assert _value(_row(t, "a")[lf]) == 0.0 and _row(t, "b")[lf] == "-"
    mean = _row(t, "mean over 2 objects")
    assert mean[lf] == "-" and mean[-1] == "-"  # not a "mean over 2" of one object
    assert _row(t, "b")[2] == 40 and mean[2] == 60  # pairs counted whichever method ran
    assert _value(mean[t.columns.index("ours")]) == 75.0
    assert _row(keypoint_table(recs), "mean over 2 objects")[3:] == ["-", "-", "-"]
    curves = occlusion_curves(recs)
    assert "late_fusion_soft_ransac" not in curves and "ours" in curves


def test_accuracy_table_refuses_an_unevaluated_method():
    with pytest.raises(ValueError, match="diff"):
        accuracy_table(_records(), ("ours", "monocular"))


def test_keypoint_table_uses_the_pairs_both_found():
    recs = _records()
    # late fusion lost object a's first pair; ours keeps it (error 0.02)
    lf = next(r for r in recs if r["method"] == "late_fusion_soft_ransac" and r["obj_name"] == "a")
    lf["keypoint_error"] = "inf"
    t = keypoint_table(recs)
    a = _row(t, "a")
    assert a[2] == 19
    assert _value(a[3]) == 3.0 and _value(a[4]) == 2.0 and _value(a[5]) == -1.0
    b = _row(t, "b")
    assert _value(b[5]) == 1.0


def test_coarse_fine_table_reports_the_fine_level_gain():
    t = coarse_fine_table(_records())
    a = _row(t, "a")
    assert _value(a[3]) == 75.0 and _value(a[5]) == 100.0 and _value(a[7]) == 25.0
    assert a[4] == "2.00" and a[6] == "0.50"
    assert _value(_row(t, "b")[7]) == 0.0


def test_occlusion_curves_bin_the_invisible_surface():
    recs = []
    for s in range(12):
        recs.append(_rec("a", s, 0, "ours", True, visib=0.95))  # 5 % invisible
        recs.append(_rec("a", s, 1, "ours", s % 3 == 0, visib=0.25))  # 75 % invisible
    c = occlusion_curves(recs, edges=(0, 50, 100), min_pairs=10)["ours"]
    assert c[0].value == 1.0 and c[1].value == pytest.approx(4 / 12)
    assert occlusion_curves(recs, edges=(0, 50, 100), min_pairs=13)["ours"] == [None, None]


def test_number_reads_results_json_values():
    assert number("inf") == math.inf and math.isnan(number(None)) and number(0.5) == 0.5
    with pytest.raises(ValueError, match="expected a number"):
        number("abc")


def test_paper_tables_script_writes_tables_and_figure(tmp_path):
    recs = _records()
    for r in recs:
        r["visib_fract"] = 0.5 if r["scene_id"] % 2 else 0.95
    paths = []
    for obj in ("a", "b"):
        p = tmp_path / f"{obj}.json"
        p.write_text(json.dumps({"per_pair": [r for r in recs if r["obj_name"] == obj]}))
        paths.append(str(p))
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "paper_tables.py"), *paths, "--out", str(out)],
        capture_output=True, text=True, cwd=REPO, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    md = (out / "tables.md").read_text()
    assert "Table I" in md and "Table II" in md and "Table III" in md
    assert "mean over 2 objects" in res.stdout
    assert (out / "fig4_accuracy_vs_occlusion.png").stat().st_size > 1000


def test_reproduce_table1_plans_each_objects_commands_from_the_committed_configs(capsys):
    mod = load_script("reproduce_table1")
    for name, (_, suffix) in mod.OBJECTS.items():
        for kind in ("estimator", "pvnet"):
            cfg = Path(f"configs/{kind}_fast{suffix}.yaml")
            assert cfg.exists(), cfg
            model, cmd = mod._model(kind, name)
            assert (cmd == []) == (model.parts[0] == "checkpoints")  # shipped files used as is
            assert not cmd or cmd[2:4] == ["--config", str(cfg)]
    mod.main(["--dry-run", "--objects", "ape", "--out", "/tmp/table1-plan"])
    out = capsys.readouterr().out
    assert "evaluate_estimator.py --checkpoint" in out and "--methods ours_coarse ours" in out
    assert "paper_tables.py /tmp/table1-plan/ape/results.json" in out
    assert "--localisation reference" in out
    for line in out.splitlines():  # the ape model ships: only its test splits would render
        if "render_wild.py" in line and "lmo:1 " in line:
            assert "train" not in line and "val" not in line.split("--splits")[1], line
    mod.main(["--dry-run", "--objects", "ape", "--out", "/tmp/t", "--localisation", "two-view"])
    assert "--localisation two-view" in capsys.readouterr().out
