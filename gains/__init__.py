"""gains: the offline side — in-process simulation harness, datasets, network training, comparisons.

May import both ``quadlink`` and ``sim_vehicle`` (and torch, in the training modules only).
"""
