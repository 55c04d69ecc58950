"""``python -m enclosing_env.benchmarl``: a bad value is one line on stderr, exit 2, before anything is written."""

from __future__ import annotations

import pytest

pytest.importorskip("benchmarl")

from enclosing_env.benchmarl import main  # noqa: E402


@pytest.mark.parametrize(("every", "match"), [
    ("1000", "checkpoint_interval=1000 is invalid: must be 0 (only at the end) or a multiple of the frames per "
             "batch, 640"),
    ("-640", "argument --checkpoint-every: must be an integer >= 0, got -640"),
])
def test_a_bad_checkpoint_interval_is_one_line(every, match, capsys, tmp_path) -> None:
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as stop:
        main(["--checkpoint-every", every, "--n-envs", "2", "--set", "max_time=32", "--frames", "640",
              "--out", str(out)])
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m enclosing_env.benchmarl: error: ") and match in lines[0]
    assert not out.exists()
