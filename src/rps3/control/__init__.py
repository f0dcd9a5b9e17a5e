"""Controllers of the platform (joint space, one valve voltage per cylinder).

``pid`` is the simple baseline (the paper's identification runs under it); ``arc``/``smc`` and the
valve model are the control helper's. Controllers see measurements only, never the plant's truth.
"""
