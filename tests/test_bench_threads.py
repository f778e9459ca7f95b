"""deepsight.bench.threads: a setting reaches its child process (the spin count and threads
must be in the environment before torch loads OpenMP)."""

from __future__ import annotations

import pytest

from deepsight.bench.threads import SETTINGS, main, run_setting


def test_a_child_runs_under_its_setting():
    r = run_setting("pretrain", "0", 1, steps=1)
    assert r["threads"] == 1 and r["steps_per_s"] > 0
    assert SETTINGS[0] == ("libgomp default", "300000", 0)  # the baseline the ratios are against


@pytest.mark.parametrize("args", [["--work", "inference"], ["--loads", "two"], ["--steps", "0"]])
def test_bad_arguments_are_refused(args, capsys):
    with pytest.raises(SystemExit):
        main(args)
    assert args[0] in capsys.readouterr().err
