"""The integration training method (ITM) of UQ-HRL, Algorithm 1 of the paper: its configuration,
the run in a folder and its state, and the phases (pre-training, cross-training, the exact resume,
the choice of networks by their wins).

The modules are imported one by one (``agents.itm.run``, ``agents.itm.config``, ...): this package
imports none of them, so that ``python -m agents.itm.pretraining`` and a config check load no more
than they need.
"""
