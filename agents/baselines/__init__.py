"""The scripted baselines of the paper's Sec. V-B, one module each (shared machinery in
:mod:`agents.baselines.common`)."""
