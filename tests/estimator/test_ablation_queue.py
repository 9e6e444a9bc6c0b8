"""estimator.evaluation.ablation.run_queue: rows in order, failures, no orphaned children."""

import sys
import time

from estimator.evaluation.ablation import run_queue


def _py(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_rows_run_their_commands_in_order_and_a_failure_stops_only_its_row(tmp_path):
    out = tmp_path / "order.txt"

    def append(tag):
        return _py(f"open({str(out)!r}, 'a').write({tag!r} + '\\n')")

    jobs = {
        "a": [append("a1"), append("a2")],
        "bad": [_py("raise SystemExit(3)"), append("never")],
        "empty": [],
    }
    failed = run_queue(jobs, parallel=2, log_dir=tmp_path / "logs", poll_s=0.05)
    assert failed == ["bad"]
    assert out.read_text().split() == ["a1", "a2"]
    assert (tmp_path / "logs" / "a.log").exists() and not (tmp_path / "logs" / "empty.log").exists()


def test_stop_on_failure_terminates_the_running_rows(tmp_path):
    marker = tmp_path / "late.txt"
    slow = _py(f"import time; time.sleep(30); open({str(marker)!r}, 'w').write('x')")
    jobs = {"slow": [slow], "bad": [_py("raise SystemExit(1)")], "later": [slow]}
    t0 = time.monotonic()
    failed = run_queue(jobs, 2, tmp_path / "logs", stop_on_failure=True, poll_s=0.05)
    assert failed == ["bad"]
    assert time.monotonic() - t0 < 20  # the sleeper was terminated, "later" never started
    assert not marker.exists() and not (tmp_path / "logs" / "later.log").exists()


def test_localisation_table_pairs_rows_with_the_baseline_on_shared_pairs(tmp_path):
    """IoU and centre-within-10-px per row, differences on the pairs both rows scored;
    a pair never localised (centroid error inf) counts as a miss, not as a NaN."""
    import json
    import math

    from estimator.evaluation.ablation import LOCALISATION_FILE, localisation_table

    def write(row, pairs):
        (tmp_path / row).mkdir()
        recs = [{"ref": r, "query": q, "mask_iou": iou, "center_px": c} for r, q, iou, c in pairs]
        (tmp_path / row / LOCALISATION_FILE).write_text(json.dumps({"pairs": recs}))

    write("plain", [(0, 1, 0.0, 40.0), (2, 3, 0.2, 5.0), (4, 5, 0.0, math.inf)])
    write("texture", [(0, 1, 0.5, 3.0), (2, 3, 0.4, 8.0), (9, 9, 1.0, 0.0)])  # (9, 9) unshared
    text = localisation_table(["plain", "texture", "missing"], tmp_path, "plain", n_boot=200)
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| ")}
    assert set(rows) == {"row", "plain", "texture"}
    plain = [c.strip() for c in rows["plain"].split("|")[2:-1]]
    tex = [c.strip() for c in rows["texture"].split("|")[2:-1]]
    assert plain[0] == "3" and tex[0] == "2"  # texture: only the pairs plain has too
    assert plain[1].startswith("0.07 ") and plain[3].startswith("33.3 ") and plain[2] == "-"
    assert tex[1].startswith("0.45 ") and tex[3].startswith("100.0 ")
    assert tex[2].startswith("0.35 ") and tex[4].startswith("50.0 ")  # paired on (0,1), (2,3)
    assert plain[5] == "40.0" and tex[5] == "5.5"  # medians; inf is the largest
    assert localisation_table(["texture"], tmp_path, "absent") == ""
