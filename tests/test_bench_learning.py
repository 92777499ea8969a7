"""bench.learning names a variant's pre-trained layers by the settings that shape the pre-training."""

from agents.itm.config import parse_overrides
from bench.learning import pretrain_tag


def test_only_pretraining_settings_name_the_pretrained_layers():
    assert pretrain_tag(parse_overrides(["upper_kwargs.anchor_coef=1.0", "end_on_loss=true"])) == ("paper", {})
    tag, pre = pretrain_tag(parse_overrides(["overrides.route_reward=true", "upper_select_every=25",
                                             "outcome_reward=5"]))
    assert tag == "overrides.route_reward-True_upper_select_every-25"
    assert pre == {"overrides.route_reward": True, "upper_select_every": 25}
    assert pretrain_tag({"overrides": {"route_reward": True}})[0] == "overrides.route_reward-True"
