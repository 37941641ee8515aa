"""`python -m agent.rollout`: bad arguments end in one clear line, not a traceback."""

from __future__ import annotations

import pytest

from agent.rollout import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seeds", "0"], "argument --seeds: must be at least 1, got 0"),
        (["--ticks", "-1"], "argument --ticks: must be at least 1, got -1"),
        (["--policy", "rule-based,bogus"], "unknown policy 'bogus'; choose from keep-lane"),
        (["--traffic", "rush"], "argument --traffic: invalid choice: 'rush'"),
        (["--real-map", "/no/such/map.csv"], "--real-map: no map file at /no/such/map.csv"),
    ],
)
def test_bad_arguments_end_in_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    last_line = capsys.readouterr().err.strip().splitlines()[-1]
    assert message in last_line


def test_policies_may_be_comma_separated(capsys: pytest.CaptureFixture[str]) -> None:
    # One 3-tick lap of each, on each map found (the real one is read from ../shared).
    code = main(["--policy", "keep-lane,rule-based", "--ticks", "3"])
    rows = [line.split()[0] for line in capsys.readouterr().out.splitlines()[1:-1]]
    assert code == 0
    assert rows[: len(rows) // 2] == ["keep-lane"] * (len(rows) // 2)
    assert rows[len(rows) // 2 :] == ["rule-based"] * (len(rows) // 2) and rows
