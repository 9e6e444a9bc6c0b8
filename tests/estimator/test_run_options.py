"""One definition of the estimator's run-time flags (estimator.run_options) for every script."""

from __future__ import annotations

import argparse

import pytest

from estimator.run_options import add_run_options, run_options
from tests.scripts import load_script


def _parse(argv, **kw):
    p = argparse.ArgumentParser()
    add_run_options(p, **kw)
    return p, p.parse_args(argv)


def test_the_defaults_are_the_estimators_own_and_only_the_asked_flags_exist():
    """A flag not given is left out, so load_estimator keeps the model's own (its file's)."""
    p, a = _parse([], localisation=True, depth_hypotheses=True)
    assert run_options(p, a) == {"precision": "auto"}
    p, a = _parse(["--precision", "fp32"])
    assert run_options(p, a) == {"precision": "fp32"}
    with pytest.raises(SystemExit):
        _parse(["--localisation", "two-view"])  # not added: argparse refuses it
    p, a = _parse(["--localisation-scale", "2"], precision=False, localisation=True)
    assert run_options(p, a) == {"localisation_scale": 2.0}
    with pytest.raises(SystemExit):
        _parse(["--precision", "fp32"], precision=False)


def test_parsed_values_and_bad_values_name_the_flag(capsys):
    p, a = _parse(["--localisation", "two-view", "--depth-hypotheses", "0.8", "1", "1.25"],
                  localisation=True, depth_hypotheses=True)  # fmt: skip
    assert run_options(p, a)["depth_hypotheses"] == (0.8, 1.0, 1.25)
    assert run_options(p, a)["localisation"] == "two-view"
    for bad in (["--depth-hypotheses", "0"], ["--depth-hypotheses", "1", "1"]):
        p, a = _parse(bad, depth_hypotheses=True)
        with pytest.raises(SystemExit):
            run_options(p, a)
        assert "--depth-hypotheses" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _parse(["--precision", "fp16"])
    assert "--precision" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("script", "flags"),
    [
        ("evaluate_estimator", {"--precision", "--localisation", "--depth-hypotheses"}),
        ("evaluate_real_dev", {"--precision", "--localisation", "--depth-hypotheses"}),
        ("evaluate_views", {"--precision"}),
        ("probe_estimator", {"--precision", "--localisation", "--depth-hypotheses"}),
    ],
)
def test_every_script_takes_its_run_options_from_the_one_definition(script, flags, capsys):
    with pytest.raises(SystemExit):
        load_script(script).main(["--help"])
    out = capsys.readouterr().out
    for flag in {"--precision", "--localisation", "--depth-hypotheses"}:
        assert (flag in out) == (flag in flags), (script, flag)
    assert ("--localisation-scale" in out) == ("--localisation" in flags), script
    if script == "evaluate_estimator":  # the hypotheses are ours alone; the baselines localise
        flat = " ".join(out.split())
        assert "ours only" in flat and "ours and late fusion" in flat
