"""What a long job shows while it runs: the cross-training bar ends at its target, the upper
pre-training in its second process reports its progress to the parent, and a tuning trial moves
with its cross-training episodes."""

from __future__ import annotations

import re

from agents.hrl.branch import branch
from agents.hrl.config import make_config
from agents.hrl.itm import ITMRun
from tests.test_itm import TINY


def _last_bar(text: str, desc: str) -> str:
    """The last state that tqdm drew of the bar ``desc`` (it redraws on one line with ``\\r``)."""
    states = [s for s in re.split(r"[\r\n]", text) if s.startswith(f"{desc}:")]
    assert states, text
    return states[-1]


def test_the_cross_training_bar_ends_at_100_percent(tmp_path, itm_run, capsys):
    """The bar counts the episodes up to the target (SB3's counted upper decisions against an upper
    bound on them, and stood at about 70 % when the run ended): a budgeted run's bar ends at its
    budget, the resumed run's starts from its count and ends at E_c."""
    config = make_config("quick", **TINY)
    out = branch(itm_run, tmp_path / "run", config)
    ITMRun(config, out, seed=0, progress_bar=True).run(resume=True, until_episodes=1)
    assert "1/1" in _last_bar(capsys.readouterr().err, "cross-training")
    run = ITMRun(config, out, seed=0, progress_bar=True)
    seen: list[int] = []
    run.on_episode = seen.append
    run.run(resume=True)
    assert run.state["phase"] == "done" and seen == [2]
    last = _last_bar(capsys.readouterr().err, "cross-training")
    assert "100%" in last and "2/2" in last, last
