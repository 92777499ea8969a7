"""Shared test set-up: one torch thread (a busy 2-core machine slows badly with two)."""

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def itm_trained(tmp_path_factory):
    """One finished tiny ITM run (V10, every phase): (the run in memory, its folder), shared by the
    tests that read its files."""
    from agents.itm.run import train_itm
    from tests.test_itm import TINY

    out = tmp_path_factory.mktemp("itm_run") / "itm"
    return train_itm("V10", "quick", seed=0, out=out, **TINY), out


@pytest.fixture(scope="session")
def itm_run(itm_trained):
    """The folder of :func:`itm_trained`."""
    return itm_trained[1]


@pytest.fixture(scope="session")
def itm_bundle(itm_run, tmp_path_factory):
    """The bundle of :func:`itm_run` (``swarm-hrl export``)."""
    from agents.deploy.export import export_run

    return export_run(itm_run, tmp_path_factory.mktemp("bundle") / "bundle")
