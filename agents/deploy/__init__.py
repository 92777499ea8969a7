"""Trained models out of training: SB3 zips loaded without unpickling, how a trained run plays its
layers, the deployment bundle, the export of a run as one, and ``SwarmCommander``, a bundle acting
on a real swarm.

The modules are imported one by one (``agents.deploy.commander``, ...): this package imports none
of them, so that the commander and the bundle load without SB3 or torch.
"""
