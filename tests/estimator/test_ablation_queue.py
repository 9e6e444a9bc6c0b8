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
