"""Random nested YAML through the config loader, random ``--set`` items through ``train``'s
settings: each is either a valid configuration or one ``ValueError`` line naming what is wrong,
never another exception, a traceback or an unbounded allocation."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.cli.train import run_settings
from agents.itm.config import DICT_FIELDS, ITMConfig
from agents.itm.config_file import checked_config, read_config_file

FIELDS = sorted(f.name for f in dataclasses.fields(ITMConfig))
SUBKEYS = ["gamma", "learning_rate", "n_members", "hidden_sizes", "h_min", "h_max", "w_min", "policy_kwargs",
           "net_arch", "max_steps", "nosuch", "omega3", "batch_size"]

scalars = (st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats() | st.text(max_size=12)
           | st.sampled_from(["V10", "paper", "quick", "intercept", "extended", "none", "option"]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(st.sampled_from(SUBKEYS) | st.text(max_size=8), inner, max_size=4),
                      max_leaves=20)
documents = st.dictionaries(st.sampled_from([*FIELDS, "preset", "ablation", "nosuch"]), values, max_size=4)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _one_line(exc: Exception) -> None:
    text = str(exc)
    assert text and "\n" not in text and "Traceback" not in text, text


@FUZZ
@given(doc=documents, wrapped=st.booleans())
def test_random_yaml_is_a_valid_config_or_one_line(doc, wrapped):
    text = yaml.safe_dump({"itm": doc} if wrapped else doc)
    fd, path = tempfile.mkstemp(suffix=".yml")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        try:
            accepted = read_config_file(path)
        except ValueError as exc:
            _one_line(exc)
            return
    finally:
        os.remove(path)
    config = checked_config(accepted, "fuzz")          # what it accepted builds, and checks again
    assert isinstance(config, ITMConfig)
    assert json.loads(json.dumps(config.to_json())) == config.to_json()


set_items = st.lists(
    st.tuples(st.sampled_from(FIELDS) | st.builds(lambda f, k: f"{f}.{k}", st.sampled_from(DICT_FIELDS),
                                                  st.sampled_from(SUBKEYS)),
              values.map(json.dumps) | st.text(max_size=10)),
    min_size=1, max_size=3)


@FUZZ
@given(items=set_items)
def test_random_set_items_are_a_valid_config_or_one_line(items):
    args = argparse.Namespace(config=None, scenario=None, preset=None, ablation=None,
                              set=[f"{k}={v}" for k, v in items])
    try:
        accepted = run_settings(args)
    except ValueError as exc:
        _one_line(exc)
        return
    assert isinstance(checked_config(accepted), ITMConfig)
